"""A sweep's finished jobs, read back from their folders for the report (method §10).

Each job folder holds ``summary.json`` (the per-variant summaries and per-test values),
``config.yaml``, ``curves.npz`` (per variant, its per-episode series), ``fig8.npz`` (per
dense-reward form pretrained, its visits and greedy success), ``unsafe_states.csv`` and, in the
curriculum-on job, ``fig9.npz`` (Fig. 9's trace). A damaged array file is set aside and computed
again from the store.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf
from yaml import YAMLError

from ffrepro.stages.figures import Pretraining
from ffrepro.store import Damaged, read_npz, set_aside

UNSAFE_INTS = ("test", "episode", "period", "slip", "steps_since_change")


@dataclass
class JobData:
    folder: Path
    summary: dict
    cfg: DictConfig
    curves: dict[str, dict[str, np.ndarray]]  # variant -> metric -> per-episode values
    pretraining: dict[str, Pretraining]  # dense-reward form -> its pretraining
    unsafe_states: list[dict] | None = None  # unsafe_states.csv (None: a job without it)

    @property
    def curriculum(self) -> str:
        return self.summary["curriculum"]


def _pretraining(arrays: dict[str, np.ndarray]) -> dict[str, Pretraining]:
    return {key.split("|", 1)[1]: Pretraining(v, float(arrays[key.replace("visits|", "success|")]))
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
        from ffrepro.stages import figures as figures_stage

        try:
            figures_stage.rebuild(JobContext(cfg, folder, quiet=True))
        except FileNotFoundError:
            raise FileNotFoundError(
                f"{err.path} was damaged and the store {cfg.paths.store} holds no results of "
                "this code version to compute it from: rerun the sweep"
            ) from None
        return tuple(read_npz(folder / n) for n in ("curves.npz", "fig8.npz"))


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
        jobs.append(JobData(folder, summary, cfg, curves, _pretraining(fig8), unsafe))
    return counted_once(sorted(jobs, key=lambda j: (j.curriculum, j.summary["seed"])))


def counted_once(jobs: list[JobData]) -> list[JobData]:
    """Drop a variant's results that repeat an earlier job's: the same variant under the same
    config and seed gives the same tests whatever other variants ran beside it (for instance
    ``agent=glob(*)`` runs ``all`` as well as each variant alone). Pooled twice, they would look
    like more tests and narrow the intervals."""
    seen: dict[str, Path] = {}
    kept = []
    for job in jobs:
        base = OmegaConf.to_container(job.cfg, resolve=False)
        variants = base.pop("agent")["variants"]
        for name in list(job.summary["variants"]):
            key = json.dumps([base, name, variants.get(name)], sort_keys=True, default=str)
            if key in seen:
                print(f"report: {name} in {job.folder} repeats {seen[key]}: counted once")
                del job.summary["variants"][name]
                job.curves.pop(name, None)
                if job.unsafe_states is not None:
                    job.unsafe_states = [r for r in job.unsafe_states if r["variant"] != name]
            else:
                seen[key] = job.folder
        if job.summary["variants"]:
            kept.append(job)
    return kept


def fig9_data(job: JobData, episodes_per_period: int) -> dict | None:
    """Fig. 9's trace: the one the job stored (``fig9.npz``, curriculum-on jobs), else run now
    from the job's stored pretraining (None if that is not in the store: a code edit changes its
    key, and pretraining now would mix code versions, and take minutes)."""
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
    pretrained = pretrain_stage.load(runner)
    if pretrained is None and pretrain_stage.damaged(runner):  # this code version's: again
        pretrained = pretrain_stage.run(runner)[0]
    if pretrained is None:  # pretraining now would mix code versions, and take minutes
        print(f"report: fig9 left out: the pretraining of {job.folder} is not in the store "
              f"{runner.store.root} for this code version; rerun the sweep to draw it")
        return None
    return figures_stage.fig9_trace(runner, pretrained, episodes_per_period)
