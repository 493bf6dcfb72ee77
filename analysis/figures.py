"""The paper's figures from the data: success by opponent within condition (`fig:cc_us`, the
model's marginal means), the survey answers per item and opponent (`fig:survey`, diverging
stacked bars), and success over the rounds of a block; and the descriptive tables behind them.

Every interval stays in its quantity's range: proportions get Wilson intervals or the model's
logit-scale interval back-transformed, Likert means a t interval limited to the scale, and every
axis is fixed to the range (0 to 1, or the whole scale), so small samples cannot stretch them."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # reports are written on servers and in CI, never to a screen

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from scipy import stats

from analysis.data import ADAPTIVE, CONDITIONS, HUMAN, OPPONENTS

OPPONENT_LABELS = {
    "neg_te": "Neg-TE",
    "non_te": "Non-TE",
    "pos_te": "Pos-TE",
    HUMAN: "Human",
    ADAPTIVE: "Adaptive",
}
ITEM_LABELS = {
    "intent_clarity": "Intent clarity",
    "predictability": "Predictability",
    "strategy_understanding": "Strategy understanding",
    "enjoyment": "Enjoyment",
    "humanness": "Perceived humanness",
}
#: One colour per opponent in every figure.
OPPONENT_COLOURS = {
    "neg_te": "tab:red",
    "non_te": "tab:grey",
    "pos_te": "tab:blue",
    HUMAN: "tab:green",
    ADAPTIVE: "tab:purple",
}
#: Every opponent level a figure may show, in R's order.
_LEVELS = (ADAPTIVE, HUMAN, *OPPONENTS)
#: The survey's scale.
SCALE = (1, 5)
_LIKERT = {1: "Strongly disagree", 2: "Disagree", 3: "Neutral", 4: "Agree", 5: "Strongly agree"}
LEVEL = 0.95


def item_label(item: str) -> str:
    """The paper's name of a default item; an experimenter's own key, made readable."""
    return ITEM_LABELS.get(item, item.replace("_", " ").capitalize())


def wilson_interval(successes, trials, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """Wilson's score interval of a proportion: inside [0, 1] however few the trials."""
    successes, trials = np.asarray(successes, float), np.asarray(trials, float)
    z = stats.norm.ppf(0.5 + level / 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = successes / trials
        centre = (p + z**2 / (2 * trials)) / (1 + z**2 / trials)
        half = z * np.sqrt(p * (1 - p) / trials + z**2 / (4 * trials**2)) / (1 + z**2 / trials)
    return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)


def success_rates(rounds: pd.DataFrame) -> pd.DataFrame:
    """Success per opponent and condition: the rounds pooled (rate and Wilson interval) and the
    participants' own rates (mean and SD: the participant is the unit of the paper's figure)."""
    rows = []
    for (condition, opponent), group in rounds.groupby(["condition", "opponent"], observed=True):
        rates = group.groupby("participant_id", observed=True)["success"].mean()
        successes, trials = int(group["success"].sum()), len(group)
        low, high = wilson_interval(successes, trials)
        rows.append(
            (
                condition,
                opponent,
                len(rates),
                trials,
                successes,
                successes / trials,
                float(low),
                float(high),
                rates.mean(),
                rates.std(ddof=1) if len(rates) > 1 else np.nan,
            )
        )
    return pd.DataFrame(
        rows,
        columns=[
            "condition",
            "opponent",
            "n_participants",
            "n_rounds",
            "successes",
            "success_rate",
            "ci_low",
            "ci_high",
            "participant_mean",
            "participant_sd",
        ],
    )


