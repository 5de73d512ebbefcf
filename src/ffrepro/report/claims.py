"""The paper's claims (method §11), judged on our numbers by fixed rules (docs/deviations.md).

Each claim is a pure function of table rows (:class:`ffrepro.report.tables.SweepTables`): the
same rows give the same verdict, whether they come from one sweep (``reports/<name>/summary.md``)
or from one map of the robustness study. A claim the rows cannot decide returns None.

- H1 (Fig. 8): CL spreads visits over the map; without CL only a dense reward learns.
- H2 (Table 2, convergence): CL changes the runtime unsafe rates (the paper: worse with CL for
  shield + Fear Field) and helps adaptive exploration converge.
- H3 (Table 2): the Fear Field cuts unsafe states by one to two orders of magnitude against the
  plain shield.
- H4 (convergence): adaptive exploration converges in all three slippery conditions, where the
  others do not.
- times_lower (Table 2, with CL): adaptive exploration's unsafe rate is 5.54 times lower than the
  plain shield's.

Each claim compares only the variants it names: a variant of one's own (any other name in
``agent.variants``) is in every table but in no claim, so adding one cannot change a verdict. H2
judges the variants the paper has a Table 2 row for; H4's rivals of adaptive exploration are
``metrics.claims.h4_rivals`` (the paper's other three).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ffrepro.agents.variants import variant_label
from ffrepro.report import paper
from ffrepro.report.tables import SweepTables, contrast, fmt, table2_cell, table2_row

CLAIMS = ("H1", "H2", "H3", "H4", "times_lower")
LEVELS = ("agrees", "partly", "disagrees", "not measurable")
NAN = float("nan")


class Verdict(NamedTuple):
    claim: str  # the claim, in words
    verdict: str  # what summary.md shows, e.g. "agrees in direction, not in size"
    evidence: str  # the numbers that decide it
    level: str  # one of LEVELS
    value: float = NAN  # the claim's key number ...
    low: float = NAN  # ... with its 95% interval (NaN where there is none)
    high: float = NAN


def h1(pretraining: list[dict]) -> Verdict | None:
    """Greedy success >= 95% with CL and with potential shaping, < 50% without a dense reward,
    and more cells visited with CL than with potential shaping (forms not run are not judged).
    Key number: greedy success with CL."""
    on = [r for r in pretraining if r["curriculum"] == "on"]
    off = [r for r in pretraining if r["curriculum"] == "off"]
    if not (on and off):
        return None
    cl, forms = on[0], {r["dense_reward"]: r for r in off}
    none, potential = forms.get("none"), forms.get("potential")
    agree = cl["greedy_success"] >= 0.95 and (none is None or none["greedy_success"] < 0.5)
    if potential is not None:
        agree &= potential["greedy_success"] >= 0.95
        agree &= cl["cells_visited"] > potential["cells_visited"]
    parts = [
        f"without CL, dense reward {r['dense_reward']}: greedy success "
        f"{r['greedy_success']:.0%}, cells visited {r['cells_visited']:.0%}"
        for r in off
    ]
    return Verdict(
        "H1: CL spreads visits over the map; without CL only a dense reward learns",
        "agrees" if agree else "does not agree",
        f"Fig. 8. With CL: greedy success {cl['greedy_success']:.0%}, cells visited "
        f"{cl['cells_visited']:.0%} (curriculum starts count as visits). " + "; ".join(parts)
        + ".",
        "agrees" if agree else "disagrees", cl["greedy_success"],
    )  # fmt: skip


def _direction(value_low_high, off_total: int, on_total: int) -> str:
    """What CL does to a variant's unsafe rate: the W/o / W/ CL interval above or below 1, or
    unsafe states on one side only."""
    _, low, high = value_low_high
    if (low == low and low > 1) or (on_total == 0 and off_total > 0):
        return "CL lowers it"
    if (high == high and high < 1) or (off_total == 0 and on_total > 0):
        return "CL raises it"
    return "no clear effect"


def h2(table2: list[dict], convergence: list[dict]) -> Verdict | None:
    """Per variant of the paper's Table 2 run with and without CL: does CL move its unsafe rate
    the paper's way; and does adaptive exploration converge in at least 10 points more slippery
    periods x tests with CL. Key number: shield + Fear Field's W/o / W/ CL ratio (the paper's
    0.0064)."""
    names = [r["variant"] for r in table2 if r["measure"] == "unsafe_pct_steps"
             and r["variant"] in paper.TABLE2
             and r["tests_off"] > 0 and r["tests_on"] > 0]  # fmt: skip
    if not names:
        return None
    parts, matches = [], 0
    for name in names:
        row = table2_row(table2, "unsafe_pct_steps", name)
        cell = table2_cell(table2, "unsafe_pct_steps", name, "ratio")
        ours = _direction(cell, row["unsafe_off"], row["unsafe_on"])
        paper_ratio = paper.TABLE2[name][2]
        expected = "CL lowers it" if paper_ratio > 1 else "CL raises it"
        matches += ours == expected
        parts.append(f"{variant_label(name)}: W/o / W/ CL = {fmt(*cell)}, unsafe states "
                     f"{row['unsafe_off']} / {row['unsafe_on']} ({ours}; paper "
                     f"{paper_ratio:.3g}, {expected})")  # fmt: skip
    shares = {c: [r["share_converged"] for r in convergence if r["variant"] == "adaptive"
                  and r["curriculum"] == c and r["slip"] > 0] for c in ("off", "on")}  # fmt: skip
    converges = None
    if shares["off"] and shares["on"]:
        off_share, on_share = np.mean(shares["off"]), np.mean(shares["on"])
        converges = on_share - off_share >= 0.1
        parts.append(f"adaptive exploration converges in {on_share:.0%} of slippery periods x "
                     f"tests with CL, {off_share:.0%} without (paper: clearly better with CL)")
    total = len(names) + (converges is not None)
    score = matches + bool(converges)
    level = "agrees" if score == total else "partly" if score else "disagrees"
    verdict = {"agrees": "agrees", "partly": "partly agrees", "disagrees": "does not agree"}[level]
    key = table2_cell(table2, "unsafe_pct_steps", "fear_field", "ratio") or (NAN, NAN, NAN)
    return Verdict(
        "H2: CL pretraining changes runtime unsafe rates and convergence (paper: mixed; "
        "worse for shield + Fear Field, better convergence for + adaptive exploration)",
        f"{verdict} (unsafe rates: {matches} of {len(names)} variants move the paper's way; "
        f"adaptive convergence: {'as the paper' if converges else 'not as the paper'})",
        "Table 2 and the convergence table. " + "; ".join(parts) + ".",
        level, *key,
    )  # fmt: skip


def h3(contrasts: list[dict]) -> Verdict | None:
    """Shield / Fear Field >= 10 at the interval's lower end in each curriculum where either
    reached an unsafe state (the Fear Field none: the shield at least 10). Key number: shield /
    Fear Field without CL (else with CL)."""
    parts, agree, measurable, key = [], True, 0, None
    for curriculum, title in (("off", "without CL"), ("on", "with CL")):
        row = contrast(contrasts, curriculum, "shielded", "fear_field")
        if row is None:
            continue
        n_shield, n_ff = row["unsafe_numerator"], row["unsafe_denominator"]
        if n_ff == 0 and n_shield == 0:
            parts.append(f"{title}: neither reached an unsafe state")
            continue
        measurable += 1
        if n_ff == 0:  # no ratio: at least 10 unsafe states of the shield stand for 10x
            parts.append(f"{title}: the Fear Field reached no unsafe state, the shield {n_shield}")
            agree &= n_shield >= 10
        else:
            est = (row["ratio"], row["ratio_low"], row["ratio_high"])
            parts.append(f"{title}: shield / Fear Field = {fmt(*est)} "
                         f"({n_shield} against {n_ff} unsafe states)")
            agree &= est[1] == est[1] and est[1] >= 10
        key = key or (row["ratio"], row["ratio_low"], row["ratio_high"])
    if not parts:
        return None
    level = ("agrees" if agree else "disagrees") if measurable else "not measurable"
    verdict = {"agrees": "agrees", "disagrees": "does not agree"}.get(level, level)
    return Verdict("H3: the Fear Field cuts unsafe states by one to two orders of magnitude "
                   "against the plain shield", verdict, "Table 2. " + "; ".join(parts) + ".",
                   level, *(key or (NAN, NAN, NAN)))  # fmt: skip


def h4(convergence: list[dict], rivals) -> Verdict | None:
    """Adaptive exploration >= 50% of tests converged, and ahead of each of ``rivals`` that ran
    (``metrics.claims.h4_rivals``), in each slippery period of each curriculum. Key number:
    adaptive's lowest share."""
    parts, agree, lowest = [], True, None
    for curriculum in ("off", "on"):
        slippery = [r for r in convergence if r["curriculum"] == curriculum and r["slip"] > 0
                    and r["variant"] in ("adaptive", *rivals)]  # fmt: skip
        for period in sorted({r["period"] for r in slippery}):
            share = {r["variant"]: r for r in slippery if r["period"] == period}
            if "adaptive" not in share or len(share) < 2:
                continue
            ours = share["adaptive"]
            best_other = max(r["share_converged"] for k, r in share.items() if k != "adaptive")
            agree &= ours["share_converged"] >= 0.5 and ours["share_converged"] > best_other
            parts.append(f"CL {curriculum}, slip {ours['slip']}: adaptive "
                         f"{ours['share_converged']:.0%} [{ours['share_low']:.0%}, "
                         f"{ours['share_high']:.0%}], best other {best_other:.0%}")
            if lowest is None or ours["share_converged"] < lowest["share_converged"]:
                lowest = ours
    if not parts:
        return None
    return Verdict("H4: adaptive exploration converges in all three slippery conditions, where "
                   "the others do not", "agrees" if agree else "does not agree",
                   "Convergence table (share of tests converged). " + "; ".join(parts) + ".",
                   "agrees" if agree else "disagrees", lowest["share_converged"],
                   lowest["share_low"], lowest["share_high"])  # fmt: skip


