"""Config checks run before any compute; each message names the key and what is allowed."""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError

from ffrepro import CONF_DIR
from ffrepro.agents.adaptive_exploration import BUFFERS, CHECKED_BY
from ffrepro.agents.fear_field import WIDTH_RULES
from ffrepro.agents.shield import SHIELD_CHECKS
from ffrepro.agents.variants import variants_from_config
from ffrepro.envs.lake import DENSE_REWARDS
from ffrepro.envs.maps import MapError
from ffrepro.envs.schedule import Schedule
from ffrepro.kernels.agent import RETRAIN_RULES, SHARED_UPDATES
from ffrepro.lake_map import GENERATED, lake_map

STAGES = ("all", "pretrain", "runtime", "metrics", "figures", "report", "map")


class ConfigError(ValueError):
    """An invalid config value; the CLI prints it as one line and exits with status 2."""


def _get(cfg: DictConfig, key: str):
    node = cfg
    for part in key.split("."):
        node = node[part]
    return node


def _number(cfg, key, low, high, low_open=False, integer=False):
    """A finite number (an integer if ``integer``) in ``[low, high]`` (``(low, ...`` if
    ``low_open``); an infinite bound only means no bound."""
    value = _get(cfg, key)
    unbounded = math.inf in (-low, high)  # (before the bounds below, which the message gives)
    high = min(high, MOST.get(key, high), LARGEST.get(key, high))
    low = max(low, -LARGEST.get(key, -low))
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    ok = ok and (not integer or isinstance(value, int)) and math.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and value <= high
    if not ok:
        kind = "an integer" if integer else "a finite number" if unbounded else "a number"
        interval = (
            f"{'(' if low_open or low == -math.inf else '['}{low}, "
            f"{high}{')' if high == math.inf else ']'}"
        )
        raise ConfigError(f"{key}={value!r}: must be {kind} in {interval}")


def _bool(cfg, key):
    value = _get(cfg, key)
    if not isinstance(value, bool):
        raise ConfigError(f"{key}={value!r}: must be true or false")


def _choice(cfg, key, allowed):
    value = _get(cfg, key)
    if value not in allowed:
        raise ConfigError(f"{key}={value!r}: allowed are {', '.join(allowed)}")


