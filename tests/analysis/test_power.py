"""Simulation-based power: chance level under no effect, full power under a large one, common random
numbers (a monotone curve), the searches for the smallest n and for the detectable effect checked
against independent simulations, stated effects, the caveat, and the command's outputs and
errors."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

import corridor
from analysis import power as P
from analysis.contrasts import opponent_contrasts
from analysis.data import DataError
from analysis.glmm import Model
from analysis.power import effects_from_fit, first_size_reaching, power_analysis
from analysis.synthetic import NULL_EFFECTS, StudyEffects, nested_rounds, synthetic_rounds

CONTRAST = "collaboration: neg_te - pos_te"


def test_without_opponent_effects_detections_stay_near_alpha():
    result = power_analysis(
        [12], sims=40, effects=NULL_EFFECTS, rounds_per_block=40, seed=1, search=False
    )
    assert result.table.shape == (1, 7)  # six contrasts and the omnibus test
    assert (result.table.to_numpy() <= 0.15).all()
    assert result.converged[12] == 40


def test_failed_fits_are_counted_and_power_is_over_the_fits_that_worked():
    """Three or six participants and 8 rounds a block: some samples have an opponent x condition
    cell of only successes (complete separation). They are counted, not fatal, and the power of
    each size is a share of its usable fits (9 of 10, not 9 of 12), with the Monte-Carlo SE of a
    binomial share."""
    big = replace(StudyEffects(), opponent={"neg_te": 0.0, "non_te": 0.1, "pos_te": 1.5})
    result = power_analysis([3, 6], 12, big, rounds_per_block=8, seed=0, search=False)
    for n in (3, 6):
        assert result.converged[n] + result.inestimable[n] + result.not_converged[n] == 12
        assert result.inestimable[n] > 0 and result.converged[n] > 0
    hits = result.table * pd.Series(result.converged)[result.table.index].to_numpy()[:, None]
    np.testing.assert_allclose(hits, np.round(hits), atol=1e-9)  # whole detections of used fits
    assert (result.table.to_numpy() <= 1).all()
    p, fits = result.table.loc[6], result.converged[6]
    np.testing.assert_allclose(result.mcse.loc[6], np.sqrt(p * (1 - p) / fits))
    data = result.to_json()
    assert data["failed"]["3"]["inestimable"] == result.inestimable[3]
    assert all("mcse" in row for row in data["power"])
    assert "inestimable" in result.table_markdown()


def test_a_large_effect_is_always_found_and_power_grows_with_participants():
    big = replace(StudyEffects(), opponent={"neg_te": 0.0, "non_te": 0.1, "pos_te": 1.2})
    result = power_analysis([4, 12], 20, big, rounds_per_block=40, seed=2, search=False)
    strong = result.table[("collaboration", "neg_te - pos_te")]
    assert strong[12] == 1.0
    weak = result.table[("collaboration", "neg_te - non_te")]
    assert weak[12] < 0.6
    assert first_size_reaching(result)["collaboration: neg_te - pos_te"] in (4, 12)


def test_effects_are_read_back_from_a_fit():
    truth = StudyEffects()
    fitted = effects_from_fit(Model(synthetic_rounds(60, 100, truth, seed=3)).fit())
    assert fitted.opponent["neg_te"] == 0.0
    for opponent in ("non_te", "pos_te"):
        assert fitted.opponent[opponent] == pytest.approx(truth.opponent[opponent], abs=0.15)
    assert fitted.competition == pytest.approx(truth.competition, abs=0.15)
    assert fitted.participant_sd == pytest.approx(truth.participant_sd, abs=0.15)


def test_the_command_writes_table_search_plot_and_the_pilots_caveat(tmp_path, capsys):
    pilot = tmp_path / "pilot.csv"
    synthetic_rounds(10, 20, seed=4).to_csv(pilot, index=False)
    out = tmp_path / "power"
    code = corridor.main(["analyze", "power", "--participants", "8,4", "--sims", "3",
                          "--rounds", "20", "--pilot", str(pilot), "--jobs", "1",
                          "--max-participants", "30", "--out", str(out)])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "Smallest n for 80 % power" in printed and "the pilot's own estimates" in printed
    data = json.loads((out / "power.json").read_text())
    assert data["sizes"] == [4, 8] and data["sims"] == 3 and data["wall_seconds"] > 0
    assert len(data["power"]) == 2 * 7
    assert {s["test"] for s in data["sizes_needed"]} == set(data["tests"])
    assert P.OMNIBUS_TEST in data["tests"] and len(data["effects_detected"]) == 2
    assert data["caveat"].startswith("these effects are the pilot's own estimates (10 participants")
    assert (out / "power.png").stat().st_size > 0
    assert "| 8 |" in (out / "power.md").read_text()


def test_an_effect_stated_for_the_searched_contrast_has_no_caveat(tmp_path, capsys):
    out = tmp_path / "power"
    assert corridor.main(["analyze", "power", "--sims", "3", "--rounds", "12", "--detect-at",
                          "6", "--tests", "collaboration: pos_te - neg_te", "--effect",
                          "collaboration: neg_te - pos_te = OR 0.5", "--effect", "Paper",
                          "--jobs", "1",
                          "--max-participants", "30", "--out", str(out)]) == 0  # fmt: skip
    data = json.loads((out / "power.json").read_text())
    assert data["caveat"] is None and data["tests"] == [CONTRAST]
    assert data["contrasts_log_odds"][CONTRAST] == pytest.approx(np.log(0.5))
    assert "Caveat" not in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--participants", "12,x"], "comma-separated"),
        (["--participants", "1,12"], "at least 2"),
        (["--participants", "12", "--sims", "0"], "--sims must be at least 1"),
        (["--participants", "12", "--pilot", "/no/such.csv"], "not found"),
        (["--target-power", "1.2"], "--target-power must be between --alpha (0.05) and 1"),
        (["--detect-at", "1"], "--detect-at must be at least 2"),
        (["--jobs", "0"], "--jobs must be at least 1"),
        (["--max-participants", "24"], "--max-participants must exceed --detect-at (24)"),
        (["--tests", "omnibus,collaboration: pos_te"], "unknown test"),
        (["--effect", "collaboration: neg_te - pos_te = 0.8"], "not an effect"),
        (["--effect", "teamwork: neg_te - pos_te = OR 0.8"], "the condition is one of"),
        (["--effect", "collaboration: neg_te - robot = OR 0.8"], "not 'robot'"),
        (["--effect", "collaboration: neg_te - pos_te = OR -2"], "an odds ratio is above 0"),
        (
            [
                "--effect",
                "collaboration: neg_te - pos_te = OR 0.8",
                "--effect",
                "collaboration: neg_te - non_te = OR 0.9",
                "--effect",
                "collaboration: non_te - pos_te = OR 0.5",
            ],
            "contradict each other",
        ),
    ],
)
def test_bad_input_is_named(args, message, capsys):
    with pytest.raises(SystemExit) as stop:
        corridor.main(["analyze", "power", *args])
    assert stop.value.code == 2
    assert message in capsys.readouterr().err


def test_an_effects_file_with_unknown_keys_is_refused(tmp_path, capsys):
    path = tmp_path / "effects.json"
    path.write_text(json.dumps({"intercept": 1.0, "bogus": 2}))
    with pytest.raises(SystemExit):
        corridor.main(["analyze", "power", "--participants", "12", "--effects", str(path)])
    assert "expected an object with keys" in capsys.readouterr().err


def test_the_default_effects_are_the_papers_table():
    for test, (estimate, _) in P.PAPER_TABLE.items():
        assert P.contrast_value(StudyEffects(), test) == pytest.approx(estimate, abs=1e-12)
    assert P.largest_contrast(StudyEffects()) == CONTRAST


def test_a_fits_contrasts_are_emmeans():
    """The power's fast contrasts are opponent_contrasts' (emmeans) estimates and SEs."""
    results = Model(synthetic_rounds(12, 40, seed=5)).fit()
    estimates, ses, _ = P.study_statistics(results)
    table = opponent_contrasts(results)
    names = list(table["condition"] + ": " + table["contrast"])
    assert names == list(P.CONTRASTS)
    np.testing.assert_allclose(estimates, table["estimate"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ses, table["se"], rtol=1e-12)


def test_stated_effects_set_their_contrast_and_change_the_rest_least():
    paper = StudyEffects()
    test, value = P.parse_effect("collaboration: pos_te - neg_te = OR 1.5")
    assert test == CONTRAST and value == pytest.approx(-np.log(1.5))  # the sign turned
    changed = P.set_contrasts(paper, [(test, value)])
    assert P.contrast_value(changed, CONTRAST) == pytest.approx(value)
    for other in P.CONTRASTS:
        if other.startswith("competition"):
            assert P.contrast_value(changed, other) == pytest.approx(P.contrast_value(paper, other))
    # least change: neg_te and pos_te move apart by the same amount, non_te stays
    assert changed.opponent["non_te"] == pytest.approx(paper.opponent["non_te"])
    assert P.parse_effect("competition:non_te-pos_te = log-odds -0.15") == (
        "competition: non_te - pos_te",
        -0.15,
    )
    three = [P.parse_effect(f"collaboration: {pair} = log-odds {v}")
             for pair, v in (("neg_te - non_te", -0.14), ("neg_te - pos_te", -0.22),
                             ("non_te - pos_te", -0.08))]  # fmt: skip
    consistent = P.set_contrasts(NULL_EFFECTS, three)
    for test, value in three:
        assert P.contrast_value(consistent, test) == pytest.approx(value)
    with pytest.raises(DataError, match="contradict"):
        P.set_contrasts(NULL_EFFECTS, [*three[:2], (three[2][0], 0.3)])


def test_scaling_multiplies_every_opponent_difference():
    paper = StudyEffects()
    scaled = P.scale_effects(paper, 1.5)
    for test in P.CONTRASTS:
        assert P.contrast_value(scaled, test) == pytest.approx(1.5 * P.contrast_value(paper, test))
    assert all(P.contrast_value(P.scale_effects(paper, 0.0), t) == pytest.approx(0.0)
               for t in P.CONTRASTS)  # fmt: skip


def test_common_random_numbers_nest_the_sizes_and_only_raise_successes():
    """A study of 8 is the first 8 participants of the study of 14 (the same rows), and a larger
    Pos-TE effect only turns failures into successes, in Pos-TE rounds only."""
    small, large = nested_rounds(8, 12, seed=(3, 1)), nested_rounds(14, 12, seed=(3, 1))
    pd.testing.assert_frame_equal(small, large.iloc[: len(small)])
    assert not small.equals(nested_rounds(8, 12, seed=(3, 2)))
    bigger = replace(StudyEffects(), opponent={"neg_te": 0.0, "non_te": 0.14, "pos_te": 1.0})
    more = nested_rounds(14, 12, bigger, seed=(3, 1))
    assert (more["success"] >= large["success"]).all()
    assert (more["success"] > large["success"]).any()
    assert (more["success"] == large["success"])[large["opponent"] != "pos_te"].all()


def test_the_nested_design_follows_the_protocol_and_the_effects():
    rounds = nested_rounds(600, 20, seed=(0, 0))
    blocks = rounds.groupby("participant_id")[["opponent", "block_order"]].apply(
        lambda f: tuple(f.drop_duplicates().sort_values("block_order")["opponent"])
    )
    assert blocks.value_counts().tolist() == [100] * 6  # the six orders in turn
    per_four = rounds.groupby(["participant_id", "block_order", (rounds["round_index"] - 1) // 4])
    assert (per_four["condition"].apply(lambda c: (c == "collaboration").sum()) == 2).all()
    fitted = effects_from_fit(Model(rounds).fit())
    truth = StudyEffects()
    assert fitted.opponent["pos_te"] == pytest.approx(truth.opponent["pos_te"], abs=0.1)
    assert fitted.competition == pytest.approx(truth.competition, abs=0.1)
    assert fitted.participant_sd == pytest.approx(truth.participant_sd, abs=0.06)


def test_the_curve_is_monotone_in_participants():
    """Common random numbers: the same studies' first n participants at every size, so power rises
    with n. (Independent draws per size made the committed table fall from 46 % at 18 to 40 % at
    24.) A study's own detection can still flip as participants join: the curve is monotone, not
    each study."""
    big = P.set_contrasts(StudyEffects(), [(CONTRAST, -0.8)])
    result = power_analysis([4, 8, 12, 16], 40, big, rounds_per_block=20, seed=4, search=False)
    for test in (P.OMNIBUS_TEST, CONTRAST):
        powers = result.table[P._column(test)].to_numpy()
        assert (np.diff(powers) >= 0).all(), (test, powers)
        assert powers[-1] - powers[0] > 0.35, (test, powers)


def test_the_curve_fit_recovers_a_known_scale():
    """Binomial points drawn from the large-sample curve itself: the fitted scale is the truth's
    (to 3 %), and no detections at all give a scale of 0 (no size reaches the target)."""
    rng = np.random.default_rng(0)
    for test, truth in ((CONTRAST, 0.45), (P.OMNIBUS_TEST, 0.3)):
        g = P._size_g(test)
        sizes = (10, 20, 40)
        power = P._power_of(test, 0.05, truth * np.array([g(n) for n in sizes]))
        points = [(n, rng.binomial(4000, p), 4000) for n, p in zip(sizes, power, strict=True)]
        curve = P.Curve.fit(test, 0.05, g, points)
        assert curve.scale == pytest.approx(truth, rel=0.03), test
        assert curve.power([20]) == pytest.approx(power[1], abs=0.02)
    none = P.Curve.fit(CONTRAST, 0.05, P._size_g(CONTRAST), [(10, 0, 50), (20, 0, 50)])
    assert none.scale < 1e-3 and none.g_needed(0.8, 0.0) == math.inf


@pytest.fixture(scope="module")
def searched():
    """A cheap design (20 rounds per block, a large Pos-TE effect) searched for both tests."""
    big = P.set_contrasts(StudyEffects(), [(CONTRAST, -0.8)])
    return big, power_analysis((), 30, big, rounds_per_block=20, seed=7, detect_at=8)


def test_the_smallest_n_agrees_with_independent_simulations(searched):
    """Fresh studies (another seed) at the answer and a third below it: power at the answer is
    the target within both simulations' Monte-Carlo error, and below it lower; the answer lies in
    its interval. (Fails when the search answers another power, e.g. the curve's 50 % point.)"""
    big, result = searched
    for needed in result.sizes_needed:
        n = needed.participants
        assert needed.low <= n <= needed.high
        with P.Simulator(60, 20, seed=99) as fresh:
            at, below = fresh.evaluate(n, big), fresh.evaluate(max(2, round(n * 0.6)), big)
        t = needed.test
        # both simulations' Monte-Carlo errors, and n's rounding up (a few % above the target)
        spread = math.hypot(at.mcse(t, 0.05), needed.checked_mcse, 0.03)
        assert abs(at.power(t, 0.05) - 0.8) < 3 * spread, needed
        assert below.power(t, 0.05) < at.power(t, 0.05)


def test_the_detectable_effect_agrees_with_an_independent_simulation(searched):
    big, result = searched
    for found in result.effects_detected:
        assert found.low <= found.value <= found.high
        omnibus = found.test == P.OMNIBUS_TEST
        design = (P.scale_effects(big, found.value) if omnibus
                  else P.set_contrasts(big, [(found.test, found.value)]))  # fmt: skip
        with P.Simulator(60, 20, seed=98) as fresh:
            point = fresh.evaluate(8, design)
        power = point.power(found.test, 0.05)
        # both simulations' Monte-Carlo errors: the search's 30 studies, the fresh 60
        spread = math.hypot(point.mcse(found.test, 0.05), found.checked_mcse)
        assert abs(power - 0.8) < 3 * spread, found
        if not omnibus:
            assert found.odds_ratio == pytest.approx(math.exp(found.value))
    assert "Caveat" not in result.summary()  # no caveat was given


def test_the_plot_finds_every_effect_the_search_simulated(searched):
    """The curve's right panel draws the points along each search line; they are found by value
    (to 1e-9), not by an exact key, which set_contrasts' least squares would miss."""
    big, result = searched
    for found in result.effects_detected:
        along = [p for p in result.points
                 if p.participants == 8 and P._on_line(p.effects, big, found.test)]  # fmt: skip
        assert any(p.effects == big for p in along), found.test  # where the search starts
        # and where it ended (log-odds of the shown contrast: the omnibus searches a factor)
        shown = P.largest_contrast(big) if found.test == P.OMNIBUS_TEST else found.test
        unit = P.contrast_value(big, shown) if found.test == P.OMNIBUS_TEST else 1.0
        ended = [P.contrast_value(p.effects, shown) / unit for p in along]
        assert min(abs(x - found.checked_value) for x in ended) < 1e-9, (found, ended)
    other = P.set_contrasts(big, [("competition: neg_te - pos_te", 0.5)])
    assert not P._on_line(other, big, CONTRAST) and not P._on_line(other, big, P.OMNIBUS_TEST)


def test_workers_give_the_same_answers_as_one_process():
    big = P.set_contrasts(StudyEffects(), [(CONTRAST, -0.8)])
    kwargs = dict(rounds_per_block=12, seed=2, detect_at=6, tests=[CONTRAST], max_participants=30)
    one = power_analysis((4,), 6, big, jobs=1, **kwargs)
    two = power_analysis((4,), 6, big, jobs=2, **kwargs)
    assert one.sizes_needed == two.sizes_needed and one.effects_detected == two.effects_detected
    pd.testing.assert_frame_equal(one.table, two.table)


def test_the_papers_claim_is_judged_by_the_power_at_24():
    """The verdict follows the simulated power at 24 (6 studies: a cheap check of the logic)."""
    result = power_analysis((), 6, tests=[CONTRAST], caveat=P.paper_caveat(), max_participants=40)
    verdict = result.paper_verdict()
    power = result.at_detect.power(CONTRAST, 0.05)
    assert ("not reproduced" in verdict) == (power < 0.8)
    assert f"{100 * power:.0f} % at 24" in verdict
    stated = replace(result, source=result.source + "; stated: collaboration: x = log-odds -0.5")
    assert stated.paper_verdict() is None  # not the paper's table any more
    assert stated.source_short == "the paper's table, effects stated"
    assert "observed power at the study's own z is 62 %" in result.summary()