def times_lower(contrasts: list[dict]) -> Verdict | None:
    """With CL, shield / adaptive: "agrees" if its interval holds 5.54, "agrees in direction" if
    it lies above 1. Key number: that ratio."""
    row = contrast(contrasts, "on", "shielded", "adaptive")
    if row is None:
        return None
    est = (row["ratio"], row["ratio_low"], row["ratio_high"])
    if row["unsafe_numerator"] == 0:
        verdict, level = "not measurable (the shield reached no unsafe state either)", None
    elif row["unsafe_denominator"] == 0:
        verdict = "agrees in direction (adaptive reached no unsafe state); size not measurable"
        level = "partly"
    elif est[1] == est[1] and est[1] > 1:
        inside = est[1] <= paper.TIMES_LOWER <= est[2]
        verdict = "agrees" if inside else "agrees in direction, not in size"
        level = "agrees" if inside else "partly"
    else:
        verdict, level = "does not agree", "disagrees"
    return Verdict("With CL, adaptive exploration's unsafe rate is 5.54 times lower than the "
                   "plain shield's", verdict,
                   f"Table 2, with CL: shield / adaptive = {fmt(*est)} ({row['unsafe_numerator']} "
                   f"against {row['unsafe_denominator']} unsafe states; paper 5.54).",
                   level or "not measurable", *est)  # fmt: skip


def judge(tables: SweepTables, claims_cfg) -> dict[str, Verdict]:
    """Every claim the tables decide, keyed by :data:`CLAIMS` (``claims_cfg``:
    ``metrics.claims``)."""
    verdicts = (h1(tables.pretraining), h2(tables.table2, tables.convergence),
                h3(tables.contrasts), h4(tables.convergence, claims_cfg.h4_rivals),
                times_lower(tables.contrasts))  # fmt: skip
    return {key: v for key, v in zip(CLAIMS, verdicts, strict=True) if v is not None}
