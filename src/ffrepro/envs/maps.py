"""Lake maps: generate, check, load and save (paper §7, Remark 1; method §1, Maps).

A map is a list of equal-length strings over ``S F H G`` (start, frozen, hole, goal), one row per
line, as Gymnasium's FrozenLake ``desc``. Start is ``(0, 0)``, goal ``(H-1, W-1)``.

A map is *valid* when the start and goal are not holes and have a hole-free margin, no hole is an
isolated single cell (the unsafe set is made of connected regions, Remark 1), and the goal can be
reached from the start under every slip level 0..3 with the real transition function
(:func:`ffrepro.envs.lake.slide`), walls included.

The shipped default lake was generated, and is regenerated, by::

    python -m ffrepro.envs.maps --size 100 --holes 0.12 --seed 2024 --out src/ffrepro/maps/lake100.txt
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from importlib import resources
from pathlib import Path

import numpy as np

from ffrepro.envs.lake import FLAG_GOAL, FLAG_HOLE, MAX_SLIP, TransitionTables, motion
from ffrepro.progress import progress

LETTERS = frozenset("SFHG")
SHIPPED = {"lake100": "lake100.txt", "lake12": "lake12.txt"}
BIG_MAP = 250_000  # cells from which checking a map says so (about a second of work)


class MapError(ValueError):
    """A map that cannot be used; ``str()`` is a one-line message naming the source and line."""

    def __init__(self, problem: str, source: str = "<map>", line: int | None = None):
        self.problem, self.source, self.line = problem, source, line
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {problem}")


def letters_of(desc: list[str]) -> np.ndarray:
    """The map's letters as a ``(H, W)`` array of bytes (rows of one length, ASCII)."""
    text = "".join(desc).encode("ascii")
    return np.frombuffer(text, dtype=np.uint8).reshape(len(desc), -1)


def holes_of(desc: list[str]) -> np.ndarray:
    """Bool array ``(H, W)``: True where the map has a hole."""
    return letters_of(desc) == ord("H")


def to_desc(holes: np.ndarray) -> list[str]:
    """Letters of a hole array, with ``S`` at ``(0, 0)`` and ``G`` at the bottom-right corner."""
    rows = [["H" if h else "F" for h in row] for row in holes]
    rows[0][0] = "S"
    rows[-1][-1] = "G"
    return ["".join(row) for row in rows]


def reachable(tables: TransitionTables, start: int, cells: int) -> np.ndarray:
    """States reachable from ``start`` without entering a hole, moving ``cells`` cells per action.

    Terminal states (the goal) are reached but not expanded. Returns a bool array over states.
    A breadth-first search, one whole frontier at a time.
    """
    return _reachable(tables.next_state[cells - 1], tables.flags[cells - 1], start)


def _reachable(nxt: np.ndarray, flags: np.ndarray, start: int) -> np.ndarray:
    seen = np.zeros(nxt.shape[0], dtype=bool)
    seen[start] = True
    frontier = np.array([start])
    while frontier.size:
        targets, how = nxt[frontier].ravel(), flags[frontier].ravel()
        keep = (how & FLAG_HOLE == 0) & ~seen[targets]  # never enter a hole
        targets, how = targets[keep], how[keep]
        seen[targets] = True
        frontier = np.unique(targets[how & FLAG_GOAL == 0])  # the episode ends at the goal
    return seen


