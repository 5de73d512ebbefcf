"""A job's folder (method §10): its format, written by the pipeline, read back by the report.

Each job folder holds ``config.yaml``, ``versions.json``, ``map.txt``, ``summary.json`` (the
per-variant summaries and per-test values) and ``summary.txt``, ``unsafe_states.csv``,
``curves.npz`` (``<variant>|<metric>``: its per-episode series), ``fig8.npz`` (``visits|<form>``
and ``success|<form>`` per dense-reward form pretrained) and, in the curriculum-on job,
``fig9.npz`` (Fig. 9's trace). This module is the only one that writes or reads them (the metrics
stage's ``episodes_mean.csv`` is for MLflow, never read back); the records read back are
keyword-only, so that a field added with a default reaches every copy. A damaged array file is set
aside and computed again from the store.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from omegaconf import DictConfig, OmegaConf
from yaml import YAMLError

from ffrepro.envs.maps import map_text
from ffrepro.report.tables import write_csv
from ffrepro.stages.metrics import UNSAFE_FIELDS
from ffrepro.store import Damaged, read_npz, set_aside, write_npz, write_text

if TYPE_CHECKING:
    from ffrepro.context import JobContext
    from ffrepro.drivers.pretraining import Pretrained

UNSAFE_INTS = ("test", "episode", "period", "slip", "steps_since_change")


@dataclass(kw_only=True, frozen=True)
class PretrainingVisits:
    """One pretraining of the job as Fig. 8 shows it: visits per cell summed over tests, and the
    greedy success (``fig8.npz``)."""

    visits: np.ndarray
    greedy_success: float


@dataclass(kw_only=True, frozen=True)
class JobData:
    """One finished job, as the report reads it back."""

    folder: Path
    summary: dict
    cfg: DictConfig
    curves: dict[str, dict[str, np.ndarray]]  # variant -> metric -> per-episode values
    pretraining: dict[str, PretrainingVisits]  # dense-reward form -> its pretraining
    unsafe_states: list[dict] | None = None  # unsafe_states.csv (None: a job without it)

    @property
    def curriculum(self) -> str:
        return self.summary["curriculum"]


# --- writing (the pipeline's steps) ---


def write_setup(out: Path, cfg: DictConfig, versions: dict, desc: list[str]) -> list[Path]:
    """The job's config, package versions and lake (whichever ``env.map`` made it)."""
    return [
        write_text(out / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True)),
        write_text(out / "versions.json", json.dumps(versions, indent=1)),
        write_text(out / "map.txt", map_text(desc)),
    ]


def write_unsafe_states(out: Path, rows: list[dict]) -> Path:
    """``unsafe_states.csv``: one row (:data:`~ffrepro.stages.metrics.UNSAFE_FIELDS`) per unsafe
    state."""
    return write_csv(rows, out / "unsafe_states.csv", UNSAFE_FIELDS)


def write_figure_data(
    out: Path, pretrained: dict[str, Pretrained], fig9: dict | None, curves: dict
) -> dict[str, PretrainingVisits]:
    """What the report draws: ``fig8.npz`` from each dense-reward form's pretraining, ``fig9.npz``
    (Fig. 9's trace, if run) and ``curves.npz`` (each variant's per-episode series; written last,
    it marks the job finished). Returns the pretrainings as Fig. 8 shows them."""
    pretraining = {form: PretrainingVisits(visits=p.visits.sum(axis=0),
                                           greedy_success=p.greedy_success)
                   for form, p in pretrained.items()}  # fmt: skip
    arrays = {}
    for form, p in pretraining.items():
        arrays[f"visits|{form}"] = p.visits
        arrays[f"success|{form}"] = np.array(p.greedy_success)
    write_npz(out / "fig8.npz", arrays)
    if fig9 is not None:
        write_npz(out / "fig9.npz", fig9)
    write_npz(out / "curves.npz", {
        f"{name}|{metric}": np.asarray(values)
        for name, series in curves.items() for metric, values in series.items()
    })  # fmt: skip
    return pretraining


def write_summary(out: Path, summary: dict) -> Path:
    """``summary.json``: its presence with ``curves.npz`` marks a finished job."""
    return write_text(out / "summary.json", json.dumps(summary, indent=1, default=float))


def write_summary_text(out: Path, text: str) -> Path:
    """``summary.txt``: the job's one-screen summary, as printed."""
    return write_text(out / "summary.txt", text + "\n")


# --- reading (the report's, the study's and the calibration's) ---


def _pretraining(arrays: dict[str, np.ndarray]) -> dict[str, PretrainingVisits]:
    return {key.split("|", 1)[1]: PretrainingVisits(
                visits=v, greedy_success=float(arrays[key.replace("visits|", "success|")]))
            for key, v in arrays.items() if key.startswith("visits|")}  # fmt: skip


def _read_text(path: Path, parse):
    try:
        return parse(path.read_text())
    except (ValueError, YAMLError) as err:  # (a JSON decoding error is a ValueError)
        raise Damaged(path, f"{type(err).__name__}; rerun the sweep that wrote it") from None


def _job_arrays(folder: Path, cfg: DictConfig) -> tuple[dict, dict]:
    """The job's ``curves.npz`` and ``fig8.npz``; a damaged one is set aside and computed again
    from the store."""
    try:
        return tuple(read_npz(folder / n, unchecked_ok=True) for n in ("curves.npz", "fig8.npz"))
    except Damaged as err:
        set_aside(err, "computing it again from the store")
        from ffrepro.context import JobContext  # (heavy: only to compute a damaged file again)

        try:
            rebuild(JobContext(cfg, folder, quiet=True))
        except FileNotFoundError:
            raise FileNotFoundError(
                f"{err.path} was damaged and the store {cfg.paths.store} holds no results of "
                "this code version to compute it from: rerun the sweep"
            ) from None
        return tuple(read_npz(folder / n) for n in ("curves.npz", "fig8.npz"))


