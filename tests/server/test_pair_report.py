"""The report of a study with human blocks: the crossed GLMM for a study of human blocks only,
fitted on the rounds with a person across."""

from __future__ import annotations

import json
from types import SimpleNamespace

from analysis.formula import DEFAULT_FORMULA
from server.services.report import PAIRED_FORMULA, _people_only, formula
from study_protocol.loader import STUDY_PROTOCOLS


def study(**protocol):
    return SimpleNamespace(protocol_json=json.dumps(protocol))


def test_a_study_of_human_blocks_only_gets_the_crossed_model():
    only_people = {
        "blocks": {"opponents": ["human", "human"]},
        "analysis": {"formula": DEFAULT_FORMULA},
    }
    assert formula(study(**only_people)) == PAIRED_FORMULA
    assert "(1 | partner_id)" in PAIRED_FORMULA
    mixed = json.loads((STUDY_PROTOCOLS / "pairs.json").read_text())
    assert formula(study(**mixed)) == DEFAULT_FORMULA  # agent rounds have no partner_id
    own = {**only_people, "analysis": {"formula": "success ~ condition + (1 | participant_id)"}}
    assert formula(study(**own)) == own["analysis"]["formula"]  # the experimenter's own


def test_the_crossed_model_reads_only_the_rounds_with_a_person_across():
    rounds = (
        b"participant_id,opponent,partner_id,partner_kind\n"
        b"p1,human,p2,human\np2,human,p1,human\np3,human,,agent_fallback\n"
    )
    only_people = study(blocks={"opponents": ["human"]}, analysis={"formula": DEFAULT_FORMULA})
    kept = _people_only(rounds, only_people).decode().splitlines()
    assert kept == ["participant_id,opponent,partner_id,partner_kind", "p1,human,p2,human",
                    "p2,human,p1,human"]  # fmt: skip
    mixed = study(blocks={"opponents": ["human", "non_te"]}, analysis={"formula": DEFAULT_FORMULA})
    assert _people_only(rounds, mixed) == rounds


def test_the_report_renders_the_crossed_model():
    from analysis.report import render_report
    from analysis.synthetic import paired_rounds

    html = render_report(paired_rounds(20, 12, seed=1), None, formula=PAIRED_FORMULA).html
    assert PAIRED_FORMULA in html  # the methods paragraph names the model it fitted
    assert DEFAULT_FORMULA not in html


def test_a_report_of_human_blocks_only_has_their_survey_answers():
    """Surveys that rate one opponent (human, in two blocks): the report shows the answers and
    compares nothing (its one-way ANOVA of one group was a 500)."""
    import numpy as np
    import pandas as pd

    from analysis.data import validate_surveys
    from analysis.report import render_report
    from analysis.synthetic import paired_rounds

    rounds = paired_rounds(20, 12, seed=1)
    rng = np.random.default_rng(2)
    people = sorted(rounds["participant_id"].astype(str).unique())
    surveys = validate_surveys(pd.DataFrame(
        [(p, "human", order, "intent_clarity", int(rng.integers(1, 6)))
         for p in people for order in (1, 2)],
        columns=["participant_id", "opponent", "block_order", "item", "response"],
    ))  # fmt: skip
    html = render_report(rounds, surveys, formula=PAIRED_FORMULA).html
    assert "Survey: answers per item and opponent" in html
    assert "survey_oneway" not in html
