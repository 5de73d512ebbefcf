"""Content-addressed results: the pretraining cache and what each stage leaves for the next.

A result is stored under ``<root>/<kind>/<key>.npz`` (uncompressed; with a ``.json`` of what made
it), ``key`` a hash of everything that determines it (config values, the map, the code version).
Pretraining is the cache: any later job, in any process or launcher, that would pretrain the same
thing loads it instead, and a per-key file lock makes concurrent jobs with the same key compute it
once. Runtime results are stored and reused the same way (a sweep run again redoes only the
unfinished jobs).

Files are written through a temporary file and a rename, so an interrupted job never leaves a
half-written one. Each ``.npz`` carries a SHA-256 of its arrays (:data:`CHECKSUM`); one that does
not read back whole (truncated, a flipped bit, not a zip at all) is reported in one line naming
it, set aside as ``<name>.npz.corrupt`` and treated as absent, so the caller computes it again.

The locks are :class:`filelock.FileLock`: ``flock`` where the filesystem has it (local disks,
NFS with its lock manager), else a lock file that names its holder's host and process, which a
later job on that host takes over once that process is gone (filesystems without ``flock``).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from filelock import FileLock

#: The array that holds the SHA-256 of the others in every ``.npz`` written here.
CHECKSUM = "__sha256__"


def key_of(payload: dict) -> str:
    """A stable hash of a JSON-serialisable description."""
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class Damaged(Exception):
    """A file that does not read back as it was written; ``str()`` names the file and why."""

    def __init__(self, path: Path, reason: str):
        self.path, self.reason = Path(path), reason
        super().__init__(f"{path}: {reason}")


def digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the arrays' names, dtypes, shapes and bytes."""
    sha = hashlib.sha256()
    for name in sorted(arrays):
        value = np.ascontiguousarray(arrays[name])
        sha.update(f"{name}|{value.dtype.str}|{value.shape}|".encode())
        sha.update(value.tobytes())
    return sha.hexdigest()


class CannotWrite(OSError):
    """A file that could not be written (a full disk, a read-only folder); ``str()`` is one line
    naming it. Nothing half-written is left under its name."""

    def __str__(self) -> str:
        return f"{self.filename}: cannot write it ({self.strerror})"


def _replace_from_temporary(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as err:  # (ENOSPC names no file)
        if isinstance(err, CannotWrite):
            raise
        raise CannotWrite(err.errno, err.strerror or str(err), str(path)) from None
    finally:
        tmp.unlink(missing_ok=True)


def write_via_temporary(path: str | Path, write) -> Path:
    """``write(tmp)`` into a temporary file beside ``path``, then renamed to ``path``: a reader
    sees the old file or the whole new one; a failure is :class:`CannotWrite`."""
    path = Path(path)
    _replace_from_temporary(path, write)
    return path


def write_npz(path: str | Path, arrays: dict[str, np.ndarray], compress: bool = True) -> Path:
    """Write ``arrays`` and their checksum to ``path`` atomically; ``compress=False`` skips
    zlib (the store's large entries: 0.3-0.6 s an entry faster, 2-6 times the size)."""
    path = Path(path)
    arrays = {name: np.asarray(value) for name, value in arrays.items()}
    content = arrays | {CHECKSUM: np.array(digest(arrays))}

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            (np.savez_compressed if compress else np.savez)(handle, **content)

    _replace_from_temporary(path, write)
    return path


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    path = Path(path)
    _replace_from_temporary(path, lambda tmp: tmp.write_text(text))
    return path


def read_npz(path: str | Path, unchecked_ok: bool = False) -> dict[str, np.ndarray]:
    """Every array of an ``.npz``, checked against its checksum; raises :class:`Damaged`.

    ``unchecked_ok`` accepts a file without a checksum (written before there were any) that
    reads back whole: the job folders of older sweeps.
    """
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):  # a plain .npy
            raise ValueError("not an .npz archive")
        with data:
            arrays = {name: data[name] for name in data.files}
    except (FileNotFoundError, PermissionError):
        raise
    except Exception as err:  # whatever a damaged archive makes zipfile, zlib or numpy raise
        raise Damaged(path, str(err) or type(err).__name__) from None
    stored = arrays.pop(CHECKSUM, None)
    if stored is None and not unchecked_ok:
        raise Damaged(path, "no checksum")
    if stored is not None and str(stored) != digest(arrays):
        raise Damaged(path, "checksum mismatch")
    return arrays


def corrupt_path(path: Path) -> Path:
    return path.with_name(path.name + ".corrupt")


def set_aside(err: Damaged, then: str = "computing it again") -> Path:
    """Rename a damaged file to ``<name>.corrupt`` and say so in one line on stderr."""
    target = corrupt_path(err.path)
    try:
        os.replace(err.path, target)
    except FileNotFoundError:  # another job set it aside first
        pass
    print(
        f"ffrepro: damaged file {err.path} ({err.reason}): set aside as {target.name}; {then}",
        file=sys.stderr,
        flush=True,
    )
    return target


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
        with FileLock(lock):
            yield

    def load(self, kind: str, key: str) -> dict[str, np.ndarray] | None:
        """The stored arrays, or None when absent or damaged (then set aside: see
        :meth:`damaged`)."""
        path = self.path(kind, key)
        try:
            return read_npz(path)
        except FileNotFoundError:
            return None
        except Damaged as err:
            set_aside(err)
            return None

    def damaged(self, kind: str, key: str) -> bool:
        """True when the entry was set aside as damaged and not stored again since."""
        path = self.path(kind, key)
        return not path.exists() and corrupt_path(path).exists()

    def save(self, kind: str, key: str, arrays: dict[str, np.ndarray], meta: dict) -> Path:
        path = self.path(kind, key)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta_text = json.dumps(meta, indent=1, sort_keys=True, default=str)
        write_text(path.with_suffix(".json"), meta_text)
        return write_npz(path, arrays, compress=False)  # (zlib: 0.3-0.6 s an entry)


class NotFinite(ValueError):
    """A result with inf or NaN in it; ``str()`` names the result and the array."""


def finite(arrays: dict[str, np.ndarray], what: str) -> dict[str, np.ndarray]:
    """``arrays``, checked to hold only finite numbers before they are stored (a later job would
    trust them); else :class:`NotFinite` in one line."""
    for name, value in arrays.items():
        value = np.asarray(value)
        if value.dtype.kind in "fc" and not np.isfinite(value).all():
            bad = int(value.size - np.isfinite(value).sum())
            raise NotFinite(
                f"the {what} has {bad} non-finite values (inf or NaN) in {name!r}: a setting "
                "makes its arithmetic overflow; nothing stored"
            )
    return arrays
