"""Content-addressed results: the pretraining cache and what each stage leaves for the next.

A result is stored under ``<root>/<kind>/<key>.npz`` (with a ``.json`` of what made it), ``key`` a
hash of everything that determines it (config values, the map, the code version). Pretraining is
the cache: any later job, in any process or launcher, that would pretrain the same thing loads it
instead, and a per-key file lock makes concurrent jobs with the same key compute it once. Runtime
results are stored for the later stages and recomputed by every runtime stage. The ``.npz`` goes
through a temporary file and a rename, so an interrupted job never leaves a half-written result.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np


def key_of(payload: dict) -> str:
    """A stable hash of a JSON-serialisable description."""
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class Store:
    def __init__(self, root: str | Path):
        self.root = Path(root)

    def path(self, kind: str, key: str) -> Path:
        return self.root / kind / f"{key}.npz"

    @contextmanager
    def locked(self, kind: str, key: str) -> Iterator[None]:
        """Hold the key's lock: others with the same key wait, then find the result stored."""
        lock = self.root / kind / f"{key}.lock"
        lock.parent.mkdir(parents=True, exist_ok=True)
        with open(lock, "w") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def load(self, kind: str, key: str) -> dict[str, np.ndarray] | None:
        path = self.path(kind, key)
        if not path.exists():
            return None
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}

    def save(self, kind: str, key: str, arrays: dict[str, np.ndarray], meta: dict) -> Path:
        path = self.path(kind, key)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
        np.savez_compressed(tmp, **arrays)
        path.with_suffix(".json").write_text(
            json.dumps(meta, indent=1, sort_keys=True, default=str)
        )
        os.replace(tmp, path)
        return path