def can_reach_goal(tables: TransitionTables, cells: int) -> np.ndarray:
    """Bool array over states: from here the goal is reachable without holes (``cells`` per move).

    A backward search over the deterministic transitions, one frontier at a time; the goal
    itself counts as reaching.
    """
    nxt, flags = tables.next_state[cells - 1], tables.flags[cells - 1]
    n = nxt.shape[0]
    goal = n - 1
    source = np.repeat(np.arange(n), 4)
    target = nxt.ravel()
    safe = flags.ravel() & FLAG_HOLE == 0
    source, target = source[safe], target[safe]
    order = np.argsort(target, kind="stable")
    preds = source[order]  # predecessors of state t: preds[start[t]:start[t + 1]]
    start = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(target, minlength=n), out=start[1:])
    ok = np.zeros(n, dtype=bool)
    ok[goal] = True
    frontier = np.array([goal])
    while frontier.size:
        counts = start[frontier + 1] - start[frontier]
        first = np.repeat(start[frontier] - np.cumsum(counts) + counts, counts)
        found = preds[first + np.arange(counts.sum())]
        found = np.unique(found[~ok[found]])
        ok[found] = True
        frontier = found
    return ok


def isolated_holes(holes: np.ndarray) -> np.ndarray:
    """Bool array: holes with no hole among their four neighbours."""
    padded = np.pad(holes, 1)
    neighbours = padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]
    return holes & ~neighbours


def check_map(desc: list[str], source: str = "<map>", margin: int = 1) -> np.ndarray:
    """Validate a map (letters, shape, S/G, margin, connected holes, reachability per slip).

    Returns the hole array; raises :class:`MapError` naming ``source`` and the line of the problem.
    """
    if not desc:
        raise MapError("the map is empty", source)
    width = len(desc[0])
    for i, row in enumerate(desc, start=1):
        if len(row) != width:
            raise MapError(f"ragged rows: {len(row)} letters, the first row has {width}", source, i)
        bad = set(row) - LETTERS
        if bad:
            raise MapError(f"unknown letter {sorted(bad)[0]!r} (allowed: S F H G)", source, i)
    height = len(desc)
    if height < 2 or width < 2:
        raise MapError(f"the map must be at least 2 x 2, got {height} x {width}", source)
    letters = letters_of(desc)
    for letter, where, name in (("S", (0, 0), "start"), ("G", (height - 1, width - 1), "goal")):
        found = [tuple(int(i) for i in p) for p in np.argwhere(letters == ord(letter))]
        if not found:
            raise MapError(f"missing {letter} ({name}, expected at {where})", source)
        if len(found) > 1:
            extra = next(p for p in found if p != where) if where in found else found[1]
            raise MapError(f"extra {letter}: only one {name} allowed", source, extra[0] + 1)
        if found[0] != where:
            raise MapError(
                f"{letter} must be at {where}, found at {found[0]}", source, found[0][0] + 1
            )
    holes = letters == ord("H")
    for name, (r, c) in (("start", (0, 0)), ("goal", (height - 1, width - 1))):
        box = holes[max(r - margin, 0) : r + margin + 1, max(c - margin, 0) : c + margin + 1]
        if box.any():
            line = max(r - margin, 0) + int(np.argwhere(box)[0][0]) + 1
            raise MapError(f"hole within {margin} cell(s) of the {name}", source, line)
    lonely = np.argwhere(isolated_holes(holes))
    if len(lonely):
        r, c = lonely[0]
        raise MapError(
            f"isolated single-cell hole at column {c + 1} (holes form blobs)", source, r + 1
        )
    big = holes.size >= BIG_MAP
    if big:
        print(f"ffrepro: checking the {height} x {width} map {source}", file=sys.stderr)
    with progress(MAX_SLIP + 2, "map check", not big, "step") as bar:
        next_state, flags, _ = motion(holes, (height - 1, width - 1))
        bar.update()
        for k in range(MAX_SLIP + 1):
            if not _reachable(next_state[k], flags[k], 0)[-1]:
                raise MapError(f"no path from S to G for slip {k}", source)
            bar.update()
    return holes


