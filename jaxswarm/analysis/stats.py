"""Statistics across seeds (host only): rank tests, multiple-testing correction, slopes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class MannWhitney:
    u: float  # U statistic of the first sample
    p: float  # two-sided
    n_a: int
    n_b: int

    @property
    def effect(self) -> float:
        """P(a > b) + P(a = b) / 2: the common-language effect size, U / (n_a n_b)."""
        return self.u / (self.n_a * self.n_b) if self.n_a and self.n_b else math.nan


def mann_whitney(a: np.ndarray, b: np.ndarray) -> MannWhitney:
    """Two-sided Mann-Whitney U test (scipy); +inf ranks last (an unsolved seed). Identical
    samples (all ties) give p = 1; an empty sample gives NaN."""
    a = np.asarray(a, np.float64).ravel()
    b = np.asarray(b, np.float64).ravel()
    if a.size == 0 or b.size == 0:
        return MannWhitney(math.nan, math.nan, a.size, b.size)
    both = np.concatenate([a, b])
    if np.all(both == both[0]):
        return MannWhitney(a.size * b.size / 2.0, 1.0, a.size, b.size)
    # ranks are what the test uses: replace inf by a finite value above every sample
    finite = both[np.isfinite(both)]
    top = (finite.max() + 1.0) if finite.size else 1.0
    a, b = np.where(np.isinf(a), top, a), np.where(np.isinf(b), top, b)
    result = stats.mannwhitneyu(a, b, alternative="two-sided")
    return MannWhitney(float(result.statistic), float(result.pvalue), a.size, b.size)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (NaN stays NaN)."""
    p = np.asarray(pvalues, np.float64)
    ok = np.flatnonzero(np.isfinite(p))
    adjusted = np.full(p.shape, np.nan)
    order = ok[np.argsort(p[ok])]
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(order) - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def loglog_slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of log(y) on log(x) (the exponent of a power law y ~ x^a)."""
    lx, ly = np.log(np.asarray(x, np.float64)), np.log(np.asarray(y, np.float64))
    if lx.size < 2 or np.ptp(lx) == 0:
        return math.nan
    dx = lx - lx.mean()
    return float(np.dot(dx, ly - ly.mean()) / np.dot(dx, dx))


def spearman_exact(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """Spearman's rho of ``x`` and ``y`` with its exact two-sided permutation p-value.

    Across a handful of maps the usual t approximation is meaningless (it gives p = 0 for a
    perfect rank order of 4 points); the exact p over all n! pairings cannot go below 2 / n!.
    Exact up to 8 points; beyond, 40,320 random pairings with a fixed seed (deterministic).
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.size < 3:
        return math.nan, math.nan
    result = stats.permutation_test(
        (y,),
        lambda b: stats.spearmanr(x, b).statistic,
        permutation_type="pairings",
        n_resamples=math.factorial(min(x.size, 8)),
        rng=0,
    )
    return float(result.statistic), float(result.pvalue)


def bootstrap_slope(
    cells: Sequence[float],
    per_seed: Sequence[Sequence[np.ndarray]],
    *,
    n_boot: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Slope of log(median time to solution) on log(cells), with a percentile bootstrap CI.

    ``per_seed[i]`` holds, for map ``i``, one array per seed of its solved episodes' makespans;
    a resample draws seeds with replacement within each map. Maps without a solution are left
    out of a fit; fewer than two maps give NaN.
    """
    cells = np.asarray(cells, np.float64)

    def fit(groups: list[np.ndarray]) -> float:
        keep = [(c, np.median(g)) for c, g in zip(cells, groups, strict=True) if g.size]
        if len(keep) < 2:
            return math.nan
        x, y = zip(*keep, strict=True)
        return loglog_slope(np.array(x), np.array(y))

    point = fit(
        [np.concatenate([np.asarray(s) for s in seeds] or [np.zeros(0)]) for seeds in per_seed]
    )
    rng = np.random.default_rng(seed)
    slopes = []
    for _ in range(n_boot):
        groups = []
        for seeds in per_seed:
            pick = rng.integers(0, len(seeds), len(seeds)) if len(seeds) else []
            groups.append(np.concatenate([np.asarray(seeds[i]) for i in pick] or [np.zeros(0)]))
        slopes.append(fit(groups))
    slopes = np.asarray(slopes)
    slopes = slopes[np.isfinite(slopes)]
    if not slopes.size:
        return (point, math.nan, math.nan)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(slopes, [alpha, 1.0 - alpha])
    return (point, float(low), float(high))
