"""Figure data: participants are the unit, intervals are t intervals across them."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from analysis.figures import success_figure, success_rates, survey_figure, survey_means
from tests.analysis.reference import python_analysis


def test_success_rates_average_participants_not_rounds():
    rounds = python_analysis("small").rounds
    table = success_rates(rounds).set_index(["condition", "opponent"])
    part = rounds[(rounds["condition"] == "competition") & (rounds["opponent"] == "pos_te")]
    per_participant = part.groupby("participant_id")["success"].mean().to_numpy()
    row = table.loc[("competition", "pos_te")]
    assert row["success_rate"] == pytest.approx(per_participant.mean())
    half = stats.t.ppf(0.975, len(per_participant) - 1) * stats.sem(per_participant)
    assert row["ci_high"] - row["success_rate"] == pytest.approx(half)
    assert len(table) == 6 and (table["n_participants"] == 12).all()


def test_figures_draw_one_panel_per_condition_and_item():
    analysis = python_analysis("small")
    figure = success_figure(success_rates(analysis.rounds))
    assert [axis.get_title() for axis in figure.axes] == ["Collaboration", "Competition"]
    figure = survey_figure(analysis.surveys)
    assert len(figure.axes) == 5
    means = survey_means(analysis.surveys)
    assert np.all((means["mean"] >= 1) & (means["mean"] <= 5))
