"""emmeans-style opponent contrasts and the Tukey adjustment against R."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, stats

from analysis.contrasts import estimated_marginal_means, opponent_contrasts, tukey_p
from tests.analysis.reference import (
    DATASETS,
    ESTIMATE_TOL,
    STATISTIC_RTOL,
    close_tukey_p,
    python_analysis,
    reference,
)


@pytest.mark.parametrize("name", DATASETS)
def test_contrasts_match_emmeans(name):
    expected = reference(name)["contrasts"]
    ours = python_analysis(name).contrasts
    assert list(zip(ours["condition"], ours["contrast"], strict=True)) == [
        (row["condition"], row["contrast"]) for row in expected
    ]
    for row, theirs in zip(ours.itertuples(), expected, strict=True):
        assert row.estimate == pytest.approx(theirs["estimate"], abs=ESTIMATE_TOL)
        assert row.se == pytest.approx(theirs["se"], abs=ESTIMATE_TOL)
        assert row.z == pytest.approx(theirs["z"], rel=STATISTIC_RTOL, abs=1e-4)
        assert close_tukey_p(row.p_tukey, theirs["p_tukey"]), (row.p_tukey, theirs["p_tukey"])
        assert row.odds_ratio == pytest.approx(theirs["odds_ratio"], rel=STATISTIC_RTOL)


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
    assert opponent_contrasts(analysis.results).equals(analysis.contrasts)
