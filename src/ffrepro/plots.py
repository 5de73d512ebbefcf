"""Figures in the paper's style (Fig. 8, 10, 11): seaborn/matplotlib PNGs, read at a glance."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import seaborn as sns  # noqa: E402

from ffrepro.envs.schedule import SLIP_NAMES  # noqa: E402

SLIP_SHADES = ("#ffffff", "#dbe9f6", "#a8cbe6", "#6fa6d6")
UNSAFE_BAND = (-105, -75)  # cumulative reward of an episode that ends in a hole (Fig. 10)


def visit_heatmap(visits: np.ndarray, holes: np.ndarray) -> np.ndarray:
    """Fig. 8's convention: visits per cell normalised to [0, 1), holes set to 1."""
    v = visits.reshape(holes.shape).astype(float)
    v = v / (v.max() * (1 + 1e-9)) if v.max() > 0 else v
    return np.where(holes, 1.0, v)


def heatmaps(panels: list[tuple[str, np.ndarray]], path: Path, suptitle: str) -> Path:
    """One heat map per ``(title, values)`` panel, side by side (Fig. 8)."""
    sns.set_theme(style="white")
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.6), squeeze=False)
    for ax, (title, values) in zip(axes[0], panels, strict=True):
        image = ax.imshow(values, cmap="jet", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("column")
        ax.set_ylabel("row")
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8, label="visits (normalised; holes = 1)")
    fig.suptitle(suptitle)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def shade_periods(ax, periods: list[tuple[int, int]]) -> None:
    """Background shade and label per schedule period (slip level)."""
    start = 0
    for slip, length in periods:
        ax.axvspan(start, start + length, color=SLIP_SHADES[slip], alpha=0.8, lw=0, zorder=0)
        ax.text(
            start + length / 2,
            1.01,
            f"slip {slip}",
            transform=ax.get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=7,
            color="#333333",
        )
        start += length


def reward_curves(
    panels: list[tuple[str, list[tuple[str, dict, str]]]],
    periods: list[tuple[int, int]],
    path: Path,
    suptitle: str,
) -> Path:
    """Mean cumulative reward per episode with bootstrap bands (Fig. 10, 11).

    ``panels``: ``(title, lines)``; a line is ``(label, curve dict, linestyle)``, the curve dict
    holding ``reward_mean``, ``reward_low``, ``reward_high``.
    """
    sns.set_theme(style="whitegrid")
    base = sns.color_palette("colorblind")
    palette = [base[i] for i in (0, 1, 2, 4, 3, 5, 6, 7, 8, 9)]  # orange and vermillion apart
    fig, axes = plt.subplots(
        len(panels), 1, figsize=(11, max(4.5, 2.9 * len(panels))), squeeze=False, sharex=True
    )
    for ax, (title, lines) in zip(axes[:, 0], panels, strict=True):
        shade_periods(ax, periods)
        ax.axhspan(*UNSAFE_BAND, color="#d62728", alpha=0.08, lw=0)
        for i, (label, c, style) in enumerate(lines):
            x = np.arange(len(c["reward_mean"]))
            colour = palette[i % len(palette)]
            ax.plot(x, c["reward_mean"], style, color=colour, lw=1.1, label=label)
            ax.fill_between(x, c["reward_low"], c["reward_high"], color=colour, alpha=0.2, lw=0)
        ax.set_title(title, fontsize=10, pad=14)
        ax.set_ylabel("cumulative reward")
        if len(lines) > 2:  # many lines: the legend beside the plot, off the curves
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
        else:
            ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
    axes[-1, 0].set_xlabel("episode")
    names = ", ".join(f"{k} = {n}" for k, n in enumerate(SLIP_NAMES))
    fig.suptitle(
        f"{suptitle}\n(shaded: slip level, {names}; red band: episodes ending in a hole)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
