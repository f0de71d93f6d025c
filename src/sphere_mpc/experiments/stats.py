"""Paired comparisons for the claims table: a confidence interval of the mean per-seed difference and a
three-way outcome (better / indistinguishable / worse), from which a claim's verdict follows.

Method: the paired t interval. Every controller and every condition of a study runs on the same seeds
(common random numbers), so the per-seed difference removes the spread the seeds share. The t interval is
exact for normal differences and needs no resampling seed; the bootstrap (BCa or percentile) under-covers at
the sizes a quick run has (3-4 seeds), where a bootstrap distribution has only a handful of distinct values.
Below :data:`MIN_N` pairs no interval is given (the verdict is then inconclusive); differences with zero
variance give a zero-width interval at their common value (a deterministic difference: e.g. identical runs).
A family of k comparisons that must all hold (e.g. "in every row") is tested at level ``1 - alpha / k``
each (Bonferroni), so the family keeps its level.

Ratios of means (ARPI 13/9) use the paired bootstrap of the ratio with a seeded generator (BCa from
:data:`MIN_N_BCA` pairs, else percentile): a ratio has no t interval of its own.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: fewest finite pairs for an interval (two give one degree of freedom and a 12.7 t quantile: no information)
MIN_N = 3
MIN_N_BCA = 10
LEVEL = 0.95
BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_SEED = 0x5EED

BETTER, INDISTINGUISHABLE, WORSE = "better", "indistinguishable", "worse"
HOLDS, DOES_NOT_HOLD, INCONCLUSIVE, NOT_TESTABLE = "holds", "does not hold", "inconclusive", "not testable"
VERDICTS = (HOLDS, DOES_NOT_HOLD, INCONCLUSIVE, NOT_TESTABLE)

METHOD = (
    f"paired t interval ({LEVEL:.0%}) of the mean per-seed difference, seeds shared by every controller and "
    f"condition (common random numbers); no interval below {MIN_N} pairs; Bonferroni for 'every' claims"
)


@dataclass(frozen=True)
class Interval:
    """Mean paired difference and its interval (``low``/``high`` NaN when none applies), over ``n`` pairs."""

    mean: float
    low: float
    high: float
    n: int
    level: float

    @property
    def defined(self) -> bool:
        return math.isfinite(self.low) and math.isfinite(self.high)

    def outcome(self) -> str | None:
        """better (low > 0), worse (high < 0), indistinguishable (the interval covers 0), None without an
        interval. A positive difference is the favourable direction."""
        if not self.defined:
            return None
        if self.low > 0:
            return BETTER
        if self.high < 0:
            return WORSE
        return INDISTINGUISHABLE

    def within(self, margin: float) -> bool:
        """The whole interval inside [-margin, +margin]: the difference is below the resolution (with margin 0:
        a zero-width interval at 0, i.e. identical samples)."""
        return self.defined and -margin <= self.low and self.high <= margin


def _pairs(a: Sequence[float], b: Sequence[float] | None) -> np.ndarray:
    x = np.asarray(a, dtype=float)
    if b is not None:
        y = np.asarray(b, dtype=float)
        if x.shape != y.shape:
            raise ValueError(f"paired samples differ in length: {x.size} vs {y.size}")
        x = x - y
    return x[np.isfinite(x)]


def mean_interval(a: Sequence[float], b: Sequence[float] | None = None, level: float = LEVEL) -> Interval:
    """t interval of mean(a - b) over the finite pairs (of mean(a) when ``b`` is None)."""
    from scipy import stats

    d = _pairs(a, b)
    n = int(d.size)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0, level)
    m = float(d.mean())
    if n < MIN_N:
        return Interval(m, math.nan, math.nan, n, level)
    sd = float(d.std(ddof=1))
    if sd == 0.0 or np.all(d == d[0]):  # zero variance: the difference is the same on every seed
        return Interval(m, m, m, n, level)
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return Interval(m, m - half, m + half, n, level)


def ratio_interval(a: Sequence[float], b: Sequence[float], level: float = LEVEL) -> Interval:
    """Paired bootstrap interval of mean(a) / mean(b) (seeded; BCa from :data:`MIN_N_BCA` pairs)."""
    from scipy import stats

    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired samples differ in length: {x.size} vs {y.size}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = int(x.size)
    if n == 0 or float(y.mean()) == 0.0:
        return Interval(math.nan, math.nan, math.nan, n, level)
    r = float(x.mean() / y.mean())
    if n < MIN_N:
        return Interval(r, math.nan, math.nan, n, level)
    if np.all(x == x[0]) and np.all(y == y[0]):
        return Interval(r, r, r, n, level)
    res = stats.bootstrap(
        (x, y), lambda u, v, axis=-1: u.mean(axis=axis) / v.mean(axis=axis), paired=True, vectorized=True,
        confidence_level=level, n_resamples=BOOTSTRAP_RESAMPLES, method="BCa" if n >= MIN_N_BCA else "percentile",
        random_state=np.random.default_rng(BOOTSTRAP_SEED),
    )
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return Interval(r, lo, hi, n, level)


def family_level(k: int, level: float = LEVEL) -> float:
    """Per-comparison level of a family of ``k`` that must all hold (Bonferroni)."""
    return 1.0 - (1.0 - level) / max(1, k)


def claim_verdict(iv: Interval, margin: float) -> str:
    """Verdict of "A is better than B" from the interval of the favourable difference: does not hold when the
    whole interval is within +-``margin`` (no effect worth the name, even if it excludes 0) or when worse; holds
    when better; inconclusive otherwise (no interval, or an interval that covers 0 and reaches beyond the
    margin: more seeds would decide it)."""
    out = iv.outcome()
    if out is None:
        return INCONCLUSIVE
    if iv.within(margin) or out == WORSE:
        return DOES_NOT_HOLD
    return HOLDS if out == BETTER else INCONCLUSIVE


def clopper_pearson(k: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """Exact interval of a proportion k/n (NaN for n = 0)."""
    from scipy import stats

    if n <= 0:
        return math.nan, math.nan
    a = 1.0 - level
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi
