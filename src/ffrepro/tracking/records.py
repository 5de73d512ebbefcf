"""What a job and a sweep log to MLflow, and under which names (method §10): the one place.

The stages and the reports return typed records: a job's :class:`Headline` numbers and
:class:`Curves` per variant, its :class:`PretrainingHeadline`; a sweep's :class:`Table2Row` rows and
claim verdicts (:class:`SweepResults`); a study's :class:`ClaimCount` counts. The functions here
turn them into a :class:`Logged` value, which :func:`ffrepro.tracking.runs.log` sends. Headline
numbers sit under ``result/``, per-episode series under ``curve/``, so that a series' last point
never reads as a result. :func:`names` lists every name; docs/mlflow.md is checked against it.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from ffrepro.agents.attribution import COUNT_NAMES
from ffrepro.metrics import PCT_TO_PER_MILLION

RESULT, CURVE, TABLE2, CLAIM = "result", "curve", "table2", "claim"  # the names' prefixes
NOTE = "mlflow.note.content"  # the run's description in the UI
TABLE = "table2.json"  # Table 2 as an MLflow table (mlflow.log_table)
#: The tags the run page's Source field reads (and its commit, the UI's source version).
SOURCE_NAME, SOURCE_TYPE = "mlflow.source.name", "mlflow.source.type"
GIT_COMMIT = "mlflow.source.git.commit"
WALL_SECONDS = "job/wall_seconds"


@dataclass
class Logged:
    """What goes to one run: params, one-value metrics, series (``name -> (steps, values)``,
    ``step`` = episode), tags and files (``(path, folder)``, folder None for the top of the
    run's artifacts). NaN values are left out (undefined).

    ``store_entries``: files of the result store, which are written once and never changed (a
    new version is a new file): in a local artifact store they are hard links, not copies (a
    job's entries are about 12 MB at 50 tests, a robustness study's about 1 GB)."""

    params: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    series: dict[str, tuple[Sequence[int], Sequence[float]]] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)
    artifacts: list[tuple[Path, str | None]] = field(default_factory=list)
    store_entries: list[tuple[Path, str | None]] = field(default_factory=list)


# --- a job's and a sweep's params and names ---


MACHINE_PATHS = ("paths", "report.dir", "tracking.root")  # not params: they differ per machine


def params_of(cfg: DictConfig) -> dict[str, str]:
    """The resolved config as ``a.b.c -> value`` MLflow params, with the same keys in every run:
    the variants are one JSON value (their names differ between agent options), a key that does
    not apply is ``none`` (both curriculum options declare every key), machine-specific paths
    are left out (they are in the run's config.yaml). Long values are cut at 6000 characters."""
    flat: dict[str, str] = {}

    def walk(node, prefix):
        if isinstance(node, dict) and prefix != "agent.variants.":
            for k, v in node.items():
                walk(v, f"{prefix}{k}.")
        elif isinstance(node, dict | list):
            flat[prefix[:-1]] = json.dumps(node, sort_keys=True)
        else:
            flat[prefix[:-1]] = "none" if node is None else str(node)

    portable = cfg.copy()
    with open_dict(portable):
        for key in MACHINE_PATHS:
            section, _, name = key.rpartition(".")
            del (portable[section] if section else portable)[name]
    walk(OmegaConf.to_container(portable, resolve=True), "")
    return {k: v[:6000] for k, v in flat.items()}


def map_label(cfg: DictConfig) -> str:
    """The lake a config runs on: a shipped map's name or a file, ``generated 7`` for the map
    ``env.generator.seed=7`` makes."""
    return f"generated {cfg.env.generator.seed}" if cfg.env.map == "generated" else str(cfg.env.map)


def job_name(cfg: DictConfig, agent: str) -> str:
    """``all-cl_on-seed0``; a study's job also names its map and factor level (``map generated 3
    · n_e=10 · all-cl_on-seed0``, ``defaults`` for the replication's)."""
    curriculum = "on" if cfg.curriculum.enabled else "off"
    name = f"{agent}-cl_{curriculum}-seed{cfg.seed}"
    study = cfg.get("study")
    if study is None:
        return name
    level = "defaults" if study.factor is None else f"{study.factor}={study.level}"
    return f"{map_label(cfg)} · {level} · {name}"


def _provenance(commit: str, overrides: list[str]) -> dict[str, str]:
    """The overrides, the commit the code is at (``-dirty``: with uncommitted changes) and the
    tags of the run page's Source field: ``python -m ffrepro`` at the commit."""
    return {"overrides": " ".join(overrides) or "(none)", "git_commit": commit,
            GIT_COMMIT: commit.removesuffix("-dirty"), SOURCE_NAME: "python -m ffrepro",
            SOURCE_TYPE: "LOCAL"}  # fmt: skip


def job_tags(cfg: DictConfig, agent: str, variants: list[str], overrides: list[str],
             code_version: str, commit: str) -> dict[str, str]:  # fmt: skip
    """A job run's tags: what it ran (agent, variants, curriculum, seed, tests, stage), the
    hash of the code that computes results, and :func:`_provenance`."""
    return {
        "agent": agent, "variants": ",".join(variants),
        "curriculum": "on" if cfg.curriculum.enabled else "off", "seed": str(cfg.seed),
        "tests": str(cfg.tests), "stage": cfg.stage, "code_version": code_version,
    } | _provenance(commit, overrides)  # fmt: skip


def sweep_tags(sweep_dir: Path, overrides: list[str], commit: str) -> dict[str, str]:
    """A sweep run's tags: ``kind=sweep`` (what ``report.sweep=latest`` searches), its folder
    and :func:`_provenance`."""
    return {"kind": "sweep", "sweep_dir": str(sweep_dir.resolve())} | _provenance(commit, overrides)


ALWAYS = ("seed", "tests", "map")  # a sweep's params, swept or not


def _swept(cfg: DictConfig) -> dict[str, str]:
    """A sweep's overrides (``key=value`` from the command line, then an experiment's sweeper
    params), ``+``/``~`` prefixes dropped (MLflow refuses them in keys)."""
    params = {}
    for item in cfg.hydra.overrides.task:
        key, _, value = item.partition("=")
        params.setdefault(key.lstrip("+~"), value)
    for key, value in (cfg.hydra.sweeper.get("params") or {}).items():
        params.setdefault(str(key), str(value))
    return params


def sweep_params(cfg: DictConfig) -> dict[str, str]:
    """A sweep's params: its overrides, and ``seed``, ``tests`` and ``map`` as the config sets
    them where they are not swept (a robustness study's maps: ``generated 1,2``)."""
    params = _swept(cfg)
    study = cfg.get("study")
    lake = f"generated {','.join(map(str, study.maps))}" if study else map_label(cfg)
    for key, value in zip(ALWAYS, (cfg.seed, cfg.tests, lake), strict=True):
        params.setdefault(key, str(value))
    return params


def sweep_name(cfg: DictConfig, started: float) -> str:
    """``seed=1 · agent=all curriculum=on,off · 12-21 23:50``: the seed (one, or the swept
    values), the other overrides and when the sweep started."""
    swept = _swept(cfg)
    seed = swept.pop("seed", str(cfg.seed))
    when = time.strftime("%m-%d %H:%M", time.localtime(started))
    return " · ".join([f"seed={seed}", " ".join(f"{k}={v}" for k, v in swept.items()) or "defaults",
                       when])  # fmt: skip


# --- a job's results ---


@dataclass(frozen=True, kw_only=True)
class Headline:
    """A variant's headline numbers in a job (the rest, intervals and per-period convergence
    included, is in the run's summary.json): ``result/<variant>/<field>``."""

    unsafe_pct_steps: float  # % of performed steps (Table 2)
    unsafe_per_1M_steps: float  # the same per million steps (the UI rounds to 3 decimals)
    unsafe_total: int
    goal_rate: float
    converged_share_slippery: float  # NaN (left out) when no period is slippery
    shield_blocks: int  # the job's total
    ff_blocks: int
    retrainings_mean: float
    unsafe_by_cause: dict[str, int]  # unsafe_<source>_<guard> (COUNT_NAMES) -> count


@dataclass(frozen=True, kw_only=True)
class Curves:
    """A variant's per-episode series (means over tests), in bins of ``tracking.
    episodes_per_point`` episodes within each period: ``curve/<variant>/<field>``, ``step`` = the
    bin's first episode (every curve at every episode is in episodes_mean.csv)."""

    reward_mean: tuple[list[int], list[float]]
    reward_eq13: tuple[list[int], list[float]]
    unsafe_count: tuple[list[int], list[float]]
    shield_blocks: tuple[list[int], list[float]]
    ff_blocks: tuple[list[int], list[float]]


@dataclass(frozen=True, kw_only=True)
class PretrainingHeadline:
    """The pretraining's result (§3.3): ``pretrain/<field>``."""

    greedy_success: float
    goal_rate_last_100: float


def job_results(headlines: dict[str, Headline], curves: dict[str, Curves]) -> Logged:
    """Per variant, the headline numbers under ``result/`` and the series under ``curve/``."""
    metrics = {}
    for variant, h in headlines.items():
        values = asdict(h)
        values |= values.pop("unsafe_by_cause")
        metrics |= {f"{RESULT}/{variant}/{k}": float(v) for k, v in values.items()}
    series = {
        f"{CURVE}/{variant}/{f.name}": getattr(c, f.name)
        for variant, c in curves.items()
        for f in fields(c)
    }
    return Logged(metrics=metrics, series=series)


def pretraining(p: PretrainingHeadline) -> Logged:
    return Logged(metrics={f"pretrain/{k}": v for k, v in asdict(p).items()})


# --- a sweep, a study ---


@dataclass(frozen=True)
class Interval:
    value: float
    low: float
    high: float


@dataclass(frozen=True, kw_only=True)
class Table2Row:
    """One variant's row of Table 2: unsafe states in % of performed steps without and with the
    curriculum, and their ratio, each with its interval."""

    variant: str
    label: str  # as the report names it
    wo_cl: Interval
    w_cl: Interval
    ratio: Interval

    def text(self) -> str:
        """``W/o CL 0.001539 [0.001404, 0.001669] | W/ CL ... | ratio ...``: the tag, unrounded."""
        cells = (("W/o CL", self.wo_cl), ("W/ CL", self.w_cl), ("ratio", self.ratio))
        return " | ".join(f"{name} {c.value:.4g} [{c.low:.4g}, {c.high:.4g}]" for name, c in cells)


@dataclass(frozen=True, kw_only=True)
class SweepResults:
    """A sweep's results on its parent run: Table 2 (metrics ``table2/<variant>/<column>``, a tag
    ``table2/<variant>`` per row, the table ``table2.json``), the verdicts (tags ``claim/<id>``) and
    the description (MLflow's note)."""

    table2: list[Table2Row]
    verdicts: dict[str, str]
    note: str


def sweep_results(results: SweepResults) -> Logged:
    """Table 2 in the paper's percent of performed steps (``off``, ``on``, ``ratio``), and
    ``..._per_1M_steps`` beside them, which the UI's three decimals do not round away."""
    metrics, tags = {}, {}
    for row in results.table2:
        for key, cell in (("off", row.wo_cl), ("on", row.w_cl), ("ratio", row.ratio)):
            if not math.isfinite(cell.value):  # (an undefined ratio; MLflow refuses inf)
                continue
            metrics[f"{TABLE2}/{row.variant}/{key}"] = cell.value
            if key != "ratio":
                metrics[f"{TABLE2}/{row.variant}/{key}_per_1M_steps"] = (
                    cell.value * PCT_TO_PER_MILLION
                )
        tags[f"{TABLE2}/{row.variant}"] = row.text()
    tags |= {f"{CLAIM}/{key}": verdict for key, verdict in results.verdicts.items()}
    return Logged(metrics=metrics, tags=tags | {NOTE: results.note})


def table2_columns(rows: list[Table2Row]) -> dict[str, list]:
    """Table 2 as the columns of an MLflow table: variant, label, and value, low and high of
    each cell (``wo_cl``, ``wo_cl_low``, ...)."""
    columns: dict[str, list] = {"variant": [], "label": []}
    for row in rows:
        columns["variant"].append(row.variant)
        columns["label"].append(row.label)
        for key in ("wo_cl", "w_cl", "ratio"):
            cell = getattr(row, key)
            for suffix, value in (("", cell.value), ("_low", cell.low), ("_high", cell.high)):
                columns.setdefault(key + suffix, []).append(value)
    return columns


@dataclass(frozen=True, kw_only=True)
class ClaimCount:
    """A claim's verdicts over the study's maps at the defaults (:mod:`ffrepro.robustness`):
    metrics ``claim/<id>/<field>``, and the sentence as the tag ``claim/<id>``."""

    claim: str
    maps: int
    agree: int
    partly: int
    disagree: int
    not_measurable: int
    sentence: str


def study_results(counts: list[ClaimCount], note: str) -> Logged:
    metrics, tags = {}, {}
    for c in counts:
        numbers = {k: v for k, v in asdict(c).items() if k not in ("claim", "sentence")}
        metrics |= {f"{CLAIM}/{c.claim}/{k}": float(v) for k, v in numbers.items()}
        tags[f"{CLAIM}/{c.claim}"] = c.sentence
    return Logged(metrics=metrics, tags=tags | {NOTE: note})


# --- the list of names (docs/mlflow.md) ---


def names() -> dict[str, list[str]]:
    """Every name this module makes, ``<variant>``, ``<id>`` for the parts that vary, by kind:
    docs/mlflow.md lists them (a test compares). A job's params are its resolved config's keys
    (:func:`params_of`) and ``map_hash``."""
    headline = [f.name for f in fields(Headline) if f.name != "unsafe_by_cause"]
    metrics = [f"{RESULT}/<variant>/{k}" for k in [*headline, *COUNT_NAMES]]
    metrics += [f"pretrain/{f.name}" for f in fields(PretrainingHeadline)] + [WALL_SECONDS]
    metrics += [f"{TABLE2}/<variant>/{k}" for k in
                ("off", "on", "ratio", "off_per_1M_steps", "on_per_1M_steps")]  # fmt: skip
    metrics += [f"{CLAIM}/<id>/{f.name}" for f in fields(ClaimCount)
                if f.name not in ("claim", "sentence")]  # fmt: skip
    provenance = ["overrides", "git_commit", GIT_COMMIT, SOURCE_NAME, SOURCE_TYPE]
    job = ["agent", "variants", "curriculum", "seed", "tests", "stage", "code_version"]
    return {
        "metric": metrics,
        "series": [f"{CURVE}/<variant>/{f.name}" for f in fields(Curves)],
        "sweep param": [*ALWAYS, "<override key>"],
        "job tag": job + provenance,
        "sweep tag": ["kind", "sweep_dir", *provenance, f"{TABLE2}/<variant>", f"{CLAIM}/<id>",
                      NOTE],  # fmt: skip
    }
