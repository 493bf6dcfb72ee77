"""The ordinal mixed model of the Likert items against R's ordinal::clmm (survey_reference.R) on
every survey fixture, heldout_surveys among them (made after analysis/clmm.py was written), and
its handling of items it cannot fit and of the command's options."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.clmm import fit_clmm
from analysis.data import load_surveys
from analysis.survey import survey_tests
from corridor import main
from tests.analysis.reference import (
    CLMM_ESTIMATE_TOL,
    CLMM_LOGLIK_TOL,
    CLMM_SD_TOL,
    CLMM_SE_RTOL,
    FIXTURES,
    SURVEY_DATASETS,
    survey_reference,
)


@pytest.fixture(scope="module", params=SURVEY_DATASETS)
def case(request):
    name = request.param
    surveys = load_surveys(FIXTURES / f"{name}.csv.gz")
    ours = {t.item: t.clmm for t in survey_tests(surveys, model="clmm")}
    return name, ours, survey_reference(name)["items"]


def test_thresholds_coefficients_sd_and_loglik_match_clmm(case):
    name, ours, expected = case
    for row in expected:
        theirs, mine = row["clmm"], ours[row["item"]]
        assert mine is not None and mine.converged, (name, row["item"])
        assert list(mine.coef) == list(theirs["coef"])  # ordinal's names, in its order
        for key, value in theirs["coef"].items():
            assert mine.coef[key] == pytest.approx(value, abs=CLMM_ESTIMATE_TOL), (row["item"], key)
            se = theirs["se"][key]
            assert mine.se[key] == pytest.approx(se, rel=CLMM_SE_RTOL), (row["item"], key)
        assert mine.sd_participant == pytest.approx(theirs["sd_participant"], abs=CLMM_SD_TOL)
        assert mine.loglik == pytest.approx(theirs["loglik"], abs=CLMM_LOGLIK_TOL)


def test_what_clmm_prints_with_its_defaults_agrees_to_its_own_precision(case):
    """An analyst's plain clmm() call stops short of the optimum (survey_reference.R: inner
    tolerance 1e-4, a noisy Hessian); its estimates still agree with ours to 0.02."""
    _, ours, expected = case
    for row in expected:
        default, mine = row["clmm_default"], ours[row["item"]]
        assert list(mine.coef) == list(default["coef"])
        for key, value in default["coef"].items():
            assert mine.coef[key] == pytest.approx(value, abs=0.02), (row["item"], key)


def test_the_fixtures_hold_a_boundary_fit_a_missing_level_and_blank_answers():
    """The branches the parity tests must reach: a participant SD on its bound (tiny_surveys),
    thresholds named by the levels present (no answer of 1 on heldout's predictability: "2|3"
    first), and blank answers dropped (three in heldout: 40 x 3 ratings less 3)."""
    tiny = {t.item: t.clmm for t in survey_tests(load_surveys(FIXTURES / "tiny_surveys.csv.gz"),
                                                 model="clmm")}  # fmt: skip
    assert any(fit.sd_participant == 0.0 for fit in tiny.values())
    heldout = load_surveys(FIXTURES / "heldout_surveys.csv.gz")
    fits = {t.item: t.clmm for t in survey_tests(heldout, model="clmm")}
    assert next(iter(fits["predictability"].coef)) == "2|3"
    assert sum(fit.n_obs for fit in fits.values()) == 40 * 3 * len(fits) - 3
    assert {fit.n_participants for fit in fits.values()} == {40}


def test_a_large_opponent_effect_moves_answers_up_the_scale():
    """ordinal's sign: logit P(Y <= j) = theta_j - x'beta, so an opponent rated higher gets a
    positive coefficient; the thresholds ascend."""
    rng = np.random.default_rng(3)
    rows = []
    for p in range(30):
        lean = rng.normal()
        for opponent, shift in (("neg_te", 0.0), ("pos_te", 2.0)):
            answer = int(np.clip(np.round(3 + lean + shift + rng.normal()), 1, 5))
            rows.append((f"P{p}", opponent, answer))
    fit = fit_clmm(pd.DataFrame(rows, columns=["participant_id", "opponent", "response"]))
    assert fit.converged and fit.coef["opponentpos_te"] > 2
    thresholds = [v for k, v in fit.coef.items() if "|" in k]
    assert thresholds == sorted(thresholds)


@pytest.mark.parametrize(
    "answers",
    [
        [("P1", "neg_te", 3), ("P1", "pos_te", 3), ("P2", "neg_te", 3), ("P2", "pos_te", 3)],
        [("P1", "neg_te", 2), ("P1", "pos_te", 4)],  # one participant
        [("P1", "neg_te", 2), ("P2", "neg_te", 4)],  # one opponent
    ],
    ids=["one level", "one participant", "one opponent"],
)
def test_an_item_the_model_cannot_describe_gets_none(answers):
    frame = pd.DataFrame(answers, columns=["participant_id", "opponent", "response"])
    assert fit_clmm(frame) is None


def test_the_command_writes_the_documented_clmm_keys(tmp_path, capsys):
    out = tmp_path / "survey.json"
    path = FIXTURES / "heldout_surveys.csv.gz"
    assert main(["analyze", "survey", "--surveys", str(path), "--model", "clmm",
                 "--json", str(out)]) == 0  # fmt: skip
    assert "cumulative link mixed model" in capsys.readouterr().out
    written = json.loads(out.read_text())
    expected = {row["item"]: row["clmm"] for row in survey_reference("heldout_surveys")["items"]}
    for item in written["items"]:
        clmm = item["clmm"]
        assert {"coef", "se", "sd_participant", "loglik"} <= set(clmm)
        assert clmm["coef"]["opponentnon_te"] == pytest.approx(
            expected[item["item"]]["coef"]["opponentnon_te"], abs=CLMM_ESTIMATE_TOL
        )
    assert main(["analyze", "survey", "--surveys", str(path), "--json", str(out)]) == 0
    assert all("clmm" not in item for item in json.loads(out.read_text())["items"])


def test_an_unknown_model_is_refused(capsys):
    path = FIXTURES / "tiny_surveys.csv.gz"
    with pytest.raises(SystemExit) as stop:
        main(["analyze", "survey", "--surveys", str(path), "--model", "polr"])
    assert stop.value.code == 2
    assert "invalid choice: 'polr'" in capsys.readouterr().err
