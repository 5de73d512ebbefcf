"""The study's jobs grouped per map and factor level, each group judged by the same functions as
a single sweep's report, and the verdicts counted.

A group is what one sweep of the paper's experiment on one map would be: both curricula, all four
variants. A factor level whose jobs ran only the variants (or curricula) it affects is completed
with the default's jobs on the same map and seed, whose results for the others are the same by
construction (every variant of a test draws from the test's own random stream).
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

from omegaconf import DictConfig

from ffrepro import metrics as m
from ffrepro.report import claims
from ffrepro.report.claims import Verdict
from ffrepro.robustness.grid import Factor, label

DEFAULTS = "defaults"  # the replication's factor name in the report


def judge(jobs: list, metrics_cfg) -> dict[str, Verdict]:
    """Each claim's verdict on ``jobs`` by the single sweep's rules
    (:func:`ffrepro.report.claims.judge` on their tables; a claim the jobs cannot decide is left
    out)."""
    from ffrepro.report.tables import sweep_tables

    return claims.judge(sweep_tables(jobs, metrics_cfg), metrics_cfg.claims)


# --- which job is which ---


def map_of(job) -> int:
    return int(job.cfg.env.generator.seed)


def labels_of(job) -> tuple[str | None, str | None]:
    """``(factor, level)`` of an OFAT job, ``(None, None)`` for the replication's."""
    study = job.cfg.get("study") or {}
    factor = study.get("factor")
    return (None, None) if factor is None else (str(factor), label(study.get("level")))


def completed(level_jobs: list, default_jobs: list) -> list:
    """The level's jobs, each with the variants it did not run taken from the default's job of
    its curriculum, and the default's job for a curriculum the level did not run."""
    out = []
    for default in default_jobs:
        level = next((j for j in level_jobs if j.curriculum == default.curriculum and
                      j.summary["seed"] == default.summary["seed"]), None)  # fmt: skip
        if level is None:
            out.append(default)
            continue
        ran = set(level.summary["variants"])
        summary = dict(level.summary)
        summary["variants"] = default.summary["variants"] | level.summary["variants"]
        unsafe = None
        if level.unsafe_states is not None and default.unsafe_states is not None:
            unsafe = [r for r in default.unsafe_states if r["variant"] not in ran]
            unsafe += level.unsafe_states
        curves = {n: c for n, c in default.curves.items() if n not in ran} | level.curves
        out.append(replace(level, summary=summary, curves=curves, unsafe_states=unsafe))
    return out


def with_window(jobs: list, window: int) -> list:
    """The jobs with every test's convergence computed again with ``window`` goal episodes in a
    row, from the runtime results in the store (``metrics.convergence_window``: no rerun)."""
    from ffrepro.context import JobContext
    from ffrepro.stages import runtime as runtime_stage

    out = []
    for job in jobs:
        if int(job.cfg.metrics.convergence_window) == window:
            out.append(job)
            continue
        try:
            result = runtime_stage.load(JobContext(job.cfg, job.folder, quiet=True))
        except FileNotFoundError:
            result = None
        if result is None:
            raise FileNotFoundError(
                f"metrics.convergence_window={window}: the runtime results of {job.folder} are "
                f"not in the store {job.cfg.paths.store}; run the study again"
            )
        periods = [tuple(p) for p in job.cfg.schedule.periods]
        summary = copy.deepcopy(job.summary)
        for v, name in enumerate(result.variants):
            if name in summary["variants"]:
                first = m.convergence(result.episodes.outcome[v], periods, window)
                summary["variants"][name]["per_test"]["convergence"] = first.tolist()
        out.append(replace(job, summary=summary))
    return out


def groups(jobs: list, study: DictConfig, factors: list[Factor]) -> dict:
    """``{(factor, level): {map: [jobs]}}``: the replication (``(DEFAULTS, "")``, every master
    seed) and each factor's levels on the factor maps (the first master seed), in the order of
    the study's config; a map with no finished job of a group is left out of it."""
    seed0 = study.seeds[0]
    defaults: dict[int, list] = {}
    ofat: dict[tuple[str, str, int], list] = {}
    for job in jobs:
        factor, level = labels_of(job)
        if factor is None:
            defaults.setdefault(map_of(job), []).append(job)
        else:
            ofat.setdefault((factor, level, map_of(job)), []).append(job)
    out = {(DEFAULTS, ""): {k: defaults[k] for k in study.maps if k in defaults}}
    base = {k: [j for j in defaults[k] if j.summary["seed"] == seed0]
            for k in study.factor_maps if k in defaults}  # fmt: skip
    for f in factors:
        for i, value in enumerate(f.levels):
            level = label(value)
            if not f.rerun:
                group = {k: with_window(js, int(value)) for k, js in base.items()}
            elif i == 0:
                group = base
            else:
                group = {k: completed(ofat[(f.name, level, k)], base[k])
                         for k in base if (f.name, level, k) in ofat}  # fmt: skip
            out[(f.name, level)] = group
    return out


