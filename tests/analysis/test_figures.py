"""Figure data: participants are the unit, intervals are t intervals across them."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis.data import validate_surveys
from analysis.figures import (
    ITEM_LABELS,
    success_figure,
    success_over_rounds,
    success_over_rounds_figure,
    success_rates,
    survey_figure,
    survey_means,
)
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


def test_success_over_rounds_averages_participants_within_each_stretch():
    rounds = python_analysis("dropouts").rounds  # 60 rounds a block: stretches of 6 rounds
    table = success_over_rounds(rounds)
    row = table[(table["condition"] == "collaboration") & (table["opponent"] == "pos_te")].iloc[-1]
    assert (row["first_round"], row["last_round"]) == (55, 60)
    part = rounds[
        (rounds["condition"] == "collaboration")
        & (rounds["opponent"] == "pos_te")
        & rounds["round_index"].between(55, 60)
    ]
    per_participant = part.groupby("participant_id")["success"].mean()
    assert row["n_participants"] == len(per_participant)
    assert row["success_rate"] == pytest.approx(per_participant.mean())
    assert len(table) == 2 * 3 * 10
    figure = success_over_rounds_figure(table)
    assert [len(axis.get_lines()) for axis in figure.axes] == [3, 3]


def test_survey_figure_shows_an_experimenters_own_item_after_the_default_ones():
    surveys = python_analysis("small").surveys
    extra = surveys[surveys["item"] == "enjoyment"].assign(item="felt_rushed")
    frame = validate_surveys(pd.concat([extra, surveys]))  # the new item comes first in the file
    titles = [axis.get_title(loc="left") for axis in survey_figure(frame).axes]
    assert titles == [*ITEM_LABELS.values(), "Felt rushed"]
