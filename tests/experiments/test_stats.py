"""Paired intervals and verdicts against independent truth: textbook t quantiles, scipy's own paired t-test
interval, the coverage of a known mean over many simulated samples, the exact binomial interval, and a
closed-form delta-method interval for the ratio."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from sphere_mpc.experiments import stats
from sphere_mpc.experiments.studies.common import factor_claim, family_claim, paired_claim


def test_t_interval_matches_the_textbook_quantile():
    # d = a - b = [1, 2, 3, 4]: mean 2.5, sd sqrt(5/3), t(0.975, 3) = 3.182446305 (printed tables)
    iv = stats.mean_interval([2, 4, 6, 8], [1, 2, 3, 4])
    half = 3.182446305 * math.sqrt(5 / 3) / 2
    assert iv.n == 4 and iv.mean == pytest.approx(2.5)
    assert (iv.low, iv.high) == pytest.approx((2.5 - half, 2.5 + half), rel=1e-8)


def test_t_interval_equals_scipys_paired_t_test_interval():
    rng = np.random.default_rng(3)
    a, b = rng.normal(1.0, 1.0, 12), rng.normal(0.7, 1.0, 12)
    ci = sps.ttest_rel(a, b).confidence_interval(0.9)
    iv = stats.mean_interval(a, b, level=0.9)
    assert (iv.low, iv.high) == pytest.approx((ci.low, ci.high), rel=1e-10)


def test_t_interval_covers_a_known_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(11)
    covered = 0
    trials = 2000
    for _ in range(trials):
        iv = stats.mean_interval(rng.normal(0.3, 2.0, 6))
        covered += iv.low <= 0.3 <= iv.high
    assert abs(covered / trials - 0.95) < 0.015


def test_small_samples_zero_variance_identical_samples_and_nans():
    few = stats.mean_interval([1.0, 2.0], [0.0, 0.0])
    assert few.n == 2 and few.mean == 1.5 and not few.defined and few.outcome() is None
    same = stats.mean_interval([3.0, 4.0, 5.0], [2.0, 3.0, 4.0])  # the difference is 1 on every seed
    assert (same.low, same.high) == (1.0, 1.0) and same.outcome() == stats.BETTER
    ident = stats.mean_interval([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert (ident.low, ident.high) == (0.0, 0.0) and ident.outcome() == stats.INDISTINGUISHABLE
    assert stats.claim_verdict(ident, 0.0) == stats.DOES_NOT_HOLD  # identical: no effect at all
    nan = stats.mean_interval([1.0, math.nan, 2.0, 3.0], [0.0, 0.0, math.nan, 1.0])  # only finite pairs count
    assert nan.n == 2
    with pytest.raises(ValueError):
        stats.mean_interval([1.0, 2.0], [1.0])


def test_three_way_outcome_and_verdicts():
    def iv(lo, hi):
        return stats.Interval((lo + hi) / 2, lo, hi, 10, 0.95)

    assert stats.claim_verdict(iv(0.5, 1.5), 0.1) == stats.HOLDS
    assert stats.claim_verdict(iv(-1.5, -0.5), 0.1) == stats.DOES_NOT_HOLD
    assert stats.claim_verdict(iv(-0.5, 1.5), 0.1) == stats.INCONCLUSIVE
    assert stats.claim_verdict(iv(-0.05, 0.05), 0.1) == stats.DOES_NOT_HOLD  # within the resolution
    assert stats.claim_verdict(iv(0.01, 0.05), 0.1) == stats.DOES_NOT_HOLD  # significant, but immaterial
    assert stats.claim_verdict(stats.Interval(1.0, math.nan, math.nan, 2, 0.95), 0.1) == stats.INCONCLUSIVE


def test_clopper_pearson_equals_scipys_exact_binomial_interval():
    for k, n in ((0, 5), (3, 7), (6, 6), (12, 20)):
        ci = sps.binomtest(k, n).proportion_ci(0.95, method="exact")
        assert stats.clopper_pearson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-9)


def test_ratio_interval_agrees_with_the_delta_method_for_a_large_sample():
    rng = np.random.default_rng(5)
    b = rng.normal(9.0, 1.0, 400)
    a = 1.44 * b + rng.normal(0.0, 0.8, 400)
    iv = stats.ratio_interval(a, b)
    r = a.mean() / b.mean()
    # delta method: var(mean(a)/mean(b)) ~ var(a - r b) / (n mean(b)^2)
    se = np.std(a - r * b, ddof=1) / (math.sqrt(a.size) * b.mean())
    assert iv.mean == pytest.approx(r)
    assert (iv.low, iv.high) == pytest.approx((r - 1.96 * se, r + 1.96 * se), abs=0.3 * 1.96 * se)


def test_bonferroni_level():
    assert stats.family_level(1) == pytest.approx(0.95) and stats.family_level(5) == pytest.approx(0.99)


def test_paired_claim_direction_unit_and_interval_of_a_minus_b():
    a, b = [1.0, 1.1, 0.9, 1.05], [2.0, 2.2, 1.9, 2.0]
    row = paired_claim("A lower", "x", "yes", "set", a=a, b=b, a_label="A", b_label="B", unit="°")
    iv = stats.mean_interval(a, b)
    assert row["verdict"] == "holds" and row["unit"] == "°" and row["reading"] == "default"
    assert (row["ci_low"], row["ci_high"]) == pytest.approx((iv.low, iv.high)) and row["ci_high"] < 0
    worse = paired_claim("A higher", "x", "yes", "set", a=a, b=b, a_label="A", b_label="B", unit="°",
                         lower_is_better=False, reading="r2")
    assert worse["verdict"] == "does not hold" and worse["reading"] == "r2"
    one = paired_claim("A lower", "x", "yes", "set", a=[1.0], b=[2.0], a_label="A", b_label="B", unit="°")
    assert one["verdict"] == "inconclusive" and one["ci_low"] is None


def test_family_claim_needs_every_member_and_fails_on_any():
    good = ([1.0, 1.1, 0.9], [2.0, 2.1, 2.0])
    unclear = ([1.0, 3.0, 0.0], [2.0, 1.0, 2.5])
    bad = ([3.0, 3.1, 2.9], [2.0, 2.1, 2.0])
    kw = dict(unit="°")
    assert family_claim("c", "r", "p", "s", pairs={"x": good, "y": good}, **kw)["verdict"] == "holds"
    assert family_claim("c", "r", "p", "s", pairs={"x": good, "y": unclear}, **kw)["verdict"] == "inconclusive"
    row = family_claim("c", "r", "p", "s", pairs={"x": good, "y": unclear, "z": bad}, **kw)
    assert row["verdict"] == "does not hold"
    # the interval shown is the weakest member's, at the Bonferroni level of three comparisons
    iv = stats.mean_interval(*bad, level=stats.family_level(3))
    assert (row["ci_low"], row["ci_high"]) == pytest.approx((iv.low, iv.high))


def test_factor_claim_not_testable_when_the_factor_barely_moves_the_result():
    base = [5.0, 6.0, 7.0, 5.5]
    flat = factor_claim("rises with drag", "r", "p", "s", levels={"0": base, "1": [x + 0.001 for x in base],
                                                                   "2": [x + 0.002 for x in base]}, unit="°")
    assert flat["verdict"] == "not testable" and flat["testable_if"]
    rising = factor_claim("rises", "r", "p", "s", levels={"0": base, "1": [x + 0.5 for x in base],
                                                          "2": [x + 1.0 for x in base]}, unit="°")
    assert rising["verdict"] == "holds"
    dip = factor_claim("rises", "r", "p", "s", levels={"0": base, "1": [x + 0.8 for x in base],
                                                       "2": [x + 0.5 for x in base]}, unit="°")
    assert dip["verdict"] == "does not hold"


def test_a_verdict_the_resolution_rule_moves_gets_its_significance_only_twin():
    from sphere_mpc.experiments.studies.common import expand_readings

    a, b = [10.0, 10.1, 9.9, 10.05], [10.1, 10.2, 10.0, 10.16]  # 0.1 lower on every seed: significant, < 2 %
    rows = expand_readings([paired_claim("A lower", "x", "yes", "s", a=a, b=b, a_label="A", b_label="B", unit="°")])
    assert [r["verdict"] for r in rows] == ["does not hold", "holds"]
    assert "resolution" in rows[0]["reading"] and "significance only" in rows[1]["reading"]
    assert all(k in rows[1] for k in ("ci_low", "ci_high")) and not any(k.startswith("_") for r in rows for k in r)
    big = expand_readings([paired_claim("A lower", "x", "yes", "s", a=a, b=[x + 1 for x in b], a_label="A",
                                        b_label="B", unit="°")])
    assert len(big) == 1 and big[0]["reading"] == "default"  # both rules agree: one row
    # a factor the model barely responds to: not testable with the resolution, the steps' verdict without
    base = [5.0, 6.0, 7.0, 5.5]
    flat = expand_readings([factor_claim("rises", "r", "p", "s", levels={"0": base, "1": [x - 0.01 for x in base]},
                                         unit="°")])
    assert [r["verdict"] for r in flat] == ["not testable", "does not hold"]
    assert flat[1]["testable_if"] == "" and flat[0]["testable_if"]
