"""emmeans-style opponent contrasts and the Tukey adjustment against R."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, stats

from analysis.contrasts import estimated_marginal_means, tukey_critical_value, tukey_p
from tests.analysis.reference import (
    ALL_CASES,
    ESTIMATE_TOL,
    SE_RTOL,
    close_tukey_p,
    python_analysis,
    written,
)


@pytest.mark.parametrize("name", ALL_CASES)
def test_contrasts_match_emmeans(name):
    """emmeans(m, pairwise ~ opponent | condition) where the model has both (~ opponent where it
    has no condition, nothing where it has no opponent), whatever else the formula holds: other
    factors averaged with equal weights, numeric covariates at their mean."""
    expected = written(name)["contrasts"]
    ours = python_analysis(name).contrasts
    assert list(zip(ours["condition"], ours["contrast"], strict=True)) == [
        (row.get("condition"), row["contrast"]) for row in expected
    ]
    for row, theirs in zip(ours.itertuples(), expected, strict=True):
        assert row.estimate == pytest.approx(theirs["estimate"], abs=ESTIMATE_TOL)
        assert row.se == pytest.approx(theirs["se"], rel=SE_RTOL)
        assert row.z == pytest.approx(theirs["z"], rel=SE_RTOL, abs=ESTIMATE_TOL / theirs["se"])
        assert close_tukey_p(row.p_tukey, theirs["p_tukey"]), (row.p_tukey, theirs["p_tukey"])
        # Tukey-adjusted 95 % intervals (emmeans' confint), and the odds ratios' (type = response)
        assert row.ci_low == pytest.approx(theirs["ci_low"], abs=ESTIMATE_TOL)
        assert row.ci_high == pytest.approx(theirs["ci_high"], abs=ESTIMATE_TOL)
        for key in ("odds_ratio", "or_low", "or_high"):
            assert getattr(row, key) == pytest.approx(theirs[key], rel=ESTIMATE_TOL)


@pytest.mark.parametrize("name", ALL_CASES)
def test_marginal_means_match_emmeans_on_both_scales(name):
    expected = written(name)["marginal_means"]
    ours = python_analysis(name).marginal_means
    keys = [k for k in ("opponent", "condition") if k in ours.columns]
    assert [tuple(row[k] for k in keys) for _, row in ours.iterrows()] == [
        tuple(row[k] for k in keys) for row in expected
    ]
    for row, theirs in zip(ours.itertuples(), expected, strict=True):
        assert row.emmean == pytest.approx(theirs["emmean"], abs=ESTIMATE_TOL)
        assert row.se == pytest.approx(theirs["se"], rel=SE_RTOL)
        for key in ("prob", "prob_low", "prob_high"):
            assert getattr(row, key) == pytest.approx(theirs[key], abs=ESTIMATE_TOL)
        assert row.prob_se == pytest.approx(theirs["prob_se"], rel=SE_RTOL)


def test_tukey_interval_is_wider_than_the_unadjusted_one_and_covers_the_family():
    """qtukey(0.95, 3, Inf) / sqrt(2) = 2.3437 (R): the simultaneous interval for three means."""
    assert tukey_critical_value(3) == pytest.approx(2.3437005879021418, rel=1e-8)
    assert tukey_critical_value(2) == pytest.approx(stats.norm.ppf(0.975), rel=1e-12)
    # the adjusted p of a contrast exactly at the interval's edge is 0.05
    assert tukey_p(np.array([tukey_critical_value(3)]), 3)[0] == pytest.approx(0.05, rel=1e-6)


def test_tukey_p_is_the_studentized_range_of_three_normal_means():
    """P(range of 3 standard normals > sqrt(2) |z|), integrated directly."""
    for z in (0.5, 1.71, 2.65):
        q = np.sqrt(2) * z
        below, _ = integrate.quad(
            lambda x, q=q: 3 * stats.norm.pdf(x) * (stats.norm.cdf(x) - stats.norm.cdf(x - q)) ** 2,
            -np.inf,
            np.inf,
        )
        assert tukey_p(np.array([z]), 3)[0] == pytest.approx(1 - below, rel=1e-6)


def test_tukey_p_for_two_means_is_the_two_sided_normal_p():
    assert tukey_p(np.array([1.96]), 2)[0] == pytest.approx(0.05, abs=1e-4)


def test_contrasts_are_differences_of_marginal_means():
    analysis = python_analysis("paper")
    means = estimated_marginal_means(analysis.results).set_index(["condition", "opponent"])
    for row in analysis.contrasts.itertuples():
        first, second = row.contrast.split(" - ")
        difference = (
            means.loc[(row.condition, first), "emmean"]
            - means.loc[(row.condition, second), "emmean"]
        )
        assert row.estimate == pytest.approx(difference, abs=1e-12)
