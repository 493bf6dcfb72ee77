"""Type II Wald (car::Anova), likelihood-ratio tests and survey ANOVAs against R."""

from __future__ import annotations

import pytest

from tests.analysis.reference import (
    DATASETS,
    STATISTIC_RTOL,
    close_p,
    python_analysis,
    reference,
)

R_TERMS = ["opponent", "condition", "block_order", "opponent:condition"]


def _compare(ours, theirs):
    assert list(ours["term"]) == [row["term"] for row in theirs] == R_TERMS
    for row, expected in zip(ours.itertuples(), theirs, strict=True):
        assert row.df == expected["df"]
        assert row.chisq == pytest.approx(expected["chisq"], rel=STATISTIC_RTOL)
        assert close_p(row.p, expected["p"]), (row.term, row.p, expected["p"])


@pytest.mark.parametrize("name", DATASETS)
def test_type2_wald_chisq_matches_car_anova(name):
    _compare(python_analysis(name).wald, reference(name)["anova"])


@pytest.mark.parametrize("name", DATASETS)
def test_likelihood_ratio_tests_match_anova_of_refitted_glmer_models(name):
    _compare(python_analysis(name).lrt, reference(name)["lrt"])


SURVEY_DATASETS = [name for name in DATASETS if "surveys" in reference(name)]


@pytest.mark.parametrize("name", SURVEY_DATASETS)
@pytest.mark.parametrize("test", ["oneway", "repeated"])
def test_survey_anovas_match_r_aov(name, test):
    analysis = python_analysis(name)
    ours = (analysis.survey_oneway if test == "oneway" else analysis.survey_repeated).set_index(
        "item"
    )
    expected = reference(name)["surveys"]
    assert sorted(ours.index) == sorted(row["item"] for row in expected)
    for row in expected:
        theirs = row[test]
        mine = ours.loc[row["item"]]
        assert mine["df_between"] == theirs["df_between"]
        assert mine["df_within"] == theirs["df_within"]
        assert mine["f"] == pytest.approx(theirs["f"], rel=STATISTIC_RTOL)
        assert close_p(mine["p"], theirs["p"])


def test_survey_datasets_exist():
    assert SURVEY_DATASETS, "no fixture carries survey references"