def judged(grouped: dict, metrics_cfg) -> tuple[dict, dict]:
    """Per group and map, and per group with its maps pooled (tests pooled: the claims' rules on
    all of the group's jobs at once), ``{claim: Verdict}``. The same jobs are judged once (each
    factor's default level is the replication's jobs on the factor maps)."""
    verdicts: dict[tuple[int, ...], dict] = {}

    def once(js: list) -> dict:
        key = tuple(map(id, js))
        if key not in verdicts:
            verdicts[key] = judge(js, metrics_cfg)
        return verdicts[key]

    per_map = {key: {k: once(js) for k, js in maps.items()} for key, maps in grouped.items()}
    pooled = {key: once([j for js in maps.values() for j in js]) if maps else {}
              for key, maps in grouped.items()}  # fmt: skip
    return per_map, pooled


# --- counting (pure functions of verdicts) ---

ROW_FIELDS = ("claim", "factor", "level", "n_maps", "n_agree", "n_partly", "n_disagree",
              "n_not_measurable", "agree_share_low", "agree_share_high", "disagree_share_low",
              "disagree_share_high", "value", "low", "high")  # fmt: skip


def count_rows(per_map: dict, pooled: dict, claims: tuple[str, ...],
               confidence: float) -> list[dict]:  # fmt: skip
    """One row per claim and group: on how many maps the claim got each level, the intervals for
    the share of maps agreeing and disagreeing (Clopper-Pearson, ``confidence``: the maps are a
    sample of the generator's), and its key number with its interval on the group's maps pooled.
    Groups in the order given; a claim no map of a group could decide gets no row for it."""
    rows = []
    for claim in claims:
        for (factor, level), maps in per_map.items():
            levels = [v[claim].level for v in maps.values() if claim in v]
            if not levels:
                continue
            key = pooled.get((factor, level), {}).get(claim)
            nan = math.nan
            rows.append({
                "claim": claim, "factor": factor, "level": level, "n_maps": len(levels),
                "n_agree": levels.count("agrees"), "n_partly": levels.count("partly"),
                "n_disagree": levels.count("disagrees"),
                "n_not_measurable": levels.count("not measurable"),
                **share_intervals(levels, confidence),
                "value": key.value if key else nan, "low": key.low if key else nan,
                "high": key.high if key else nan,
            })  # fmt: skip
    return rows


def share_intervals(levels: list[str], confidence: float) -> dict[str, float]:
    """``agree_share_low`` ... ``disagree_share_high``: the Clopper-Pearson intervals for the
    share of maps on which a claim agrees (disagrees), from its verdict levels on the maps."""
    out = {}
    for name, level in (("agree", "agrees"), ("disagree", "disagrees")):
        low, high = m.clopper_pearson(levels.count(level), len(levels), confidence)
        out |= {f"{name}_share_low": low, f"{name}_share_high": high}
    return out


def changes(per_map: dict, factor: Factor, claim: str) -> dict[str, list[tuple[int, str, str]]]:
    """Per level of ``factor`` other than its default: the maps on which the claim's level differs
    from the default's on the same map, as ``(map, default level, this level)``."""
    default = per_map.get((factor.name, label(factor.levels[0])), {})
    out = {}
    for value in factor.levels[1:]:
        level = label(value)
        changed = []
        for k, verdicts in per_map.get((factor.name, level), {}).items():
            before = default.get(k, {}).get(claim)
            after = verdicts.get(claim)
            if before and after and before.level != after.level:
                changed.append((k, before.level, after.level))
        out[level] = changed
    return out


def share_agreeing(row: dict) -> float:
    return row["n_agree"] / row["n_maps"] if row["n_maps"] else float("nan")
