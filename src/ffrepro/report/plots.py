"""Figures in the paper's style (Fig. 8-11): seaborn/matplotlib PNGs, read at a glance.

Drawings only: each takes the numbers it shows (:mod:`ffrepro.report.jobs`) and makes its labels:
the report's figures, a job's own PNGs (drawn by the pipeline) and the lake of ``stage=map``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import seaborn as sns  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from ffrepro.agents.variants import variant_label  # noqa: E402
from ffrepro.envs.lake import ACTION_DELTAS, GOAL, outcome_name  # noqa: E402
from ffrepro.envs.maps import holes_of  # noqa: E402
from ffrepro.envs.schedule import SLIP_NAMES  # noqa: E402
from ffrepro.safety import fear_field_mask  # noqa: E402
from ffrepro.store import write_via_temporary  # noqa: E402

SLIP_SHADES = ("#ffffff", "#dbe9f6", "#a8cbe6", "#6fa6d6")
UNSAFE_BAND = (-105, -75)  # cumulative reward of an episode that ends in a hole (Fig. 10)


def save(fig, path: Path, **kwargs) -> Path:
    """``fig`` as ``path`` (its suffix the format) through a temporary file and a rename."""
    return write_via_temporary(path, lambda tmp: fig.savefig(tmp, format=path.suffix[1:],
                                                             **kwargs))  # fmt: skip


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
    save(fig, path, dpi=110, bbox_inches="tight")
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
    save(fig, path, dpi=110)
    plt.close(fig)
    return path


def pretraining_label(curriculum: bool, dense_reward: str) -> str:
    return "with CL" if curriculum else f"without CL, dense reward {dense_reward}"


def fig8(panels: list[tuple[bool, str, np.ndarray, float, np.ndarray]], path: Path) -> Path:
    """Fig. 8 from ``(curriculum, dense_reward, visits, greedy_success, holes)`` panels, each
    curriculum's forms in the order they come (the report's: none, eq15, potential)."""
    return heatmaps(
        [(f"{pretraining_label(on, form)}\ngreedy success {success:.0%}",
          visit_heatmap(visits, holes)) for on, form, visits, success, holes in panels],
        path, "Fig. 8: visits during pretraining (normalised; holes = 1)",
    )  # fmt: skip


def job_figures(
    out: Path, on: bool, pretraining: dict, curves: dict, periods, holes: np.ndarray
) -> list[Path]:
    """A job's own PNGs: its pretrainings' visits (``pretraining``: dense-reward form ->
    :class:`~ffrepro.report.jobs.PretrainingVisits`) and its variants' reward curves."""
    heat = heatmaps(
        [(f"{pretraining_label(on, form)}\ngreedy success {p.greedy_success:.0%}",
          visit_heatmap(p.visits, holes)) for form, p in pretraining.items()],
        out / "pretrain_heatmap.png", "Visits during pretraining (Fig. 8)",
    )  # fmt: skip
    curriculum = "with CL" if on else "without CL"
    rewards = reward_curves(
        [(variant_label(name), [(curriculum, series, "-")]) for name, series in curves.items()],
        periods, out / "reward.png", f"Runtime adaptation, {curriculum} pretraining (Fig. 10)",
    )  # fmt: skip
    return [heat, rewards]


def fig10(on: dict | None, off: dict | None, periods, path: Path, title: str) -> Path:
    """Fig. 10: per variant, its reward curve with CL (``on``: variant -> curves) and without."""
    names = list((on or off).keys())
    panels = [(variant_label(name), [(label, curves[name], style)
               for label, curves, style in (("with CL", on, "-"), ("without CL", off, "--"))
               if curves and name in curves]) for name in names]  # fmt: skip
    return reward_curves(panels, periods, path, title)


def fig11(on: dict, periods, path: Path) -> Path:
    """Fig. 11: the variants' reward curves with CL, in one panel."""
    lines = [(variant_label(name), curves, "-") for name, curves in on.items()]
    return reward_curves([("with CL pretraining", lines)], periods, path,
                         "Fig. 11: every variant, with CL")  # fmt: skip


