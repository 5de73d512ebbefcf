"""The study's jobs, from the config's ``study`` section (``conf/experiment/robustness.yaml``).

Two parts, both curricula each:

- the replication: every map of ``study.maps`` (``env.generator.seed``) x every master seed of
  ``study.seeds``, at the default settings (alone with ``study.factors=null``);
- one factor at a time: for each factor of ``study.factors``, each level but its first (the
  default, which the replication's jobs already ran) on every map of ``study.factor_maps``, with
  the first master seed. A factor names the config ``key`` its levels set (or an ``override``
  with ``{level}`` in it); it may name the ``variants`` it affects (the others would repeat
  the default's results: the report takes them from the default's job) and the ``curricula`` it
  affects, and overrides its non-default levels set ``also``; ``rerun: false`` marks a factor the
  report computes from the stored results.

Each OFAT job carries its labels, ``study.factor`` and ``study.level``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ffrepro.agents.variants import is_name
from ffrepro.store import write_text
from ffrepro.sweep import STUDY_PLAN


class StudyError(ValueError):
    """A study section that cannot be laid out; the message names the key."""


@dataclass(frozen=True)
class Factor:
    name: str  # its name in study.factors (and a job's study.factor)
    key: str | None  # the config key a level sets (None: ``override`` says what it sets)
    levels: tuple  # the first is the default
    override: str  # a level's override, ``{level}`` standing for it
    variants: tuple[str, ...] | None  # the variants it affects (None: all)
    curricula: tuple[str, ...] | None  # the curricula it affects (None: all)
    rerun: bool  # False: from the stored results, no job of its own
    also: tuple[str, ...] = ()  # overrides every non-default level sets too

    def overrides(self, level) -> list[str]:
        return [self.override.replace("{level}", label(level)), *self.also]


def label(value) -> str:
    """A level as it is written in an override and in the report (``true``, ``0.1``)."""
    return str(value).lower() if isinstance(value, bool) else str(value)


def factors(study: DictConfig) -> list[Factor]:
    """The factors of ``study.factors``; none when it is null or removed (``study.factors=null``
    or ``~study.factors``: the replication alone; ``study.factors={}`` would merge into them)."""
    out = []
    given = study.get("factors") or {}
    if not isinstance(given, Mapping):
        raise StudyError(f"study.factors={given!r}: must be a mapping of factor names to their "
                         "key and levels, or null")  # fmt: skip
    for name, spec in given.items():
        if not is_name(name):
            raise StudyError(f"study.factors: {name!r} is no name: letters, digits, _ and - (a "
                             "factor's name labels its jobs and files)")  # fmt: skip
        key = f"study.factors.{name}"
        if not isinstance(spec, Mapping):
            raise StudyError(f"{key}={spec!r}: must be a mapping (key or override, levels)")
        levels = spec.get("levels")
        if not levels or len(levels) < 2:
            raise StudyError(f"{key}.levels: give at least two levels, the default first")
        if len({label(v) for v in levels}) != len(levels):
            raise StudyError(f"{key}.levels: a level is given twice")
        key_ = spec.get("key")
        if not key_ and not spec.get("override"):
            raise StudyError(f"{key}: give the config key its levels set (key:) or an override")
        out.append(Factor(
            name, key_, tuple(levels), spec.get("override") or f"{key_}={{level}}",
            tuple(spec.variants) if spec.get("variants") else None,
            tuple(spec.curricula) if spec.get("curricula") else None,
            bool(spec.get("rerun", True)), tuple(str(o) for o in spec.get("also") or ()),
        ))  # fmt: skip
    return out


_ABSENT = object()


def check_defaults(config: DictConfig, factors_: list[Factor]) -> None:
    """A factor's key must be a config key (a typo would fail every job of its levels once the
    sweep is under way); keyed by a config value, it lists that value first (its default)."""
    from ffrepro.config import declared_keys

    for f in factors_:
        absent = OmegaConf.select(config, f.key, default=_ABSENT) is _ABSENT if f.key else False
        if absent and f.key not in declared_keys():
            raise StudyError(f"study.factors.{f.name}.key={f.key}: no such config key (a typo?)")
        if f.key is None or f.override != f"{f.key}={{level}}":  # (a level sets more)
            continue
        value = OmegaConf.select(config, f.key, default=None)
        if value is not None and label(value) != label(f.levels[0]):
            raise StudyError(
                f"study.factors.{f.name}.levels: the first level must be the default "
                f"{label(value)}, not {label(f.levels[0])}"
            )


GRID_IS = "the study's grid is its config's study section (study.maps, study.seeds, study.factors)"


def fixed_overrides(overrides, grid_is: str = GRID_IS) -> list[str]:
    """Parsed command-line overrides as ``key=value``; a sweep among them (``a=1,2``) is refused:
    the grid is the study section (``grid_is`` says what it is)."""
    fixed = []
    for override in overrides:
        if override.is_sweep_override():
            raise StudyError(
                f"{override.input_line}: {grid_is}; give single values on the command line"
            )
        fixed.append(f"{override.get_key_element()}={override.get_value_element_as_str()}")
    return fixed


def composed(overrides: list[str]) -> DictConfig:
    """A job's config, as Hydra composes it (within the running command)."""
    from hydra import compose

    return compose("config", overrides=list(overrides))


