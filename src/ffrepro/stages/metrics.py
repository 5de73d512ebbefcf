"""Stage ``metrics`` (§7.1, method §10): per-episode curves, per-variant summaries and where every
unsafe state comes from."""

from __future__ import annotations

import numpy as np

from ffrepro import metrics as m
from ffrepro.agents.attribution import COUNT_NAMES, GUARDS, SOURCES, decode
from ffrepro.context import JobContext
from ffrepro.drivers.runtime import RuntimeResult
from ffrepro.envs.lake import GOAL, HOLE

#: Columns of ``unsafe_states`` (one row per unsafe state; written as unsafe_states.csv).
UNSAFE_FIELDS = (
    "variant", "test", "episode", "period", "slip", "steps_since_change", "source", "guard"
)  # fmt: skip


def run(job: JobContext, result: RuntimeResult) -> dict:
    """``{"variants": {name: summary}, "curves": {name: {metric: per-episode array}},
    "unsafe_states": [row, ...]}``.

    Summaries hold means with bootstrap intervals, counts (``unsafe_<source>_<guard>`` among
    them) and the per-test values (for the sweep's tables); curves are the per-episode series
    logged to MLflow; ``unsafe_states`` has one row (:data:`UNSAFE_FIELDS`) per unsafe state.
    """
    boot = m.bootstrap_settings(job.cfg.metrics)
    episode_steps = job.cfg.env.max_episode_steps  # N_steps of Eq. 13 and 14
    ep = result.episodes
    periods = job.schedule.periods
    slips, period_of = job.schedule.slips(), job.schedule.period_of_episode()
    out: dict = {"variants": {}, "curves": {}, "unsafe_states": []}
    for v, name in enumerate(result.variants):
        outcome, steps, reward = ep.outcome[v], ep.steps[v], ep.reward[v]
        per_step = m.unsafe_pct_per_step(outcome, steps)
        eq14 = m.unsafe_pct_eq14(outcome, episode_steps)
        first = m.convergence(outcome, periods, job.cfg.metrics.convergence_window)
        goal_rate, return_mean = (outcome == GOAL).mean(axis=1), reward.mean(axis=1)
        est = m.bootstrap_many([per_step, eq14, goal_rate, return_mean], **boot)  # one draw
        summary = {
            **est[0].as_dict("unsafe_pct_steps"),
            **est[1].as_dict("unsafe_pct_eq14"),
            **est[2].as_dict("goal_rate"),
            **est[3].as_dict("return_mean"),
            "unsafe_total": int((outcome == HOLE).sum()),
            "steps_total": int(steps.sum()),
            "shield_blocks": int(ep.shield_blocks[v].sum()),
            "ff_blocks": int(ep.ff_blocks[v].sum()),
            "infeasible": int(ep.infeasible[v].sum()),
            "retrainings_mean": float(ep.retrainings[v].sum(axis=1).mean()),
            "explorations": int(ep.explorations[v].sum()),
        }
        summary["unsafe_per_1M_steps"] = summary["unsafe_pct_steps"] * m.PCT_TO_PER_MILLION
        unsafe = m.unsafe_states(outcome, steps, ep.unsafe_cause[v], slips)
        counts = np.bincount(unsafe["cause"], minlength=len(COUNT_NAMES) + 1)[1:]
        summary |= {key: int(n) for key, n in zip(COUNT_NAMES, counts, strict=True)}
        source, guard = decode(unsafe["cause"])
        for i, e in enumerate(unsafe["episode"]):
            out["unsafe_states"].append({
                "variant": name, "test": int(unsafe["test"][i]), "episode": int(e),
                "period": int(period_of[e]), "slip": int(slips[e]),
                "steps_since_change": int(unsafe["steps_since_change"][i]),
                "source": SOURCES[source[i]], "guard": GUARDS[guard[i]],
            })  # fmt: skip
        for k, (slip, _) in enumerate(periods):
            summary[f"p{k}_slip"] = slip
            summary[f"p{k}_converged_share"] = float((first[:, k] >= 0).mean())
            summary[f"p{k}_convergence_median"] = m.censored_median(first[:, k])
        slippery = [k for k, (slip, _) in enumerate(periods) if slip > 0]
        summary["converged_share_slippery"] = (  # over slippery periods x tests
            float((first[:, slippery] >= 0).mean()) if slippery else float("nan")
        )
        summary["per_test"] = {
            "unsafe_pct_steps": per_step.tolist(), "unsafe_pct_eq14": eq14.tolist(),
            "convergence": first.tolist(),
        }  # fmt: skip
        out["variants"][name] = summary
        mean, low, high = m.curve(reward, **m.bootstrap_settings(job.cfg.metrics, 1000))
        widths = ep.width_sum[v] / np.maximum(steps, 1)[..., None]
        out["curves"][name] = {
            "reward_mean": mean, "reward_low": low, "reward_high": high,
            "reward_eq13": m.average_reward_eq13(reward, episode_steps),
            "unsafe_count": (outcome == HOLE).sum(axis=0),
            "shield_blocks": ep.shield_blocks[v].mean(axis=0),
            "ff_blocks": ep.ff_blocks[v].mean(axis=0),
            "ff_width_row": widths[..., 0].mean(axis=0),
            "ff_width_col": widths[..., 1].mean(axis=0),
            "goal_rate": (outcome == GOAL).mean(axis=0),
        }  # fmt: skip
    return out