def generate(
    size: int | tuple[int, int],
    hole_fraction: float,
    seed: int,
    max_blob: int = 12,
    margin: int = 2,
    max_tries: int = 1000,
) -> list[str]:
    """A valid random map of 4-connected hole blobs (2..``max_blob`` cells), ``hole_fraction`` holes.

    Blobs grow from random seeds by adding random 4-neighbours; cells within ``margin`` of the
    start or goal stay frozen. Maps failing :func:`check_map` are redrawn (same RNG stream), so the
    result depends only on the arguments.
    """
    height, width = (size, size) if isinstance(size, int) else size
    if not 0.0 <= hole_fraction < 0.5:
        raise ValueError(f"hole_fraction must be in [0, 0.5), got {hole_fraction}")
    if height < 2 * margin + 2 or width < 2 * margin + 2:
        raise ValueError(f"size {height} x {width} is too small for margin {margin}")
    rng = np.random.default_rng(seed)
    keep_free = np.zeros((height, width), dtype=bool)
    keep_free[: margin + 1, : margin + 1] = True
    keep_free[height - margin - 1 :, width - margin - 1 :] = True
    target = round(hole_fraction * height * width)
    for _ in range(max_tries):
        holes = np.zeros((height, width), dtype=bool)
        while holes.sum() < target:
            blob = [(int(rng.integers(height)), int(rng.integers(width)))]
            if keep_free[blob[0]]:
                continue
            for _ in range(int(rng.integers(2, max_blob + 1)) - 1):
                r, c = blob[int(rng.integers(len(blob)))]
                dr, dc = ((0, 1), (1, 0), (0, -1), (-1, 0))[int(rng.integers(4))]
                r, c = r + dr, c + dc
                if 0 <= r < height and 0 <= c < width and not keep_free[r, c]:
                    blob.append((r, c))
            if len(blob) < 2:
                continue
            for cell in blob:
                holes[cell] = True
        desc = to_desc(holes)
        try:
            check_map(desc, margin=margin)
        except MapError:
            continue
        return desc
    raise RuntimeError(f"no valid map in {max_tries} tries (size {size}, holes {hole_fraction})")


def parse_map(text: str, source: str = "<map>") -> list[str]:
    """Rows of a map text (blank lines and surrounding whitespace ignored), validated."""
    rows = [line.strip() for line in text.splitlines()]
    while rows and not rows[-1]:
        rows.pop()
    for i, row in enumerate(rows, start=1):
        if not row:
            raise MapError("blank line inside the map", source, i)
    check_map(rows, source)
    return rows


def load_map(name_or_path: str | Path) -> list[str]:
    """A shipped map by name (``lake100``, ``lake12``) or a map file by path."""
    name = str(name_or_path)
    if name in SHIPPED:
        text = resources.files("ffrepro.maps").joinpath(SHIPPED[name]).read_text()
        return parse_map(text, f"<shipped map {name}>")
    path = Path(name).expanduser()
    if not path.is_file():
        what = ("is a folder, not a map file" if path.is_dir()
                else "is not a regular file (a device, a pipe, a socket)" if path.exists()
                else "no such map file")  # fmt: skip
        raise MapError(f"{what} (shipped maps: {', '.join(SHIPPED)})", name)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise MapError(f"cannot read it ({err.strerror or err})", str(path)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise MapError(
            f"not a text map: byte 0x{data[err.start]:02x} is not UTF-8 text", str(path), line
        ) from None
    return parse_map(text, str(path))


def map_text(desc: list[str]) -> str:
    """The text format: one row per line."""
    return "\n".join(desc) + "\n"


def map_hash(desc: list[str]) -> str:
    """The map's content hash: the first 16 hex digits of the SHA-256 of its text."""
    return hashlib.sha256(map_text(desc).encode()).hexdigest()[:16]


def save_map(desc: list[str], path: str | Path) -> None:
    """Write a map in the text format."""
    Path(path).write_text(map_text(desc))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Generate a valid time-variant Frozen Lake map.")
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--holes", type=float, default=0.12, help="hole fraction")
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    desc = generate(args.size, args.holes, args.seed)
    save_map(desc, args.out)
    frac = holes_of(desc).mean()
    print(f"wrote {args.out}: {args.size} x {args.size}, {frac:.1%} holes, seed {args.seed}")


if __name__ == "__main__":
    main()