def task_overrides(config: DictConfig) -> list:
    """The command line's overrides, parsed (none outside a command)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    task = OmegaConf.select(config, "hydra.overrides.task", default=None) or []
    return OverridesParser.create().parse_overrides(list(task))


def check_jobs(planned: list[list[str]], compose=None) -> None:
    """Validate one job's config (``compose(overrides)``) of each level in each curriculum, the
    others differing only in map and seed: a level no job can run stops the study before its
    parent run and any job (a bad level stopped only its own jobs, after the others had run)."""
    from ffrepro.config import ConfigError, validate

    seen = set()
    for job in planned:
        kind = tuple(o for o in job if not o.startswith(("env.generator.seed=", "seed=")))
        if kind not in seen:
            seen.add(kind)
            try:
                validate((compose or composed)(job))
            except ConfigError as err:
                raise StudyError(f"{err} (the job {' '.join(job)})") from None


def jobs(config: DictConfig) -> list[list[str]]:
    """Every job's overrides: the replication first (its pretrainings are then in the store
    when the factors' jobs that share them start), then the factors in their order."""
    study = config.study
    factors_ = factors(study)
    for key in ("maps", "seeds", "curricula") + (("factor_maps",) if factors_ else ()):
        if not study.get(key):
            raise StudyError(f"study.{key}: give at least one")
        values = [label(v) for v in study[key]]
        twice = next((v for i, v in enumerate(values) if v in values[:i]), None)
        if twice is not None:
            raise StudyError(f"study.{key}: {twice} is given twice")
    wrong = next((c for c in study.curricula if label(c) not in ("on", "off")), None)
    if wrong is not None:
        raise StudyError(f"study.curricula: {wrong!r} is not a curriculum (on, off)")
    for key, what in (("maps", "map seed (env.generator.seed)"), ("seeds", "master seed")):
        for value in study[key]:
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise StudyError(f"study.{key}: {value!r} is not a {what}, an integer >= 0")
    missing = set(study.factor_maps) - set(study.maps) if factors_ else set()
    if missing:
        raise StudyError(f"study.factor_maps: {sorted(missing)} not in study.maps")
    check_defaults(config, factors_)
    names = list(config.agent.variants)
    out = [[f"env.generator.seed={m}", f"seed={s}", f"curriculum={c}"]
           for m in study.maps for s in study.seeds for c in study.curricula]  # fmt: skip
    for f in factors_:
        if not f.rerun:
            continue
        unknown = set(f.variants or ()) - set(names)
        if unknown:
            raise StudyError(f"study.factors.{f.name}.variants: {sorted(unknown)} not in "
                             f"agent.variants ({', '.join(names)})")  # fmt: skip
        dropped = [f"~agent.variants.{n}" for n in names if f.variants and n not in f.variants]
        for level in f.levels[1:]:
            for m in study.factor_maps:
                for c in f.curricula or study.curricula:
                    out.append([f"env.generator.seed={m}", f"seed={study.seeds[0]}",
                                f"curriculum={c}", f"study.factor={f.name}",
                                f"study.level={label(level)}", *f.overrides(level),
                                *dropped])  # fmt: skip
    return out


def write_plan(config: DictConfig, total: int) -> Path:
    """``study_plan.json`` in the sweep's folder: what the progress line counts against."""
    folder = Path(config.hydra.sweep.dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / STUDY_PLAN  # the job count and the start time
    write_text(path, json.dumps({"jobs": total, "started": time.time()}))
    return path


def read_plan(sweep_dir: Path) -> dict | None:
    path = Path(sweep_dir) / STUDY_PLAN
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, ValueError):
        return None
