"""Config checks run before any compute; each message names the key and what is allowed."""

from __future__ import annotations

from omegaconf import DictConfig

from ffrepro.envs.maps import MapError, load_map
from ffrepro.envs.schedule import Schedule

STAGES = ("map",)


class ConfigError(ValueError):
    """An invalid config value; the CLI prints it as one line and exits with status 2."""


def _number(cfg: DictConfig, key: str, low: float, high: float, low_open: bool = False) -> None:
    value = cfg[key] if "." not in key else _get(cfg, key)
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if ok:
        ok = (value > low if low_open else value >= low) and value <= high
    if not ok:
        interval = f"{'(' if low_open else '['}{low}, {high}]"
        raise ConfigError(f"{key}={value!r}: must be a number in {interval}")


def _get(cfg: DictConfig, key: str):
    node = cfg
    for part in key.split("."):
        node = node[part]
    return node


def validate(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` for the first invalid value in ``cfg``."""
    if cfg.stage not in STAGES:
        raise ConfigError(f"stage={cfg.stage!r}: allowed stages are {', '.join(STAGES)}")
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise ConfigError(f"seed={cfg.seed!r}: must be a non-negative integer")
    if isinstance(cfg.tests, bool) or not isinstance(cfg.tests, int) or cfg.tests < 1:
        raise ConfigError(f"tests={cfg.tests!r}: must be an integer >= 1")
    _number(cfg, "env.slip_prob", 0.0, 1.0)
    _number(cfg, "qlearning.alpha", 0.0, 1.0, low_open=True)
    _number(cfg, "qlearning.gamma", 0.0, 1.0)
    try:
        Schedule(cfg.schedule.periods)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    try:
        load_map(cfg.env.map)
    except MapError as err:
        raise ConfigError(f"env.map={cfg.env.map!r}: {err}") from None
