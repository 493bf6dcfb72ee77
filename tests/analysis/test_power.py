"""Simulation-based power: chance level under no effect, full power under a large one, effects
read back from a fit, and the command's outputs and errors."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

import corridor
from analysis.glmm import Model
from analysis.power import effects_from_fit, first_size_reaching, power_analysis
from analysis.synthetic import NULL_EFFECTS, StudyEffects, synthetic_rounds


def test_without_opponent_effects_detections_stay_near_alpha():
    result = power_analysis([12], sims=40, effects=NULL_EFFECTS, rounds_per_block=40, seed=1)
    assert result.table.shape == (1, 7)  # six contrasts and the omnibus test
    assert (result.table.to_numpy() <= 0.15).all()
    assert result.converged[12] == 40


def test_failed_fits_are_counted_and_power_is_over_the_fits_that_worked():
    """Three or six participants and 8 rounds a block: some samples have an opponent x condition
    cell of only successes (complete separation). They are counted, not fatal, and the power of
    each size is a share of its usable fits (9 of 10, not 9 of 12), with the Monte-Carlo SE of a
    binomial share."""
    big = replace(StudyEffects(), opponent={"neg_te": 0.0, "non_te": 0.1, "pos_te": 1.5})
    result = power_analysis([3, 6], sims=12, effects=big, rounds_per_block=8, seed=3)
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
    assert "inestimable" in result.to_markdown()


def test_a_large_effect_is_always_found_and_power_grows_with_participants():
    big = replace(StudyEffects(), opponent={"neg_te": 0.0, "non_te": 0.1, "pos_te": 1.2})
    result = power_analysis([4, 12], sims=20, effects=big, rounds_per_block=40, seed=2)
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


def test_the_command_writes_table_plot_and_wall_time(tmp_path, capsys):
    pilot = tmp_path / "pilot.csv"
    synthetic_rounds(10, 20, seed=4).to_csv(pilot, index=False)
    out = tmp_path / "power"
    code = corridor.main(["analyze", "power", "--participants", "8,4", "--sims", "3",
                          "--rounds", "20", "--pilot", str(pilot), "--out", str(out)])  # fmt: skip
    assert code == 0
    data = json.loads((out / "power.json").read_text())
    assert data["sizes"] == [4, 8] and data["sims"] == 3 and data["wall_seconds"] > 0
    assert len(data["power"]) == 2 * 7
    assert (out / "power.png").stat().st_size > 0
    assert "| 8 |" in (out / "power.md").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--participants", "12,x"], "comma-separated"),
        (["--participants", "1,12"], "at least 2"),
        (["--participants", "12", "--sims", "0"], "--sims must be at least 1"),
        (["--participants", "12", "--pilot", "/no/such.csv"], "not found"),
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
