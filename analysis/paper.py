"""The paper's own numbers for a design it reports, to show beside a study's: the human-robot
experiment (two robot policies, Pos-TE and Neg-TE; tab:human-robot-glmm and the GLMM's tests in
the text of § Human-Robot Experiment).

A study is of that design when its rounds have exactly the opponents Neg-TE and Pos-TE, both
conditions, and it is fitted with the paper's model (``DEFAULT_FORMULA``): then its contrasts and
tests are the same quantities as the paper's and the report puts them side by side. The paper
gives its numbers rounded (two decimals, p to two or three), kept here as it prints them;
differences below that rounding are no difference."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from analysis.formula import DEFAULT_FORMULA

#: The two robot policies of the paper's in-person study, in R's order.
ROBOT_OPPONENTS = ("neg_te", "pos_te")


@dataclass(frozen=True)
class PaperDesign:
    """A design the paper reports, with its numbers as printed."""

    name: str
    label: str  # the LaTeX label of its contrast table
    figure: str  # the label of its success figure
    survey_figure: str
    participants: int
    trials_per_block: int
    #: (condition, contrast as emmeans names it) -> estimate, z, p, odds ratio, as printed
    contrasts: dict[tuple[str, str], dict[str, str]]
    #: model term -> Wald chi-square and p, as printed (the text's "χ² = 3.293, p = 0.07")
    tests: dict[str, dict[str, str]]


HUMAN_ROBOT = PaperDesign(
    name="the paper's human-robot experiment",
    label="tab:human-robot-glmm",
    figure="fig:cc_human_robot_exp",
    survey_figure="fig:survey_human-robot",
    participants=21,
    trials_per_block=80,
    contrasts={
        ("collaboration", "neg_te - pos_te"): {
            "estimate": "-0.21",
            "z": "-1.90",
            "p": "0.057",
            "odds_ratio": "0.81",
        },
        ("competition", "neg_te - pos_te"): {
            "estimate": "-0.07",
            "z": "-0.66",
            "p": "0.51",
            "odds_ratio": "0.93",
        },
    },
    tests={
        "opponent": {"chisq": "3.293", "p": "0.07"},
        "block_order": {"chisq": "1.827", "p": "0.176"},
    },
)


def opponents_in(frame: pd.DataFrame) -> tuple[str, ...]:
    """The opponent levels a frame's rows hold, in the categories' (R's) order."""
    column = frame["opponent"]
    present = set(column.astype(str))
    levels = column.cat.categories if hasattr(column, "cat") else sorted(present)
    return tuple(str(level) for level in levels if str(level) in present)


def is_two_opponent(frame: pd.DataFrame) -> bool:
    """The design of the paper's in-person study: two opponents (whichever), not three."""
    return len(opponents_in(frame)) == 2


def paper_design(analysis) -> PaperDesign | None:
    """The paper's design these data are of, if any: Neg-TE and Pos-TE only, both conditions,
    fitted with the paper's model."""
    rounds = analysis.rounds
    if opponents_in(rounds) != ROBOT_OPPONENTS or rounds["condition"].nunique() != 2:
        return None
    if analysis.results is None or " ".join(analysis.formula.split()) != DEFAULT_FORMULA:
        return None
    return HUMAN_ROBOT


def paper_contrasts(analysis, design: PaperDesign) -> pd.DataFrame:
    """Each of the paper's contrasts beside ours: estimate, z, p (Tukey) and odds ratio, ours
    at full precision, the paper's as printed, and the difference of the estimates."""
    ours = analysis.contrasts.set_index(["condition", "contrast"])
    rows = []
    for (condition, contrast), printed in design.contrasts.items():
        row = ours.loc[(condition, contrast)]
        theirs = {k: float(v) for k, v in printed.items()}
        rows.append(
            {
                "condition": condition,
                "contrast": contrast,
                "estimate": float(row["estimate"]),
                "paper_estimate": theirs["estimate"],
                "se": float(row["se"]),
                "paper_se": abs(theirs["estimate"] / theirs["z"]),
                "z": float(row["z"]),
                "paper_z": theirs["z"],
                "p_tukey": float(row["p_tukey"]),
                "paper_p": theirs["p"],
                "odds_ratio": float(row["odds_ratio"]),
                "paper_odds_ratio": theirs["odds_ratio"],
                "estimate_difference": float(row["estimate"]) - theirs["estimate"],
            }
        )
    return pd.DataFrame(rows)


def paper_tests(analysis, design: PaperDesign) -> pd.DataFrame:
    """The paper's χ² tests of the model's terms beside our Type II Wald tests."""
    wald = analysis.wald.set_index("term")
    rows = [
        {
            "term": term,
            "chisq": float(wald.loc[term, "chisq"]),
            "df": int(wald.loc[term, "df"]),
            "p": float(wald.loc[term, "p"]),
            "paper_chisq": theirs["chisq"],
            "paper_p": theirs["p"],
        }
        for term, theirs in (
            (t, {k: float(v) for k, v in x.items()}) for t, x in design.tests.items()
        )
        if term in wald.index
    ]
    return pd.DataFrame(rows)


def paper_json(analysis) -> dict | None:
    """The paper's numbers beside ours, as the analysis JSON holds them (None: not its design)."""
    design = paper_design(analysis)
    if design is None:
        return None
    return {
        "design": design.name,
        "label": design.label,
        "participants": design.participants,
        "trials_per_block": design.trials_per_block,
        "contrasts": paper_contrasts(analysis, design).to_dict(orient="records"),
        "tests": paper_tests(analysis, design).to_dict(orient="records"),
    }
