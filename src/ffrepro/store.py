"""Content-addressed results: the pretraining cache and what each stage leaves for the next.

A result is stored under ``<root>/<kind>/<key>.npz`` (with a ``.json`` of what made it and the code
version), ``key`` a hash of everything that determines it (the job's config, the map, the code
version: :meth:`ffrepro.context.JobContext.pretrain_key`). Entries are compact (:data:`FORMAT`):
each array in the narrowest type that holds its values exactly (integers by their range, float64
that round-trips through float32 as float32), zlib-compressed, widened back on reading, so a
result reads back bit for bit. Entries of the format before (full types, uncompressed) read as
they are.
Pretraining is the cache: any later job, in any process or launcher, that would pretrain the same
thing loads it instead, and a per-key file lock makes concurrent jobs with the same key compute it
once. Its Q-tables, which only a later runtime (or Fig. 9's trace) reads, are an entry of their own
(:data:`Q_TABLES`, the pretraining's key), which a sweep's end removes unless
``store.keep_pretraining_q_tables``; in entries written before, they are the pretraining's ``q``.
Runtime results are stored and reused the same way (a sweep run again redoes only the unfinished
jobs).

Files are written through a temporary file and a rename, so an interrupted job never leaves a
half-written one; a report's folder is built whole in a temporary sibling and swapped in
(:func:`folder_replaced`). Each ``.npz`` carries a SHA-256 of its arrays (:data:`CHECKSUM`); one
that does not read back whole (truncated, a flipped bit, not a zip at all) is reported in one line
naming it, set aside as ``<name>.npz.corrupt`` and treated as absent, so the caller computes it
again.

The locks are :class:`filelock.FileLock`: ``flock`` where the filesystem has it (local disks,
NFS with its lock manager), else a lock file that names its holder's host and process, which a
later job on that host takes over once that process is gone (filesystems without ``flock``).
"""

from __future__ import annotations

import argparse
import ctypes
import datetime
import errno
import hashlib
import json
import os
import shutil
import sys
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from filelock import FileLock

from ffrepro import source_hash

#: The array that holds the SHA-256 of the others in every ``.npz`` written here.
CHECKSUM = "__sha256__"
#: The array of a compact store entry that names each array's type before narrowing (a JSON map).
DTYPES = "__dtypes__"
#: The entry format :meth:`Store.save` writes (in each entry's ``.json``; none: the one before).
FORMAT = 2
#: The kind of a pretraining's Q-tables (keyed by the pretraining's key); the pretraining is
#: :data:`PRETRAIN`, whose entries written before them hold their Q-tables as ``q``.
Q_TABLES, PRETRAIN = "pretrain_q", "pretrain"
_NARROW_INTS = (np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.uint64)


def narrowest(value: np.ndarray) -> np.ndarray:
    """``value`` in the narrowest type that holds it exactly: integers by their range, float64
    as float32 where every value round-trips bit for bit; anything else as it is."""
    if value.size and value.dtype.kind in "iu":
        low, high = value.min(), value.max()
        for dtype in _NARROW_INTS:
            info = np.iinfo(dtype)
            if dtype().itemsize < value.itemsize and info.min <= low and high <= info.max:
                return value.astype(dtype)
    if value.size and value.dtype == np.float64:
        with np.errstate(over="ignore"):  # (out of float32's range: not narrowed)
            single = value.astype(np.float32)
        if np.array_equal(single.astype(np.float64).view(np.int64), value.view(np.int64)):
            return single
    return value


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


