"""Stage ``map``: draw the chosen lake as a PNG and print it as text."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from ffrepro import plots  # noqa: E402
from ffrepro.envs.maps import holes_of  # noqa: E402


def plot_map(desc: list[str], title: str, path: Path) -> None:
    """Holes dark, frozen cells light, start and goal marked."""
    holes = holes_of(desc)
    height, width = holes.shape
    size = min(10.0, max(4.0, width / 10))
    fig, ax = plt.subplots(figsize=(size, size * height / width + 0.6))
    ax.imshow(holes, cmap=ListedColormap(["#dceaf7", "#1e2846"]), interpolation="nearest")
    ax.scatter([0], [0], marker="s", s=60, c="#3a8ee6", label="start S")
    ax.scatter([width - 1], [height - 1], marker="*", s=160, c="#2ca02c", label="goal G")
    ax.set_title(f"{title}: {height} x {width}, {holes.mean():.1%} holes")
    ax.set_xlabel("column")
    ax.set_ylabel("row")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    fig.tight_layout()
    plots.save(fig, path, dpi=120)
    plt.close(fig)


def run(desc: list[str], title: str, out_dir: Path) -> Path:
    path = out_dir / "map.png"
    plot_map(desc, title, path)
    print("\n".join(desc))
    print(
        f"{len(desc)} x {len(desc[0])} lake, {np.mean(holes_of(desc)):.1%} holes; picture: {path}"
    )
    return path
