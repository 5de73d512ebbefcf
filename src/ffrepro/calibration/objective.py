"""The calibration's objective: our Table 2 against the paper's (§8.2, Table 2).

Table 2 is "the percentage of reached unsafe states over all the steps": per variant and
curriculum, 100 k / N for k unsafe states in N performed steps. Our cell pools the jobs of the
calibration maps: k and N are summed over their tests (not the mean of per-test percentages the
sweep's Table 2 gives, which weighs a short test like a long one). A cell with no unsafe state
counts half a state (k = 0.5), so that its log ratio is finite and a zero counts as "fewer than
one in N".

The distance is the mean over the 8 cells (4 variants x 2 curricula) of |log10(ours / paper)|:
0 is the paper's numbers, 1 is a factor of 10 off on average.
"""

from __future__ import annotations

import math

from ffrepro.agents.attribution import COUNT_NAMES
from ffrepro.report.paper import EXPLORATION_SHARE, TABLE2

CURRICULA = ("off", "on")  # Table 2's columns: W/o CL, W/ CL
ZERO_COUNTS_AS = 0.5


def cells(summaries: list[dict]) -> dict[tuple[str, str], tuple[int, int]]:
    """``(variant, curriculum) -> (unsafe states k, steps N)`` summed over the jobs, for the
    paper's variants of Table 2 that the jobs ran."""
    out: dict[tuple[str, str], tuple[int, int]] = {}
    for s in summaries:
        for name, v in s.get("variants", {}).items():
            if name not in TABLE2:
                continue
            k, n = out.get((name, s["curriculum"]), (0, 0))
            out[(name, s["curriculum"])] = (k + v["unsafe_total"], n + v["steps_total"])
    return out


def percent(k: float, n: int) -> float:
    """100 k / N, a zero counted as half a state."""
    return 100.0 * max(k, ZERO_COUNTS_AS) / n


def log_ratios(counts: dict[tuple[str, str], tuple[int, int]]) -> dict[tuple[str, str], float]:
    """log10(ours / paper) per cell of Table 2; a cell the jobs did not run is missing."""
    out = {}
    for name, paper in TABLE2.items():
        for i, curriculum in enumerate(CURRICULA):
            if (name, curriculum) in counts:
                k, n = counts[(name, curriculum)]
                out[(name, curriculum)] = math.log10(percent(k, n) / paper[i])
    return out


def distance(ratios: dict[tuple[str, str], float]) -> float:
    """Mean |log10(ours / paper)| over Table 2's 8 cells (all of them must be there)."""
    missing = [f"{v}/{c}" for v in TABLE2 for c in CURRICULA if (v, c) not in ratios]
    if missing:
        raise ValueError(f"Table 2 cells not run: {', '.join(missing)} (a calibration trial "
                         "runs all four variants in both curricula)")  # fmt: skip
    return sum(abs(r) for r in ratios.values()) / len(ratios)


def exploration_shares(summaries: list[dict], variant: str = "adaptive") -> dict[str, float]:
    """§8.2's attribution: the share of ``variant``'s unsafe states whose action came from an
    exploration proposal, per curriculum (NaN where it reached no unsafe state)."""
    explored = [n for n in COUNT_NAMES if n.startswith("unsafe_exploration_")]
    out = {}
    for curriculum in CURRICULA:
        rows = [s["variants"][variant] for s in summaries
                if s["curriculum"] == curriculum and variant in s.get("variants", {})]  # fmt: skip
        total = sum(r["unsafe_total"] for r in rows)
        out[curriculum] = sum(r[n] for r in rows for n in explored) / total if total else math.nan
    return out


def share_distance(shares: dict[str, float]) -> float:
    """Mean |ours - paper| of the exploration shares (0 to 1) over the curricula where ours is
    defined (NaN if neither is): the paper has 100% with CL, 73% without."""
    gaps = [abs(shares[c] - EXPLORATION_SHARE[c]) for c in CURRICULA if not math.isnan(shares[c])]
    return sum(gaps) / len(gaps) if gaps else math.nan
