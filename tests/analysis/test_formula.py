"""lme4 formulas read as R reads them (analysis/reference/design_reference.R wrote what R says),
and formulas that cannot be read or used named as such."""

from __future__ import annotations

import json
import re

import pandas as pd
import pytest

from analysis.design import Design
from analysis.formula import DEFAULT_FORMULA, FormulaError, parse
from tests.analysis.reference import FIXTURES

DESIGN = json.loads((FIXTURES / "design.json").read_text())
FRAME = pd.DataFrame(DESIGN["frame"]).astype(
    {c: "category" for c in ("opponent", "condition", "own_objective")}
)


@pytest.mark.parametrize("case", DESIGN["cases"], ids=lambda c: c["formula"])
def test_terms_columns_and_random_terms_are_rs(case):
    """terms() labels and their order (by degree, variables in order of appearance), the
    intercept, model.matrix's column names (contrasts or indicators by R's rule, first variable
    fastest), and lme4's expansion of || into its terms."""
    formula = parse(case["formula"])
    assert list(formula.fixed.labels) == case["terms"]
    assert formula.fixed.intercept == case["intercept"]
    assert list(Design.learn(formula.fixed, FRAME).names) == case["columns"]
    random = [(t.group, list(Design.learn(t.terms, FRAME).names)) for t in formula.random]
    assert random == [(r["group"], r["columns"]) for r in case["random"]]


def test_a_formula_prints_as_it_was_written_and_its_refits_as_r_would_write_them():
    formula = parse(
        "success ~ opponent*condition  + block_order + (1 + opponent || participant_id)"
    )
    assert formula.text() == (
        "success ~ opponent*condition + block_order + (1 + opponent || participant_id)"
    )
    reduced = formula.with_fixed(formula.fixed.without({"opponent:condition"}))
    assert reduced.text() == (
        "success ~ opponent + condition + block_order + (1 | participant_id) + "
        "(0 + opponent | participant_id)"
    )
    assert parse(DEFAULT_FORMULA).with_fixed(parse(DEFAULT_FORMULA).fixed).text() == DEFAULT_FORMULA


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("success ~ opponent", "no random-effect term"),
        ("y ~ opponent + (1 | participant_id)", "the response must be success"),
        ("success opponent", "needs a response and '~'"),
        ("success ~ log(block_order) + (1 | participant_id)", "log() is not supported"),
        ("success ~ speed + (1 | participant_id)", "'speed', which is not a column"),
        ("success ~ opponent + (1 | block_order)", "must be a factor column"),
        ("success ~ opponent + (1 | participant_id", "expected ')'"),
        ("success ~ opponent + 1 | participant_id", "cannot read '|'"),
        ("success ~ opponent * (1 | participant_id)", "cannot be nested"),
        ("success ~ opponent - (1 | participant_id)", "cannot be subtracted"),
        ("success ~ opponent ++ (1 | participant_id)", "unexpected '+'"),
        ("success ~ opponent^0 + (1 | participant_id)", "positive whole number"),
        ("success ~ 2 + (1 | participant_id)", "only 0 and 1"),
        ("success ~ success + (1 | participant_id)", "cannot also be a predictor"),
    ],
)
def test_a_formula_that_cannot_be_read_is_named(text, message):
    with pytest.raises(FormulaError, match=re.escape(message)):
        parse(text)
