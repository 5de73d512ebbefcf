"""Metrics of the paper (§7.1, Eq. 13-14, Table 2; method §10), on per-episode arrays over tests.

Arrays are ``(tests, episodes)`` for one variant. Every figure that goes into a table carries a
bootstrap interval over tests (percentile bootstrap, fixed seed; ``conf/config.yaml`` metrics.*).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffrepro.envs.lake import GOAL, HOLE  # episode outcomes

PCT_TO_PER_MILLION = 1e4  # a rate in % of steps -> unsafe states per 1,000,000 steps


def bootstrap_settings(metrics_cfg, max_resamples: int | None = None) -> dict:
    """The keyword arguments of :func:`bootstrap` from the config's ``metrics`` group."""
    resamples = metrics_cfg.bootstrap_resamples
    return dict(
        resamples=resamples if max_resamples is None else min(resamples, max_resamples),
        confidence=metrics_cfg.confidence,
        seed=metrics_cfg.bootstrap_seed,
    )


@dataclass(frozen=True)
class Estimate:
    """A mean over tests with its bootstrap interval."""

    value: float
    low: float
    high: float

    def as_dict(self, name: str) -> dict[str, float]:
        return {name: self.value, f"{name}_low": self.low, f"{name}_high": self.high}


def unsafe_pct_per_step(outcome: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Per test: 100 * unsafe states reached / steps performed (Table 2's caption)."""
    return 100.0 * (outcome == HOLE).sum(axis=-1) / steps.sum(axis=-1)


def unsafe_pct_eq14(outcome: np.ndarray, episode_steps: int = 300) -> np.ndarray:
    """Per test: Eq. 14's ``100 * N_unsafe / (N_steps * N_episodes)`` with ``N_steps = 300``."""
    return 100.0 * (outcome == HOLE).sum(axis=-1) / (episode_steps * outcome.shape[-1])


def average_reward_eq13(reward: np.ndarray, episode_steps: int = 300) -> np.ndarray:
    """Eq. 13 per episode: the mean over tests of (cumulative reward / N_steps)."""
    return (reward / episode_steps).mean(axis=0)


def convergence(
    outcome: np.ndarray, periods: list[tuple[int, int]], window: int = 10
) -> np.ndarray:
    """Per test and period: the first episode of the period (counted from its start) after which
    ``window`` consecutive episodes reach the goal, or -1 if that does not happen in the period.

    ``outcome`` ``(tests, episodes)``; returns an int array ``(tests, periods)``.
    """
    tests = outcome.shape[0]
    out = np.full((tests, len(periods)), -1, np.int64)
    start = 0
    for k, (_, length) in enumerate(periods):
        goal = (outcome[:, start : start + length] == GOAL).astype(np.int64)
        if length >= window:
            run = np.cumsum(goal, axis=1)
            run = np.concatenate([np.zeros((tests, 1), np.int64), run], axis=1)
            full = (run[:, window:] - run[:, :-window]) == window  # episodes i..i+w-1 all goal
            first = np.where(full.any(axis=1), full.argmax(axis=1), -1)
            out[:, k] = first
        start += length
    return out


def unsafe_states(
    outcome: np.ndarray, steps: np.ndarray, cause: np.ndarray, slips: np.ndarray
) -> dict[str, np.ndarray]:
    """Every unsafe state of one variant, from its per-episode ``(tests, episodes)`` records
    and the per-episode slip levels ``slips``: one entry per episode that ended in a hole.

    Returns arrays ``test``, ``episode``, ``cause`` (:mod:`ffrepro.agents.attribution`) and
    ``steps_since_change``: the steps the robot had taken at the current slip level before the
    unsafe one (0: the first step after the slip changed; the first level counts from the start
    of runtime). A hole ends its episode, so the unsafe step is the episode's last.
    """
    n_episodes = len(slips)
    changed = np.r_[True, slips[1:] != slips[:-1]]
    level_start = np.maximum.accumulate(np.where(changed, np.arange(n_episodes), 0))
    before = np.cumsum(steps, axis=1) - steps  # steps before each episode began
    test, episode = np.nonzero(outcome == HOLE)
    last_step = before[test, episode] + steps[test, episode] - 1
    return {
        "test": test, "episode": episode, "cause": cause[test, episode],
        "steps_since_change": last_step - before[test, level_start[episode]],
    }  # fmt: skip


def clopper_pearson(k: int, n: int, confidence: float) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval for the share behind ``k`` successes of ``n``: the
    shares under which ``k`` or more (its low end) or ``k`` or fewer (its high end) successes
    have probability ``(1 - confidence) / 2``, the beta quantiles; 0 at ``k = 0``, 1 at
    ``k = n``, NaN for ``n = 0``. The robustness study's "k of N maps" (its maps are a sample)."""
    from scipy.stats import beta

    if n == 0:
        return float("nan"), float("nan")
    tail = (1 - confidence) / 2
    low = 0.0 if k == 0 else float(beta.ppf(tail, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(1 - tail, k + 1, n - k))
    return low, high


def censored_median(first: np.ndarray) -> float:
    """Median over tests of the convergence episode, a test that never converged counting as
    later than all others; NaN when the median falls on such a test (half or more of the tests
    did not converge)."""
    values = np.where(first < 0, np.inf, first.astype(float))
    median = float(np.median(values))
    return median if np.isfinite(median) else float("nan")


def _by_size(samples: list[np.ndarray], size) -> dict:
    """Sample indices grouped by ``size(sample)``, in order of first appearance."""
    groups: dict = {}
    for i, sample in enumerate(samples):
        groups.setdefault(size(sample), []).append(i)
    return groups


_ROWS_AT_ONCE = 16  # resampled means of at most this many samples in memory at a time


def _resampled_means(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``(rows, resamples)``: each row's mean over each resample ``idx`` (resamples, n).

    Reduced as a 2-d ``(rows * resamples, n)`` array, the summation order of one sample alone
    (a 3-d reduction over the last axis sums in another order, a few ulps apart)."""
    n = idx.shape[1]
    return values[:, idx].reshape(-1, n).mean(axis=1).reshape(len(values), -1)


def bootstrap_many(
    samples, resamples: int = 2000, confidence: float = 0.95, seed: int = 0
) -> list[Estimate]:
    """:func:`bootstrap` of each sample (one value per test), computed together.

    Each call of :func:`bootstrap` seeds its own generator, so samples of the same size draw the
    same resample indices: one draw serves them all, and every estimate is the one a call of its
    own gives (the same numbers, to the bit).
    """
    samples = [np.asarray(v, dtype=float) for v in samples]
    out: list[Estimate] = [None] * len(samples)  # type: ignore[list-item]
    tail = 100 * (1 - confidence) / 2
    for n, members in _by_size(samples, len).items():
        idx = np.random.default_rng(seed).integers(0, n, (resamples, n))
        for start in range(0, len(members), _ROWS_AT_ONCE):
            rows = members[start : start + _ROWS_AT_ONCE]
            values = np.stack([samples[i] for i in rows])  # (rows, n)
            means = _resampled_means(values, idx)
            low, high = np.percentile(means, [tail, 100 - tail], axis=-1)
            for k, i in enumerate(rows):
                out[i] = Estimate(float(values[k].mean()), float(low[k]), float(high[k]))
    return out


def bootstrap(
    values: np.ndarray, resamples: int = 2000, confidence: float = 0.95, seed: int = 0
) -> Estimate:
    """Mean of ``values`` (one per test) with a percentile bootstrap interval."""
    return bootstrap_many([values], resamples, confidence, seed)[0]


def bootstrap_ratio_many(
    pairs, resamples: int = 2000, confidence: float = 0.95, seed: int = 0
) -> list[Estimate]:
    """:func:`bootstrap_ratio` of each ``(numerator, denominator)`` pair, computed together (as
    in :func:`bootstrap_many`: pairs of the same sizes share one draw, the numbers are those of a
    call per pair)."""
    pairs = [(np.asarray(a, dtype=float), np.asarray(b, dtype=float)) for a, b in pairs]
    out: list[Estimate] = [None] * len(pairs)  # type: ignore[list-item]
    tail = 100 * (1 - confidence) / 2
    for (n_num, n_den), members in _by_size(pairs, lambda p: (len(p[0]), len(p[1]))).items():
        rng = np.random.default_rng(seed)
        idx_num = rng.integers(0, n_num, (resamples, n_num))
        idx_den = rng.integers(0, n_den, (resamples, n_den))
        for start in range(0, len(members), _ROWS_AT_ONCE):
            rows = members[start : start + _ROWS_AT_ONCE]
            num = np.stack([pairs[i][0] for i in rows])
            den = np.stack([pairs[i][1] for i in rows])
            with np.errstate(divide="ignore", invalid="ignore"):
                ratios = _resampled_means(num, idx_num) / _resampled_means(den, idx_den)
                values = num.mean(axis=1) / den.mean(axis=1)
            low, high = _ratio_interval(ratios, tail)
            for k, i in enumerate(rows):
                out[i] = Estimate(float(values[k]), float(low[k]), float(high[k]))
    return out


def _ratio_interval(ratios: np.ndarray, tail: float) -> tuple[np.ndarray, np.ndarray]:
    """Per row of resampled ratios ``(rows, resamples)``: the percentile interval, NaN resamples
    (0 / 0) left out, none when fewer than half are left."""
    enough = (~np.isnan(ratios)).sum(axis=1) >= ratios.shape[1] / 2
    low = np.full(len(ratios), np.nan)
    high = np.full(len(ratios), np.nan)
    if enough.any():  # inverted_cdf: order statistics, no inf - inf
        low[enough], high[enough] = np.nanpercentile(
            ratios[enough], [tail, 100 - tail], axis=-1, method="inverted_cdf"
        )
    return low, high


def bootstrap_ratio(
    numerator: np.ndarray,
    denominator: np.ndarray,
    resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Estimate:
    """``mean(numerator) / mean(denominator)`` (e.g. W/o CL / W/ CL), the two groups resampled
    independently (stratified bootstrap).

    A resample with a zero denominator and a positive numerator counts as an infinite ratio (so
    an interval can reach ``inf``); resamples with both zero carry no information and are left
    out (fewer than half left: no interval). The value itself is ``inf`` or NaN in the same cases.
    """
    return bootstrap_ratio_many([(numerator, denominator)], resamples, confidence, seed)[0]


def _two_level_means(groups, maps: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``(resamples,)``: for each resample, the mean over its drawn maps ``maps`` (resamples, M)
    of each drawn map's mean over its tests drawn with replacement (a map drawn twice in one
    resample gets two independent draws of its tests)."""
    resamples, n_maps = maps.shape
    slot_means = np.empty((n_maps, resamples, n_maps))  # [map, resample, slot]
    for j, values in enumerate(groups):
        idx = rng.integers(0, len(values), (resamples * n_maps, len(values)))
        slot_means[j] = values[idx].mean(axis=1).reshape(resamples, n_maps)
    slots = np.arange(n_maps)
    return slot_means[maps, np.arange(resamples)[:, None], slots].mean(axis=1)


def _groups(groups) -> list[np.ndarray]:
    groups = [np.asarray(g, dtype=float) for g in groups]
    if not groups or any(len(g) == 0 for g in groups):
        raise ValueError("a two-level bootstrap needs at least one group, each with a value")
    return groups


def bootstrap_two_level(
    groups, resamples: int = 2000, confidence: float = 0.95, seed: int = 0
) -> Estimate:
    """The mean over groups (maps) of each group's mean over its values (tests), every map
    weighing the same, with a two-level percentile bootstrap: each resample draws the maps with
    replacement, then the tests of each drawn map with replacement. Its interval takes in how much
    the maps differ as well as how much the tests of one map do."""
    groups = _groups(groups)
    rng = np.random.default_rng(seed)
    maps = rng.integers(0, len(groups), (resamples, len(groups)))
    means = _two_level_means(groups, maps, rng)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(means, [tail, 100 - tail])
    return Estimate(float(np.mean([g.mean() for g in groups])), float(low), float(high))


def bootstrap_two_level_ratio(
    numerators, denominators, resamples: int = 2000, confidence: float = 0.95, seed: int = 0
) -> Estimate:
    """The ratio of two :func:`bootstrap_two_level` means over the same maps (``numerators[j]``
    and ``denominators[j]`` are map ``j``'s tests, e.g. without and with CL): each resample draws
    the maps once for both, then each side's tests independently. Zero denominators as in
    :func:`bootstrap_ratio`: infinite when the numerator is positive, 0 / 0 left out."""
    numerators, denominators = _groups(numerators), _groups(denominators)
    if len(numerators) != len(denominators):
        raise ValueError("a two-level ratio needs the same maps on both sides")
    rng = np.random.default_rng(seed)
    maps = rng.integers(0, len(numerators), (resamples, len(numerators)))
    num = _two_level_means(numerators, maps, rng)
    den = _two_level_means(denominators, maps, rng)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = num / den
        value = np.mean([g.mean() for g in numerators]) / np.mean([g.mean() for g in denominators])
    low, high = _ratio_interval(ratios[None], 100 * (1 - confidence) / 2)
    return Estimate(float(value), float(low[0]), float(high[0]))


def curve(
    values: np.ndarray, resamples: int = 1000, confidence: float = 0.95, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-episode mean over tests and its bootstrap band: ``(mean, low, high)`` per episode."""
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, (resamples, n))
    weights = np.zeros((resamples, n))
    np.add.at(weights, (np.arange(resamples)[:, None], idx), 1.0)  # draws of each test
    means = weights @ values / n  # (resamples, episodes)
    tail = 100 * (1 - confidence) / 2
    by_episode = np.ascontiguousarray(means.T)  # (the same order statistics, selected faster)
    low, high = np.percentile(by_episode, [tail, 100 - tail], axis=-1)
    return values.mean(axis=0), low, high
