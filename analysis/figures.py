"""The paper's figures from the data: success by opponent within condition (`fig:cc_us`), the
survey answers per item and opponent (`fig:survey`), and success over the rounds of a block."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # reports are written on servers and in CI, never to a screen

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from scipy import stats

from analysis.data import CONDITIONS, OPPONENTS

OPPONENT_LABELS = {"neg_te": "Neg-TE", "non_te": "Non-TE", "pos_te": "Pos-TE"}
ITEM_LABELS = {
    "intent_clarity": "Intent clarity",
    "predictability": "Predictability",
    "strategy_understanding": "Strategy understanding",
    "enjoyment": "Enjoyment",
    "humanness": "Perceived humanness",
}
#: One colour per opponent in every figure.
OPPONENT_COLOURS = {"neg_te": "tab:red", "non_te": "tab:grey", "pos_te": "tab:blue"}


def item_label(item: str) -> str:
    """The paper's name of a default item; an experimenter's own key, made readable."""
    return ITEM_LABELS.get(item, item.replace("_", " ").capitalize())


def _mean_ci(values: np.ndarray) -> tuple[float, float, float]:
    """Mean with a 95 % t interval across participants (NaN interval for one participant)."""
    mean = float(np.mean(values))
    if len(values) < 2:
        return mean, float("nan"), float("nan")
    half = stats.t.ppf(0.975, len(values) - 1) * stats.sem(values)
    return mean, mean - half, mean + half


def success_rates(rounds: pd.DataFrame) -> pd.DataFrame:
    """Each participant's success rate per opponent and condition, summarised across participants
    (the participant is the unit, as in the paper's figure)."""
    per_participant = (
        rounds.groupby(["condition", "opponent", "participant_id"], observed=True)["success"]
        .mean()
        .reset_index()
    )
    rows = []
    for (condition, opponent), group in per_participant.groupby(
        ["condition", "opponent"], observed=True
    ):
        mean, low, high = _mean_ci(group["success"].to_numpy(float))
        rows.append((condition, opponent, len(group), mean, low, high))
    return pd.DataFrame(
        rows,
        columns=["condition", "opponent", "n_participants", "success_rate", "ci_low", "ci_high"],
    )


def survey_means(surveys: pd.DataFrame) -> pd.DataFrame:
    """Mean response per item and opponent with 95 % t intervals."""
    rows = []
    for (item, opponent), group in surveys.groupby(["item", "opponent"], observed=True):
        mean, low, high = _mean_ci(group["response"].to_numpy(float))
        rows.append((item, opponent, len(group), mean, low, high))
    return pd.DataFrame(rows, columns=["item", "opponent", "n", "mean", "ci_low", "ci_high"])


def success_figure(rates: pd.DataFrame) -> plt.Figure:
    """`fig:cc_us`: dots are mean success rates, bars their 95 % confidence intervals."""
    figure, axes = plt.subplots(1, len(CONDITIONS), figsize=(8, 3.6), sharey=True)
    for axis, condition in zip(axes, CONDITIONS, strict=True):
        part = rates[rates["condition"] == condition].set_index("opponent")
        present = [o for o in OPPONENTS if o in part.index]
        x = np.arange(len(present))
        mean = part.loc[present, "success_rate"].to_numpy()
        error = np.abs(part.loc[present, ["ci_low", "ci_high"]].to_numpy().T - mean)
        axis.errorbar(x, mean, yerr=error, fmt="o", capsize=5, color="tab:blue")
        axis.set_xticks(x, [OPPONENT_LABELS[o] for o in present])
        axis.set_title(condition.capitalize())
        axis.set_xlabel("Opponent")
        axis.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("Participant success rate")
    figure.tight_layout()
    return figure


def survey_figure(surveys: pd.DataFrame) -> plt.Figure:
    """`fig:survey`: every answer per item and opponent as a box, with its mean marked; items in
    the survey frame's order (the default items first)."""
    items = [str(item) for item in surveys["item"].cat.categories]
    figure, axes = plt.subplots(len(items), 1, figsize=(7, 1.4 * len(items) + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    for axis, item in zip(axes, items, strict=True):
        answers = surveys[surveys["item"] == item]
        present = [o for o in OPPONENTS if (answers["opponent"] == o).any()]
        data = [answers.loc[answers["opponent"] == o, "response"].to_numpy() for o in present]
        axis.boxplot(data, orientation="horizontal", widths=0.6, showmeans=True, meanline=True)
        axis.set_yticks(np.arange(1, len(present) + 1), [OPPONENT_LABELS[o] for o in present])
        axis.set_title(item_label(item), fontsize=10, loc="left")
        axis.set_xlim(0.5, 5.5)
    axes[-1].set_xlabel("Response (1 = strongly disagree, 5 = strongly agree); dashed line = mean")
    figure.tight_layout()
    return figure


def success_over_rounds(rounds: pd.DataFrame, bins: int = 10) -> pd.DataFrame:
    """Success rate per stretch of rounds within a block (``bins`` equal stretches), per opponent
    and condition: each participant's rate in the stretch, then the mean across participants with
    a 95 % t interval (as `fig:cc_us`)."""
    first, last = int(rounds["round_index"].min()), int(rounds["round_index"].max())
    width = max(1, -(-(last - first + 1) // bins))
    stretch = (rounds["round_index"].to_numpy() - first) // width
    per_participant = (
        rounds.assign(stretch=stretch)
        .groupby(["condition", "opponent", "stretch", "participant_id"], observed=True)["success"]
        .mean()
    )
    grouped = per_participant.groupby(["condition", "opponent", "stretch"], observed=True)
    table = grouped.agg(["mean", "std", "count"]).reset_index()
    half = stats.t.ppf(0.975, np.maximum(table["count"] - 1, 1)) * table["std"]
    half = half / np.sqrt(table["count"])
    table["ci_low"] = table["mean"] - half.where(table["count"] > 1)
    table["ci_high"] = table["mean"] + half.where(table["count"] > 1)
    table["first_round"] = first + table["stretch"] * width
    table["last_round"] = np.minimum(table["first_round"] + width - 1, last)
    return table.rename(columns={"mean": "success_rate", "count": "n_participants"}).drop(
        columns=["std", "stretch"]
    )


def success_over_rounds_figure(table: pd.DataFrame) -> plt.Figure:
    """Success over the rounds of a block, per condition: a line per opponent, bands 95 % CIs.
    Learning (or fatigue) within a block shows here; the GLMM assumes none beyond block order."""
    figure, axes = plt.subplots(1, len(CONDITIONS), figsize=(8, 3.4), sharey=True)
    for axis, condition in zip(axes, CONDITIONS, strict=True):
        part = table[table["condition"] == condition]
        for opponent in OPPONENTS:
            line = part[part["opponent"] == opponent]
            if line.empty:
                continue
            middle = (line["first_round"] + line["last_round"]) / 2
            colour = OPPONENT_COLOURS[opponent]
            label = OPPONENT_LABELS[opponent]
            axis.plot(middle, line["success_rate"], "o-", markersize=3, color=colour, label=label)
            axis.fill_between(middle, line["ci_low"], line["ci_high"], color=colour, alpha=0.12)
        axis.set_title(condition.capitalize())
        axis.set_xlabel("Round within block")
        axis.grid(alpha=0.3)
    axes[0].set_ylabel("Participant success rate")
    axes[-1].legend(fontsize=8)
    figure.tight_layout()
    return figure