def survey_summary(surveys: pd.DataFrame) -> pd.DataFrame:
    """Per item and opponent: n, median and quartiles (R's type 7), and the mean with a 95 % t
    interval limited to the scale."""
    rows = []
    for (item, opponent), group in surveys.groupby(["item", "opponent"], observed=True):
        answers = group["response"].to_numpy(float)
        q1, median, q3 = np.percentile(answers, [25, 50, 75])
        mean = float(answers.mean())
        if len(answers) > 1:
            half = stats.t.ppf(0.5 + LEVEL / 2, len(answers) - 1) * stats.sem(answers)
            low, high = max(mean - half, SCALE[0]), min(mean + half, SCALE[1])
        else:
            low = high = np.nan
        rows.append((item, opponent, len(answers), median, q1, q3, mean, low, high))
    return pd.DataFrame(
        rows,
        columns=["item", "opponent", "n", "median", "q1", "q3", "mean", "ci_low", "ci_high"],
    )


def _panel_axes(n: int, width: float = 8, height: float = 3.6):
    figure, axes = plt.subplots(1, n, figsize=(width, height), sharey=True, squeeze=False)
    return figure, axes[0]


def success_figure(table: pd.DataFrame, rounds: pd.DataFrame | None = None) -> plt.Figure:
    """`fig:cc_us`: a point and interval per opponent within each condition, from ``table``
    (the model's marginal means, ``prob``/``prob_low``/``prob_high``, or the descriptive rates,
    ``success_rate``/``ci_low``/``ci_high``), each participant's own rate behind it in grey."""
    model = "prob" in table.columns
    point, low, high = (
        ("prob", "prob_low", "prob_high") if model else ("success_rate", "ci_low", "ci_high")
    )
    conditions = [c for c in CONDITIONS if "condition" in table and (table["condition"] == c).any()]
    figure, axes = _panel_axes(max(len(conditions), 1))
    for axis, condition in zip(axes, conditions or [None], strict=True):
        part = table if condition is None else table[table["condition"] == condition]
        part = part.set_index("opponent")
        present = [o for o in _LEVELS if o in part.index]
        x = np.arange(len(present))
        if rounds is not None:
            here = rounds if condition is None else rounds[rounds["condition"] == condition]
            rates = here.groupby(["opponent", "participant_id"], observed=True)["success"].mean()
            jitter = np.random.default_rng(0)
            for i, opponent in enumerate(present):
                own = rates.loc[opponent].to_numpy() if opponent in rates.index else []
                # not clipped: a rate of 0 or 1 sits on the axis's edge
                axis.scatter(
                    i + jitter.uniform(-0.12, 0.12, len(own)),
                    own,
                    s=9,
                    color="0.7",
                    zorder=1,
                    clip_on=False,
                )
        mean = part.loc[present, point].to_numpy()
        error = np.abs(part.loc[present, [low, high]].to_numpy().T - mean)
        for i, opponent in enumerate(present):
            axis.errorbar(
                x[i],
                mean[i],
                yerr=error[:, i : i + 1],
                fmt="o",
                capsize=5,
                zorder=2,
                color=OPPONENT_COLOURS.get(opponent, "black"),
                markersize=7,
            )
        axis.set_xticks(x, [OPPONENT_LABELS.get(o, o) for o in present])
        axis.set_xlim(-0.5, len(present) - 0.5)
        axis.set_title("All rounds" if condition is None else condition.capitalize())
        axis.set_xlabel("Opponent")
        axis.set_ylim(0, 1)
        axis.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("P(success): model estimate" if model else "Success rate (rounds pooled)")
    figure.tight_layout()
    return figure


