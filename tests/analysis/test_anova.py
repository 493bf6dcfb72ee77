"""Type II Wald (car::Anova), likelihood-ratio tests and survey ANOVAs against R."""

from __future__ import annotations

import pytest

from tests.analysis.reference import (
    CHISQ_ATOL,
    CHISQ_RTOL,
    DATASETS,
    close_p,
    python_analysis,
    reference,
)

R_TERMS = ["opponent", "condition", "block_order", "opponent:condition"]


def _compare(ours, theirs):
    assert list(ours["term"]) == [row["term"] for row in theirs] == R_TERMS
    for row, expected in zip(ours.itertuples(), theirs, strict=True):
        assert row.df == expected["df"]
        assert row.chisq == pytest.approx(expected["chisq"], rel=CHISQ_RTOL, abs=CHISQ_ATOL)
        assert close_p(row.p, expected["p"]), (row.term, row.p, expected["p"])


@pytest.mark.parametrize("name", DATASETS)
def test_type2_wald_chisq_matches_car_anova(name):
    _compare(python_analysis(name).wald, reference(name)["anova"])


@pytest.mark.parametrize("name", DATASETS)
def test_likelihood_ratio_tests_match_anova_of_refitted_glmer_models(name):
    lrt = python_analysis(name).lrt
    _compare(lrt, reference(name)["lrt"])
    assert lrt["converged"].dtype == bool and lrt["converged"].all()
