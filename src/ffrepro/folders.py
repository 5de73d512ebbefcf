"""Run and sweep folders that no other process shares.

Hydra names them after the second they start (``multirun/<date>/<H-M-S>``), so two sweeps started
in the same second would share one folder, parent run and report. ``${ffrepro.fresh:<folder>}``
creates ``<folder>`` exclusively, or ``<folder>-2``, ``<folder>-3``, ... when another process got
there first, and stands for the folder it made. It is resolved once per sweep: Hydra copies the
resolver cache into each job's config, in launcher processes (joblib, submitit) too, so every job
of a sweep sees the same folder.
"""

from __future__ import annotations

import itertools
from pathlib import Path

from omegaconf import OmegaConf

RESOLVER = "ffrepro.fresh"


def fresh(folder: str) -> str:
    """Create ``folder`` (or the first free ``folder-N``, N >= 2) and return its path."""
    base = Path(folder)
    base.parent.mkdir(parents=True, exist_ok=True)
    for n in itertools.count(1):
        candidate = base if n == 1 else base.with_name(f"{base.name}-{n}")
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return str(candidate)
    raise AssertionError("unreachable")


def register() -> None:
    """Make ``${ffrepro.fresh:...}`` known to OmegaConf (before Hydra composes a config)."""
    if not OmegaConf.has_resolver(RESOLVER):
        OmegaConf.register_new_resolver(RESOLVER, fresh, use_cache=True)
