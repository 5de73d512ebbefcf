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
    """``root / name``, or :class:`~ffrepro.config.ConfigError` naming ``setting`` when
    :func:`unsafe_name` refuses ``name`` or the folder resolves outside ``root`` (a link)."""
    from ffrepro.config import ConfigError

    why = unsafe_name(str(name))
    folder = Path(root) / str(name)
    if why is None and not folder.resolve().is_relative_to(Path(root).resolve()):
        why = f"leads outside {root} (through a link)"
    if why is not None:
        raise ConfigError(f"{setting}={str(name)!r}: {why}")
    return folder