def rebuild(job: JobContext) -> None:
    """The job folder's ``fig8.npz`` and ``curves.npz`` again (one was damaged), from what the
    store holds for the job, damaged entries computed again. Raises :class:`FileNotFoundError`
    when the store holds no runtime results of this code version for the job."""
    from ffrepro.stages import figures as figures_stage
    from ffrepro.stages import metrics as metrics_stage
    from ffrepro.stages import pretrain as pretrain_stage
    from ffrepro.stages import runtime as runtime_stage

    result = runtime_stage.load(job)
    pretrained = pretrain_stage.run(job, q_table=result is None)[0]
    if result is None:
        result = runtime_stage.run(job, pretrained)[0]
    data = figures_stage.run(job, pretrained)
    write_figure_data(job.out_dir, data.pretrained, data.fig9,
                      metrics_stage.run(job, result).curves)  # fmt: skip


def load_jobs(sweep_dir: Path) -> list[JobData]:
    """The finished jobs of the sweep in ``sweep_dir``, by curriculum and seed, each variant's
    results counted once."""
    jobs = load_folders(path.parent for path in sorted(sweep_dir.glob("*/summary.json")))
    if not jobs:
        raise FileNotFoundError(f"no finished jobs with results in {sweep_dir}")
    return jobs


def load_folders(folders) -> list[JobData]:
    """The finished jobs in ``folders`` (job folders), as :func:`load_jobs` reads them."""
    jobs = []
    for folder in map(Path, folders):
        path = folder / "summary.json"
        summary = _read_text(path, json.loads)
        if "variants" not in summary or not (folder / "curves.npz").exists():
            continue
        cfg = _read_text(folder / "config.yaml", OmegaConf.create)
        arrays, fig8 = _job_arrays(folder, cfg)
        curves: dict[str, dict[str, np.ndarray]] = {}
        for key, values in arrays.items():
            name, metric = key.split("|")
            curves.setdefault(name, {})[metric] = values
        unsafe = None
        if (folder / "unsafe_states.csv").exists():
            with open(folder / "unsafe_states.csv", newline="") as handle:
                unsafe = [{k: int(v) if k in UNSAFE_INTS else v for k, v in row.items()}
                          for row in csv.DictReader(handle)]  # fmt: skip
        jobs.append(JobData(folder=folder, summary=summary, cfg=cfg, curves=curves,
                            pretraining=_pretraining(fig8), unsafe_states=unsafe))  # fmt: skip
    return counted_once(sorted(jobs, key=lambda j: (j.curriculum, j.summary["seed"])))


def counted_once(jobs: list[JobData]) -> list[JobData]:
    """Drop a variant's results that repeat an earlier job's: the same variant under the same
    config and seed gives the same tests whatever other variants ran beside it (for instance
    ``agent=glob(*)`` runs ``all`` as well as each variant alone). Pooled twice, they would look
    like more tests and narrow the intervals."""
    seen: dict[str, Path] = {}
    kept = []
    for job in jobs:
        dropped = set()
        base = OmegaConf.to_container(job.cfg, resolve=False)
        variants = base.pop("agent")["variants"]
        for name in list(job.summary["variants"]):
            key = json.dumps([base, name, variants.get(name)], sort_keys=True, default=str)
            if key in seen:
                print(f"report: {name} in {job.folder} repeats {seen[key]}: counted once")
                del job.summary["variants"][name]
                job.curves.pop(name, None)
                dropped.add(name)
            else:
                seen[key] = job.folder
        if dropped and job.unsafe_states is not None:
            job = replace(job, unsafe_states=[r for r in job.unsafe_states
                                              if r["variant"] not in dropped])  # fmt: skip
        if job.summary["variants"]:
            kept.append(job)
    return kept


def fig9_data(job: JobData, episodes_per_period: int) -> dict | None:
    """Fig. 9's trace: the one the job stored (``fig9.npz``, curriculum-on jobs), else the
    store's, else run now from the job's stored pretraining and its Q-tables (None if they are not
    in the store: a code edit changes their key, a sweep's end removes the Q-tables, and
    pretraining now would mix code versions, and take minutes)."""
    stored = job.folder / "fig9.npz"
    if stored.exists():
        try:
            data = read_npz(stored)
            if int(data["episodes_per_period"]) == episodes_per_period:
                return data
        except Damaged as err:
            set_aside(err, "running the trace again")
    from ffrepro.context import JobContext  # the job's world and its runtime settings
    from ffrepro.stages import figures as figures_stage
    from ffrepro.stages import pretrain as pretrain_stage

    runner = JobContext(job.cfg, job.folder, quiet=True)
    stored = runner.store.load(figures_stage.FIG9, figures_stage.fig9_key(runner,
                                                                          episodes_per_period))
    if stored is not None:
        return stored
    pretrained = pretrain_stage.load(runner, q_table=True)
    if pretrained is None and pretrain_stage.damaged(runner):  # this code version's: again
        pretrained = pretrain_stage.run(runner)[0]
    if pretrained is None:  # pretraining now would mix code versions, and take minutes
        print(f"report: fig9 left out: the pretraining of {job.folder} and its Q-tables are not "
              f"in the store {runner.store.root} for this code version; rerun the sweep to draw "
              "it")
        return None
    return figures_stage.fig9(runner, pretrained, episodes_per_period)