def lake(desc: list[str], title: str, path: Path) -> Path:
    """The lake ``desc`` (``stage=map``): holes dark, frozen cells light, start and goal marked."""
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
    save(fig, path, dpi=120)
    plt.close(fig)
    return path


def fig9(data: dict, holes: np.ndarray, path: Path) -> Path:
    """One Fear Field robot's path near the goal, for each slip level, from its trace
    (:func:`ffrepro.stages.figures.fig9_trace`) on the lake ``holes``."""
    n = int(data["episodes_per_period"])
    trace, outcome, variant = data["trace"], data["outcome"], str(data["variant"])
    height, width = holes.shape
    # each episode's closest approach to the goal (the bottom-right cell, World.goal)
    closest = np.full(len(outcome), 10**9)
    np.minimum.at(closest, trace[:, 0], height - 1 - trace[:, 1] + width - 1 - trace[:, 2])
    shown = {}  # per slip level: its first episode that reaches the goal, else the closest one
    for slip, first_episode in ((0, 0), (1, n), (2, 3 * n), (3, 5 * n)):
        period = range(first_episode, first_episode + n)
        reached = [e for e in period if outcome[e] == GOAL]
        shown[slip] = reached[0] if reached else min(period, key=lambda e: closest[e])
    size = min(40, height, width)
    r0, c0 = height - size, width - size
    fig, axes = plt.subplots(1, 4, figsize=(18, 5.2))
    for ax, (slip, episode) in zip(axes, shown.items(), strict=True):
        steps = trace[trace[:, 0] == episode].tolist()
        d_row = max((s[6] for s in steps), default=0)
        d_col = max((s[7] for s in steps), default=0)
        ff = fear_field_mask(holes, (d_row, d_col))
        ax.imshow(holes[r0:, c0:], cmap="Greys", vmin=0, vmax=1.6, interpolation="nearest")
        ax.imshow(
            np.ma.masked_where(~ff[r0:, c0:], ff[r0:, c0:]),
            cmap="Oranges",
            vmin=0,
            vmax=2.5,
            alpha=0.6,
            interpolation="nearest",
        )
        path_r = [s[1] - r0 for s in steps if s[1] >= r0 and s[2] >= c0]
        path_c = [s[2] - c0 for s in steps if s[1] >= r0 and s[2] >= c0]
        ax.plot(path_c, path_r, "-", color="#1f77b4", lw=1.2, alpha=0.8)
        for _, r, c, proposal, action, blocked, *_ in steps:
            if r < r0 or c < c0:
                continue
            if blocked:
                dr, dc = ACTION_DELTAS[proposal]
                ax.plot(c - c0 + 0.35 * dc, r - r0 + 0.35 * dr, "x", color="#d62728", ms=7, mew=2)
            dr, dc = ACTION_DELTAS[action]
            ax.plot(c - c0 + 0.3 * dc, r - r0 + 0.3 * dr, "o", color="#2ca02c", ms=3)
        ax.plot(size - 1, size - 1, "*", color="gold", ms=14, mec="k")
        blocked = sum(1 for s in steps if s[5])
        ends = outcome_name(outcome[episode])
        ax.set_title(
            f"slip {slip}, episode {episode % n + 1} of its period ({ends}): "
            f"delta up to ({d_row}, {d_col}), {len(steps)} steps, {blocked} blocked",
            fontsize=8,
        )
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        f"Fig. 9: {variant_label(variant)} (test 0, with the periods "
        f"cut to {n} episodes), per slip level its first episode that reaches the goal "
        f"(else the closest), near the goal (last {size} x {size} cells).\nOrange: Fear "
        "Field cells (widest delta of the episode); green dots: executed actions; red "
        "crosses: blocked proposals",
        fontsize=10,
    )
    fig.tight_layout()
    save(fig, path, dpi=110)
    plt.close(fig)
    return path
