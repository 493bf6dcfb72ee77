"""Type II Wald (car::Anova), likelihood-ratio tests and their models' comparison table against
R, for every fixture case (each term of its formula)."""

from __future__ import annotations

import math

import pytest

from tests.analysis.reference import (
    ALL_CASES,
    CHISQ_ATOL,
    CHISQ_RTOL,
    ESTIMATE_TOL,
    close_p,
    current,
    python_analysis,
    written,
)


def _compare(ours, theirs):
    assert list(ours["term"]) == [row["term"] for row in theirs]
    for row, expected in zip(ours.itertuples(), theirs, strict=True):
        assert row.df == expected["df"]
        assert row.chisq == pytest.approx(expected["chisq"], rel=CHISQ_RTOL, abs=CHISQ_ATOL)
        assert close_p(row.p, expected["p"]), (row.term, row.p, expected["p"])


@pytest.mark.parametrize("name", ALL_CASES)
def test_type2_wald_chisq_matches_car_anova(name):
    expected = written(name)["anova"]
    _compare(python_analysis(name).wald, expected)


@pytest.mark.parametrize("name", ALL_CASES)
def test_likelihood_ratio_tests_match_anova_of_refitted_glmer_models(name):
    expected = written(name)["lrt"]
    lrt = python_analysis(name).lrt
    _compare(lrt, expected)
    assert lrt["converged"].dtype == bool and lrt["converged"].all()


@pytest.mark.parametrize("name", ALL_CASES)
def test_the_model_comparison_table_is_rs_anova_of_each_pair(name):
    """Two rows per term (the model without it, then with it), as anova(smaller, larger):
    npar, AIC, BIC, logLik, deviance; chi-square, df and p on the second row only."""
    expected = [model for row in current(name)["lrt"] for model in row["models"]]
    ours = python_analysis(name).comparison
    assert len(ours) == len(expected)
    for row, theirs in zip(ours.itertuples(), expected, strict=True):
        assert row.npar == theirs["npar"]
        for key in ("aic", "bic", "loglik", "deviance"):
            assert getattr(row, key) == pytest.approx(theirs[key], abs=2 * ESTIMATE_TOL), key
        if theirs["chisq"] is None:
            assert math.isnan(row.chisq) and math.isnan(row.p)
        else:
            assert row.df == theirs["df"]
            assert row.chisq == pytest.approx(theirs["chisq"], rel=CHISQ_RTOL, abs=CHISQ_ATOL)
            assert close_p(row.p, theirs["p"])