def survey_figure(surveys: pd.DataFrame) -> plt.Figure:
    """`fig:survey`: per item, a diverging stacked bar per opponent, the share of each answer
    from strongly disagree (left) to strongly agree (right), centred on the middle of the
    neutral answer; items in the survey frame's order (the default items first)."""
    items = [str(item) for item in surveys["item"].cat.categories]
    opponents = [o for o in _LEVELS if (surveys["opponent"] == o).any()]
    figure, axes = plt.subplots(
        len(items),
        1,
        figsize=(8, 0.45 * len(items) * len(opponents) + 1.4),
        sharex=True,
        squeeze=False,
    )
    colours = plt.get_cmap("RdBu")(np.linspace(0.1, 0.9, SCALE[1] - SCALE[0] + 1))
    answers = list(range(SCALE[0], SCALE[1] + 1))
    middle = answers[len(answers) // 2]
    colours[answers.index(middle)] = (0.8, 0.8, 0.8, 1.0)  # neutral: grey, seen on white
    for axis, item in zip(axes[:, 0], items, strict=True):
        part = surveys[surveys["item"] == item]
        counts = (
            part.groupby("opponent", observed=True)["response"]
            .value_counts()
            .unstack(fill_value=0)
            .reindex(index=opponents, columns=answers, fill_value=0)
        )
        shares = 100 * counts.to_numpy(float) / counts.to_numpy().sum(axis=1, keepdims=True)
        left = -(
            shares[:, : answers.index(middle)].sum(axis=1) + shares[:, answers.index(middle)] / 2
        )
        y = np.arange(len(opponents))[::-1]
        for j, answer in enumerate(answers):
            axis.barh(
                y,
                shares[:, j],
                left=left,
                color=colours[j],
                height=0.7,
                label=f"{answer} {_LIKERT[answer].lower()}" if answer in _LIKERT else answer,
            )
            left = left + shares[:, j]
        axis.set_yticks(
            y,
            [
                f"{OPPONENT_LABELS.get(o, o)} (n={n})"
                for o, n in zip(opponents, counts.sum(axis=1), strict=True)
            ],
        )
        axis.axvline(0, color="black", linewidth=0.8)
        axis.set_title(item_label(item), fontsize=10, loc="left")
        axis.set_xlim(-100, 100)
    axes[-1, 0].set_xticks(range(-100, 101, 25), [f"{abs(t)}%" for t in range(-100, 101, 25)])
    axes[-1, 0].set_xlabel("Share of answers: disagree to the left, agree to the right")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="upper center", ncol=len(answers), fontsize=8, frameon=False)
    figure.tight_layout(rect=(0, 0, 1, 1 - 0.3 / figure.get_figheight()))
    return figure


def success_over_rounds(rounds: pd.DataFrame, bins: int = 10) -> pd.DataFrame:
    """Success per stretch of rounds within a block (``bins`` equal stretches), per opponent and
    condition: the rounds of the stretch pooled, with a Wilson interval, and how many
    participants played it."""
    first, last = int(rounds["round_index"].min()), int(rounds["round_index"].max())
    width = max(1, -(-(last - first + 1) // bins))
    stretch = (rounds["round_index"].to_numpy() - first) // width
    grouped = rounds.assign(stretch=stretch).groupby(
        ["condition", "opponent", "stretch"], observed=True
    )
    table = grouped.agg(
        successes=("success", "sum"),
        n_rounds=("success", "size"),
        n_participants=("participant_id", "nunique"),
    ).reset_index()
    table["success_rate"] = table["successes"] / table["n_rounds"]
    table["ci_low"], table["ci_high"] = wilson_interval(table["successes"], table["n_rounds"])
    table["first_round"] = first + table["stretch"] * width
    table["last_round"] = np.minimum(table["first_round"] + width - 1, last)
    return table.drop(columns=["stretch"])


def success_over_rounds_figure(table: pd.DataFrame) -> plt.Figure:
    """Success over the rounds of a block, per condition: a line per opponent, bands its Wilson
    intervals. Learning (or fatigue) within a block shows here; the paper's GLMM assumes none
    beyond block order."""
    figure, axes = _panel_axes(len(CONDITIONS), height=3.4)
    for axis, condition in zip(axes, CONDITIONS, strict=True):
        part = table[table["condition"] == condition]
        for opponent in _LEVELS:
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
        axis.set_ylim(0, 1)
        axis.grid(alpha=0.3)
    axes[0].set_ylabel("Success rate (rounds pooled)")
    axes[-1].legend(fontsize=8)
    figure.tight_layout()
    return figure