@contextmanager
def folder_replaced(path: str | Path) -> Iterator[Path]:
    """A new version of the folder ``path``, written into a hidden sibling that starts as a copy
    of it (a file the writer leaves alone, as a report's hand-written notes, stays as it was) and
    then takes its place whole: a reader sees the old folder or the new one, never a mix. A
    writer that raises leaves the old folder as it was and no sibling; a copy or swap that fails
    is :class:`CannotWrite` naming ``path``."""
    path = Path(path)
    draft = path.with_name(f".{path.name}.new{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(draft, ignore_errors=True)  # (a killed build's, under a reused pid)
        if path.is_dir():
            shutil.copytree(path, draft, symlinks=True)
        else:
            draft.mkdir()
    except OSError as err:
        shutil.rmtree(draft, ignore_errors=True)
        raise CannotWrite(err.errno, err.strerror or str(err), str(path)) from None
    try:
        yield draft
    except CannotWrite as err:  # (named as the file it was to become)
        written = Path(err.filename)
        if not written.is_relative_to(draft):
            raise
        raise CannotWrite(err.errno, err.strerror, str(path / written.relative_to(draft))) from None
    else:
        _swap_in(draft, path)
    finally:
        shutil.rmtree(draft, ignore_errors=True)  # (after the swap: the old folder)


def _swap_in(draft: Path, path: Path) -> None:
    """``draft`` as ``path``; the old ``path`` (if any) left as ``draft``. Atomic where the
    system exchanges two names at once (Linux ``renameat2``), else two renames."""
    try:
        if not path.exists():
            os.rename(draft, path)
        elif not _exchange(draft, path):
            old = path.with_name(f".{path.name}.old{os.getpid()}")
            os.rename(path, old)
            os.rename(draft, path)
            os.rename(old, draft)
    except OSError as err:
        raise CannotWrite(err.errno, err.strerror or str(err), str(path)) from None


def _exchange(a: Path, b: Path) -> bool:
    """Swap the names ``a`` and ``b`` in one step; False where the system or file system cannot
    (no ``renameat2``, or ``EINVAL``: NFS, older kernels)."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_cwd, exchange = -100, 2  # AT_FDCWD, RENAME_EXCHANGE
    if renameat2(at_cwd, os.fsencode(a), at_cwd, os.fsencode(b), exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS):
        return False
    raise OSError(code, os.strerror(code), str(b))


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` (zlib-compressed) and their checksum to ``path`` atomically."""
    path = Path(path)
    arrays = {name: np.asarray(value) for name, value in arrays.items()}
    content = arrays | {CHECKSUM: np.array(digest(arrays))}

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **content)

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
            return widened(read_npz(path))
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
        """Store ``arrays`` compact (:data:`FORMAT`); the ``.json`` gets ``meta``, the format
        and the code version (:func:`ffrepro.source_hash`)."""
        path = self.path(kind, key)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = meta | {"format": FORMAT, "code": source_hash()}
        meta_text = json.dumps(meta, indent=1, sort_keys=True, default=str)
        write_text(path.with_suffix(".json"), meta_text)
        arrays = {name: np.asarray(value) for name, value in arrays.items()}
        dtypes = {name: value.dtype.str for name, value in arrays.items()}
        narrow = {name: narrowest(value) for name, value in arrays.items()}
        return write_npz(path, narrow | {DTYPES: np.array(json.dumps(dtypes, sort_keys=True))})

    def remove_q_tables(self, key: str, dry_run: bool = False) -> int:
        """Remove the Q-tables of the pretraining ``key`` (their entry; in a pretraining entry
        written before, its ``q``), under the pretraining's lock. Returns the bytes freed (or
        that would be)."""
        with self.locked(PRETRAIN, key):
            own = self.path(Q_TABLES, key)
            files = [p for p in (own, own.with_suffix(".json")) if p.exists()]
            freed = sum(p.stat().st_size for p in files)
            inside = q_inside(self.path(PRETRAIN, key))
            if not dry_run:
                for path in files:
                    path.unlink()
                if inside:
                    _strip_q(self.path(PRETRAIN, key))
            return freed + inside


def widened(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A compact entry's arrays in their types before narrowing (an older entry: as it is)."""
    dtypes = arrays.pop(DTYPES, None)
    if dtypes is None:
        return arrays
    return {name: arrays[name].astype(dtype, copy=False)
            for name, dtype in json.loads(str(dtypes)).items()}


def q_inside(path: Path) -> int:
    """The compressed bytes of the ``q`` inside a pretraining entry written before
    :data:`Q_TABLES` (0: none, or no such entry)."""
    try:
        with zipfile.ZipFile(path) as archive:
            return archive.getinfo("q.npy").compress_size
    except (OSError, KeyError, zipfile.BadZipFile):
        return 0


def _strip_q(path: Path) -> None:
    """Write the pretraining entry at ``path`` again without its ``q`` (its other arrays as they
    are stored, its checksum anew); a damaged one is left for its next reader to set aside."""
    try:
        arrays = read_npz(path)
    except Damaged:
        return
    arrays.pop("q", None)
    if DTYPES in arrays:
        dtypes = json.loads(str(arrays[DTYPES]))
        dtypes.pop("q", None)
        arrays[DTYPES] = np.array(json.dumps(dtypes, sort_keys=True))
    write_npz(path, arrays)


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


# python -m ffrepro.store du | verify | gc: the store's housekeeping.


def entries(root: Path) -> Iterator[tuple[str, Path, dict]]:
    """Every entry of the store at ``root``: its kind, its ``.npz`` and its ``.json`` (empty
    when missing or unreadable)."""
    for path in sorted(root.glob("*/*.npz")):
        try:
            meta = json.loads(path.with_suffix(".json").read_text())
        except (OSError, ValueError):
            meta = {}
        yield path.parent.name, path, meta


def code_of(meta: dict) -> str:
    """The code version an entry was computed with (``unknown``: written before :data:`FORMAT`
    2, which recorded none)."""
    return str(meta.get("code", "unknown"))


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in (path, path.with_suffix(".json")) if p.exists())


def _mb(n: int) -> str:
    return f"{n / 1e6:,.1f} MB"