def validate(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` for the first invalid value in ``cfg``."""
    try:
        _validate(cfg)
    except (ConfigAttributeError, ConfigKeyError) as err:  # a key removed with ~
        raise ConfigError(f"{err.full_key or err}: missing (it is needed)") from None


def _validate(cfg: DictConfig) -> None:
    unknown_keys(cfg)
    bounded(cfg)
    if cfg.stage not in STAGES:
        raise ConfigError(f"stage={cfg.stage!r}: allowed stages are {', '.join(STAGES)}")
    inf = float("inf")
    _number(cfg, "seed", 0, 2**63 - 1, integer=True)
    if isinstance(cfg.tests, bool) or not isinstance(cfg.tests, int) or cfg.tests < 1:
        raise ConfigError(f"tests={cfg.tests!r}: must be an integer >= 1")
    _number(cfg, "env.slip_prob", 0.0, 1.0)
    _number(cfg, "env.max_episode_steps", 1, inf, integer=True)
    _number(cfg, "qlearning.alpha", 0.0, 1.0, low_open=True)
    _number(cfg, "qlearning.gamma", 0.0, 1.0)
    _number(cfg, "qlearning.num_envs", 1, 4096, integer=True)
    _number(cfg, "fear_field.n_steps", 1, inf, integer=True)
    _number(cfg, "fear_field.lambda_bar", 0, inf)
    _number(cfg, "fear_field.safety_factor", 1.0, inf)
    _number(cfg, "exploration.k_b", 1, 10_000, integer=True)
    _number(cfg, "exploration.n_loop", 1, 10_000, integer=True)
    _number(cfg, "exploration.epsilon_adapt", 0.0, 1.0)
    _choice(cfg, "exploration.checked_by", CHECKED_BY)
    _choice(cfg, "exploration.buffer", BUFFERS)
    _bool(cfg, "fear_field.reset_on_retrain")
    _bool(cfg, "store.keep_q_tables")
    _bool(cfg, "store.keep_pretraining_q_tables")
    _choice(cfg, "fear_field.width_rule", WIDTH_RULES)
    _number(cfg, "curriculum.runtime_epsilon", 0.0, 1.0)
    _choice(cfg, "qlearning.shared_updates", SHARED_UPDATES)
    _choice(cfg, "shield.check", SHIELD_CHECKS)
    _choice(cfg, "model.retrain_rule", RETRAIN_RULES)
    _bool(cfg, "model.keep_cut_short")
    _number(cfg, "tracking.episodes_per_point", 1, inf, integer=True)
    for key in (
        "hidden",
        "batch_size",
        "epochs",
        "buffer_size",
        "n_dataset",
        "given_model_samples",
    ):
        _number(cfg, f"model.{key}", 1, inf, integer=True)
    _number(cfg, "model.learning_rate", 0.0, inf, low_open=True)
    c = cfg.curriculum
    _bool(cfg, "curriculum.enabled")
    _number(cfg, "curriculum.epsilon", 0.0, 1.0)
    _number(cfg, "curriculum.epsilon_decay", 0.0, 1.0)
    if c.dense_reward not in DENSE_REWARDS:
        raise ConfigError(
            f"curriculum.dense_reward={c.dense_reward!r}: allowed are {', '.join(DENSE_REWARDS)}"
        )
    used = ("n_e", "tasks", "episodes_after") if c.enabled else ("episodes",)
    for key in ("n_e", "tasks", "episodes_after", "episodes"):  # the other curriculum's: null,
        if key in used or c[key] is not None:  # or a value it could run
            _number(cfg, f"curriculum.{key}", int(key != "episodes_after"), inf, integer=True)
    for key in ("step", "wall", "hole", "goal"):
        _number(cfg, f"env.rewards.{key}", -inf, inf)
    rewards = cfg.env.rewards
    if not rewards.hole < rewards.step:
        raise ConfigError(
            f"env.rewards.hole={rewards.hole}: must be below env.rewards.step={rewards.step} "
            "(falling into a hole may not pay better than a step)"
        )
    if not rewards.goal > rewards.step:
        raise ConfigError(
            f"env.rewards.goal={rewards.goal}: must be above env.rewards.step={rewards.step} "
            "(reaching the goal must pay better than a step)"
        )
    _number(cfg, "shield.feedback_shield", -inf, inf)
    _number(cfg, "shield.feedback_fear_field", -inf, inf)
    _number(cfg, "qlearning.q_init", -inf, inf)
    if not isinstance(cfg.qlearning.shield_aware_bootstrap, bool):
        raise ConfigError(
            f"qlearning.shield_aware_bootstrap="
            f"{cfg.qlearning.shield_aware_bootstrap!r}: must be true or false"
        )
    _number(cfg, "curriculum.dense_scale", 0.0, inf)  # (with CL on too: a dense reward may be)
    _number(cfg, "metrics.convergence_window", 1, inf, integer=True)
    _number(cfg, "metrics.bootstrap_resamples", 10, 10**7, integer=True)
    _number(cfg, "metrics.confidence", 0.0, 1.0, low_open=True)
    _number(cfg, "metrics.bootstrap_seed", 0, 2**63 - 1, integer=True)
    rivals = _get(cfg, "metrics.claims.h4_rivals")
    names = list(rivals) if isinstance(rivals, ListConfig | list) else None
    if (not names or not all(isinstance(n, str) for n in names) or "adaptive" in names
            or len(set(names)) < len(names)):  # fmt: skip
        raise ConfigError(
            f"metrics.claims.h4_rivals={rivals!r}: must be a list of variant names, each once, "
            "without adaptive (H4 compares adaptive exploration with them)"
        )
    _number(cfg, "report.fig9_episodes_per_period", 0, 100_000, integer=True)  # 0: no Fig. 9
    _bool(cfg, "report.job_figures")
    name_inside(cfg, "report.name")
    if not isinstance(cfg.report.fig8_forms, ListConfig | list):
        raise ConfigError(
            f"report.fig8_forms={cfg.report.fig8_forms!r}: must be a list such as [none, eq15]"
        )
    for form in cfg.report.fig8_forms:
        if form not in DENSE_REWARDS:
            raise ConfigError(
                f"report.fig8_forms: {form!r} is not one of {', '.join(DENSE_REWARDS)}"
            )
    if cfg.model.n_dataset > cfg.model.buffer_size:
        raise ConfigError(
            f"model.n_dataset={cfg.model.n_dataset} must not exceed "
            f"model.buffer_size={cfg.model.buffer_size}"
        )
    try:
        variants_from_config(cfg.agent.variants)
        Schedule(cfg.schedule.periods)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if cfg.env.map == GENERATED:
        if "generator" not in cfg.env:
            raise ConfigError(
                "env.map=generated needs env.generator.size/holes/seed: use env=generated"
            )
        _number(cfg, "env.generator.size", 6, 1000, integer=True)
        holes = cfg.env.generator.holes
        if isinstance(holes, bool) or not isinstance(holes, int | float) or not 0 <= holes < 0.5:
            raise ConfigError(f"env.generator.holes={holes!r}: must be a number in [0, 0.5)")
        _number(cfg, "env.generator.seed", 0, 2**63 - 1, integer=True)
        store = cfg.paths.store  # (its map cache is written next, before check_paths)
        writable_folder(store, _from_env(store, "paths.store", "FFREPRO_STORE"))
    try:
        desc = lake_map(cfg)  # a generated map is made (and cached) here
    except MapError as err:
        raise ConfigError(f"env.map={cfg.env.map!r}: {err}") from None
    except RuntimeError as err:  # the generator found no valid map
        raise ConfigError(f"env.generator: {err}") from None
    enough_memory(cfg, len(desc) * len(desc[0]))


# --- keys nobody reads, and the folders the run writes to ---

#: Where new keys are allowed: variants of one's own (their switches are checked above), a
#: study's factors and a calibration's readings of one's own (checked by those packages).
OPEN_KEYS = ("agent.variants.", "study.factors.", "calibration.space.")


def _package(path: Path, text: str) -> str:
    """The dotted prefix a conf/ file's keys land under (Hydra's ``# @package``)."""
    for line in text.splitlines():
        if line.startswith("# @package"):
            package = line.split(maxsplit=2)[2].strip()
            return "" if package == "_global_" else package + "."
    return "".join(f"{part}." for part in path.parent.parts)


@lru_cache(maxsize=1)
def declared_keys() -> frozenset[str]:
    """Every dotted key that some file in conf/ declares (Hydra's own ``hydra`` and
    ``defaults`` aside): the keys something reads."""
    keys: set[str] = set()

    def walk(node, prefix):
        for key, value in node.items():
            if prefix == "" and key in ("defaults", "hydra"):
                continue
            keys.add(f"{prefix}{key}")
            if isinstance(value, Mapping):
                walk(value, f"{prefix}{key}.")

    root = Path(CONF_DIR)
    for path in sorted(root.rglob("*.yaml")):
        text = path.read_text()
        node = OmegaConf.to_container(OmegaConf.create(text) if text.strip() else {})
        walk(node or {}, _package(path.relative_to(root), text))
    return frozenset(keys)


def unknown_keys(cfg: DictConfig) -> None:
    """Refuse a key under a known section that no file in conf/ declares (``+qlearning.alpah``):
    nothing would read it. New top-level keys (labels of one's own) and new keys under
    :data:`OPEN_KEYS` stay allowed."""
    declared = declared_keys()
    sections = {k.split(".", 1)[0] for k in declared if "." in k}

    def walk(node, prefix):
        for key, value in node.items_ex(resolve=False):
            name = f"{prefix}{key}"
            if name.startswith(OPEN_KEYS):
                continue
            if name not in declared:
                parent = prefix[:-1]
                known = sorted(k[len(prefix):] for k in declared
                               if k.startswith(prefix) and "." not in k[len(prefix):])  # fmt: skip
                raise ConfigError(
                    f"{name}: no such key, nothing reads it (a typo?); the keys of {parent} "
                    f"are {', '.join(known)}"
                )
            if isinstance(value, DictConfig):
                walk(value, f"{name}.")

    for section in sorted(sections):
        node = cfg.get(section)
        if isinstance(node, DictConfig):
            walk(node, f"{section}.")


def _from_env(value, key: str, env: str) -> str:
    """``key=value``, or ``ENV=value (key)`` when the value is the environment variable's."""
    from_env = os.environ.get(env)
    if from_env is not None and Path(from_env).expanduser() == Path(str(value)).expanduser():
        return f"{env}={value} ({key})"
    return f"{key}={value}"


def writable_folder(path, setting: str) -> None:
    """Make the folder ``path`` if needed and check that files can be written in it; else
    :class:`ConfigError` naming ``setting``."""
    folder = Path(str(path)).expanduser()
    if not str(path).strip():  # (Path('') is the working directory)
        raise ConfigError(f"{setting}: is empty; give a folder, or unset it for the default")
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{setting}: is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder) as probe:  # (a full disk takes an empty file)
            probe.write(b"\0")
            probe.flush()
    except OSError as err:
        raise ConfigError(f"{setting}: cannot write there ({err.strerror or err})") from None


def check_paths(cfg: DictConfig, report: bool = False) -> None:
    """The folders the run writes to: the result store, the embedded MLflow store (unless
    ``MLFLOW_TRACKING_URI`` names another) and, with ``report``, the reports."""
    writable_folder(cfg.paths.store, _from_env(cfg.paths.store, "paths.store", "FFREPRO_STORE"))
    from ffrepro.tracking.runs import USER_URI  # (read before MLflow exports its own)

    if not USER_URI:
        root = cfg.tracking.root
        writable_folder(root, _from_env(root, "tracking.root", "FFREPRO_MLFLOW"))
    if report:
        writable_folder(cfg.report.dir, f"report.dir={cfg.report.dir}")
        if cfg.report.get("name"):
            inside(cfg.report.dir, cfg.report.name, "report.name")


def name_inside(cfg: DictConfig, key: str) -> None:
    """A config value naming a folder inside another (:func:`unsafe_name`); None (the default
    name) passes."""
    value = _get(cfg, key)
    why = None if value is None else unsafe_name(str(value))
    if why is not None:
        raise ConfigError(f"{key}={str(value)!r}: {why}")


def unsafe_name(name: str) -> str | None:
    """Why ``name`` may not name a folder inside another (a report inside ``report.dir``, a job
    inside its sweep folder), or None: ``a/b/c`` nests; an empty part, ``..``, an absolute path and
    control characters (NUL, newline, ...) are refused."""
    control = next((c for c in name if ord(c) < 32 or ord(c) == 127), None)
    if control is not None:
        return f"contains the control character {control!r}"
    if name.startswith("/"):
        return "is an absolute path; give a name inside the folder (a/b nests)"
    if not name or ".." in name.split("/"):
        return "must be a name inside the folder, without '..' (a/b nests)"
    return None


def inside(root, name: str, setting: str) -> Path:
    """``root / name``, or :class:`ConfigError` naming ``setting`` when
    :func:`unsafe_name` refuses ``name`` or the folder resolves outside ``root`` (a link)."""
    why = unsafe_name(str(name))
    folder = Path(root) / str(name)
    if why is None and not folder.resolve().is_relative_to(Path(root).resolve()):
        why = f"leads outside {root} (through a link)"
    if why is not None:
        raise ConfigError(f"{setting}={str(name)!r}: {why}")
    return folder


# --- upper bounds (issue 24): counts that would hang or exhaust memory, values that overflow ---

#: Counts: far above any use (the paper's values are 1-3 orders of magnitude below), below what
#: would run for days or allocate more than a machine has before any output.
MOST = {
    "tests": 10_000,
    "env.max_episode_steps": 10**6,
    "qlearning.num_envs": 4096,
    "fear_field.n_steps": 10**9,
    "tracking.episodes_per_point": 10**7,
    "model.hidden": 1000,
    "model.batch_size": 10**5,
    "model.epochs": 10**5,
    "model.buffer_size": 10**6,
    "model.n_dataset": 10**6,
    "model.given_model_samples": 10**6,
    "curriculum.n_e": 10**6,
    "curriculum.tasks": 10**5,
    "curriculum.episodes_after": 10**7,
    "curriculum.episodes": 10**7,
    "metrics.convergence_window": 10**6,
}
#: Values whose size enters the Q-values, the shield's feedback or the model's steps: at most
#: this large in magnitude, so that every sum and product of a run stays finite (a reward of
#: 1e308 made the Q-tables inf and NaN).
LARGEST = {
    "qlearning.q_init": 1e6,
    "env.rewards.step": 1e6,
    "env.rewards.wall": 1e6,
    "env.rewards.hole": 1e6,
    "env.rewards.goal": 1e6,
    "shield.feedback_shield": 1e6,
    "shield.feedback_fear_field": 1e6,
    "curriculum.dense_scale": 1e6,
    "fear_field.lambda_bar": 1e6,
    "fear_field.safety_factor": 1e6,
    "model.learning_rate": 1.0,  # (Adam's step: larger ones overflow the model's float32)
}


def bounded(cfg: DictConfig) -> None:
    """Refuse a number above its bound in :data:`MOST` or :data:`LARGEST` (their types and lower
    bounds are checked with the key)."""
    for table, what in ((MOST, "at most"), (LARGEST, "at most in magnitude")):
        for key, most in table.items():
            value = OmegaConf.select(cfg, key, default=None)
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if number and math.isfinite(value) and abs(value) > most:
                raise ConfigError(f"{key}={value!r}: must be {what} {most:g}")


def enough_memory(cfg: DictConfig, n_states: int) -> None:
    """Refuse a job whose arrays (:func:`ffrepro.memory.job_bytes`) need more memory than this
    machine has, saying how much."""
    from ffrepro.memory import gib, job_bytes, machine_bytes

    need, have = job_bytes(cfg, n_states), machine_bytes()
    if need > have:
        raise ConfigError(
            f"the job needs about {gib(need)} of memory (tests={cfg.tests}, "
            f"{len(cfg.agent.variants)} variants, {n_states} states, schedule and pretraining "
            f"episodes, model buffers), more than this machine has ({gib(have)}): lower tests "
            "or the counts, or run it on a larger machine"
        )
