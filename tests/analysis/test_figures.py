"""Figure data and figures: intervals that stay in their quantity's range, the model's marginal
means in fig:cc_us, the survey as diverging stacked bars."""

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
    survey_summary,
    wilson_interval,
)
from tests.analysis.reference import python_analysis


def test_wilson_interval_is_where_the_score_test_reaches_its_critical_value():
    """Wilson's ends p0 solve |x/n - p0| = z sqrt(p0 (1 - p0) / n): they stay in [0, 1] for 0
    or n successes out of a handful, where the Wald interval leaves it."""
    z = stats.norm.ppf(0.975)
    successes, trials = np.array([0, 1, 7, 5]), np.array([5, 3, 20, 5])
    low, high = wilson_interval(successes, trials)
    for end in (low, high):
        inside = (end > 0) & (end < 1)
        p0, n = end[inside], trials[inside]
        score = np.abs(successes[inside] / n - p0) / np.sqrt(p0 * (1 - p0) / n)
        np.testing.assert_allclose(score, z, rtol=1e-9)
    assert low[0] == 0 and high[3] == 1 and np.all((low >= 0) & (high <= 1) & (low < high))


def test_success_rates_pool_the_rounds_and_describe_the_participants():
    rounds = python_analysis("small").rounds
    table = success_rates(rounds).set_index(["condition", "opponent"])
    part = rounds[(rounds["condition"] == "competition") & (rounds["opponent"] == "pos_te")]
    row = table.loc[("competition", "pos_te")]
    assert row["success_rate"] == pytest.approx(part["success"].mean())
    assert (row["n_rounds"], row["successes"]) == (len(part), part["success"].sum())
    assert (row["ci_low"], row["ci_high"]) == pytest.approx(
        wilson_interval(part["success"].sum(), len(part))
    )
    per_participant = part.groupby("participant_id")["success"].mean()
    assert row["participant_mean"] == pytest.approx(per_participant.mean())
    assert row["participant_sd"] == pytest.approx(per_participant.std(ddof=1))
    assert len(table) == 6 and (table["n_participants"] == 12).all()


def test_survey_summary_gives_median_quartiles_and_a_mean_interval_inside_the_scale():
    surveys = python_analysis("small").surveys
    table = survey_summary(surveys).set_index(["item", "opponent"])
    answers = surveys.query("item == 'enjoyment' and opponent == 'neg_te'")["response"]
    row = table.loc[("enjoyment", "neg_te")]
    assert (row["q1"], row["median"], row["q3"]) == tuple(np.percentile(answers, [25, 50, 75]))
    assert row["mean"] == pytest.approx(answers.mean())
    # three participants who all answer 5 but one 4: the t interval would pass 5
    few = validate_surveys(
        pd.DataFrame(
            {"participant_id": ["a", "b", "c"], "opponent": "pos_te", "block_order": 1,
             "item": "enjoyment", "response": [5, 5, 4]}
        )
    )  # fmt: skip
    row = survey_summary(few).iloc[0]
    assert row["mean"] + stats.t.ppf(0.975, 2) * stats.sem([5, 5, 4]) > 5
    assert row["ci_high"] == 5 and 1 <= row["ci_low"] < row["mean"]


def test_fig_cc_us_draws_the_models_marginal_means_with_their_intervals():
    analysis = python_analysis("small")
    means = analysis.marginal_means
    figure = success_figure(means, analysis.rounds)
    assert [axis.get_title() for axis in figure.axes] == ["Collaboration", "Competition"]
    for axis, condition in zip(figure.axes, ("collaboration", "competition"), strict=True):
        assert axis.get_ylim() == (0, 1)
        drawn = [line.get_ydata()[0] for line in axis.get_lines() if line.get_marker() == "o"]
        expected = means[means["condition"] == condition].sort_values("opponent")["prob"]
        assert drawn == pytest.approx(expected.to_list())
        # every participant's own rate behind them
        assert sum(len(c.get_offsets()) for c in axis.collections if c.get_offsets().ndim) >= 36


def test_survey_figure_stacks_each_opponents_answers_to_100_percent_around_neutral():
    surveys = python_analysis("small").surveys
    figure = survey_figure(surveys)
    assert len(figure.axes) == 5
    axis = figure.axes[0]
    bars = axis.patches
    assert len(bars) == 5 * 3  # five answers, three opponents
    widths = np.array([b.get_width() for b in bars]).reshape(5, 3)
    np.testing.assert_allclose(widths.sum(axis=0), 100)
    neutral = np.array([b.get_x() + b.get_width() / 2 for b in bars]).reshape(5, 3)[2]
    np.testing.assert_allclose(neutral, 0, atol=1e-9)  # the neutral answer straddles 0
    assert axis.get_xlim() == (-100, 100)


def test_success_over_rounds_pools_each_stretch():
    rounds = python_analysis("dropouts").rounds  # 60 rounds a block: stretches of 6 rounds
    table = success_over_rounds(rounds)
    row = table[(table["condition"] == "collaboration") & (table["opponent"] == "pos_te")].iloc[-1]
    assert (row["first_round"], row["last_round"]) == (55, 60)
    part = rounds[
        (rounds["condition"] == "collaboration")
        & (rounds["opponent"] == "pos_te")
        & rounds["round_index"].between(55, 60)
    ]
    assert row["n_participants"] == part["participant_id"].nunique()
    assert row["success_rate"] == pytest.approx(part["success"].mean())
    assert (row["ci_low"], row["ci_high"]) == pytest.approx(
        wilson_interval(part["success"].sum(), len(part))
    )
    assert len(table) == 2 * 3 * 10
    figure = success_over_rounds_figure(table)
    assert [len(axis.get_lines()) for axis in figure.axes] == [3, 3]
    assert all(axis.get_ylim() == (0, 1) for axis in figure.axes)


def test_survey_figure_shows_an_experimenters_own_item_after_the_default_ones():
    surveys = python_analysis("small").surveys
    extra = surveys[surveys["item"] == "enjoyment"].assign(item="felt_rushed")
    frame = validate_surveys(pd.concat([extra, surveys]))  # the new item comes first in the file
    titles = [axis.get_title(loc="left") for axis in survey_figure(frame).axes]
    assert titles == [*ITEM_LABELS.values(), "Felt rushed"]