def du(root: Path) -> None:
    """Bytes by kind and by code version (the current one marked), and in all."""
    current = source_hash()
    by_kind, by_code, total, count, old_q = {}, {}, 0, 0, 0
    for kind, path, meta in entries(root):
        size = _size(path)
        inside = q_inside(path) if kind == PRETRAIN else 0  # (an entry written before)
        by_kind[kind] = by_kind.get(kind, 0) + size - inside
        if inside:
            by_kind[Q_TABLES] = by_kind.get(Q_TABLES, 0) + inside
            old_q += inside
        code = code_of(meta)
        by_code[code] = by_code.get(code, 0) + size
        total, count = total + size, count + 1
    set_aside = sorted(root.glob("*/*.npz.corrupt"))
    print(f"store {root}: {count} entries, {_mb(total)}")
    for kind, size in sorted(by_kind.items()):
        print(f"  kind {kind:12s} {_mb(size):>12s}")
    if old_q:
        print(f"  ({_mb(old_q)} of {Q_TABLES} inside {PRETRAIN} entries written before: "
              "gc --q-tables removes them)")
    for code, size in sorted(by_code.items()):
        mark = "  (this code version)" if code == current else ""
        print(f"  code {code:16s} {_mb(size):>12s}{mark}")
    if set_aside:
        size = sum(p.stat().st_size for p in set_aside)
        print(f"  set aside as damaged: {len(set_aside)} files, {_mb(size)}")


def verify(root: Path) -> int:
    """Read every entry back against its checksum; one line per damaged one. Returns the number
    damaged (left in place: gc or the next job that needs it sets them aside)."""
    damaged = count = 0
    for _, path, _ in entries(root):
        count += 1
        try:
            read_npz(path)
        except Damaged as err:
            damaged += 1
            print(f"damaged: {err}")
    print(f"verify {root}: {count} entries, {damaged} damaged")
    return damaged


def gc(root: Path, older_than: float | None = None, dry_run: bool = False) -> int:
    """Remove the entries of other code versions (and files set aside as damaged); with
    ``older_than`` (a POSIX time) instead those written before it. Says what it frees first.
    Returns the bytes freed (or that would be)."""
    current = source_hash()
    doomed = []
    for _, path, meta in entries(root):
        stale = (path.stat().st_mtime < older_than) if older_than is not None \
            else code_of(meta) != current
        if stale:
            doomed += [p for p in (path, path.with_suffix(".json")) if p.exists()]
    if older_than is None:
        doomed += sorted(root.glob("*/*.npz.corrupt"))
    freed = sum(p.stat().st_size for p in doomed)
    what = f"before {_date(older_than)}" if older_than is not None else \
        f"of code versions other than {current}, and damaged files"
    verb = "would free" if dry_run else "frees"
    print(f"gc {root}: {len(doomed)} files {what}; {verb} {_mb(freed)}")
    if not dry_run:
        for path in doomed:
            path.unlink(missing_ok=True)
    return freed


def gc_q_tables(root: Path, dry_run: bool = False) -> int:
    """Remove every pretraining's Q-tables (a later runtime of such a pretraining pretrains again,
    to the same numbers). Says what it frees first; returns the bytes freed (or that would be)."""
    store = Store(root)
    keys = sorted({p.stem for p in root.glob(f"{Q_TABLES}/*.npz")}
                  | {p.stem for p in root.glob(f"{PRETRAIN}/*.npz") if q_inside(p)})
    freed = sum(store.remove_q_tables(key, dry_run=True) for key in keys)
    verb = "would free" if dry_run else "frees"
    print(f"gc {root}: the Q-tables of {len(keys)} pretrainings; {verb} {_mb(freed)}")
    if not dry_run:
        for key in keys:
            store.remove_q_tables(key)
    return freed


def _date(when: float) -> str:
    return datetime.datetime.fromtimestamp(when, datetime.UTC).isoformat()


def _parse_date(text: str) -> float:
    try:
        when = datetime.datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a date (YYYY-MM-DD[THH:MM]): {text!r}") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=datetime.UTC)
    return when.timestamp()


def main(argv: list[str] | None = None) -> int:
    default = os.environ.get("FFREPRO_STORE", ".ffrepro")
    parser = argparse.ArgumentParser(
        prog="python -m ffrepro.store", description="The result store's housekeeping.")
    parser.add_argument("--store", default=default,
                        help=f"the store's folder ($FFREPRO_STORE or ./.ffrepro: {default})")
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("du", help="size by kind and by code version")
    commands.add_parser("verify", help="check every entry's checksum (exit 1 if one is damaged)")
    collect = commands.add_parser(
        "gc", help="remove entries of other code versions (or older than a date)")
    which = collect.add_mutually_exclusive_group()
    which.add_argument("--older-than", type=_parse_date, metavar="DATE",
                       help="remove the entries written before DATE (UTC) instead")
    which.add_argument("--q-tables", action="store_true",
                       help="remove the pretrainings' Q-tables instead (a cache: a later runtime "
                            "of theirs pretrains again)")
    collect.add_argument("--dry-run", action="store_true", help="say what it frees, remove nothing")
    args = parser.parse_args(argv)
    root = Path(args.store)
    if not root.is_dir():
        parser.exit(2, f"python -m ffrepro.store: no store at {root} (--store or FFREPRO_STORE)\n")
    if args.command == "du":
        du(root)
    elif args.command == "verify":
        return 1 if verify(root) else 0
    elif args.q_tables:
        gc_q_tables(root, args.dry_run)
    else:
        gc(root, args.older_than, args.dry_run)
    return 0


if __name__ == "__main__":
    sys.exit(main())
