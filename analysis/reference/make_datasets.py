"""Write the parity datasets the R reference scripts and the tests read (tests/analysis/fixtures/),
and the models fitted to them (``models.json``: each case a dataset and a formula).

Run from the repository root: ``python -m analysis.reference.make_datasets``. Seeded, so rerunning
it reproduces the committed files byte for byte.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.formula import DEFAULT_FORMULA
from analysis.synthetic import (
    NULL_EFFECTS,
    StudyEffects,
    paired_rounds,
    robot_rounds,
    robot_surveys,
    synthetic_rounds,
    synthetic_surveys,
    with_opponent_slopes,
)

FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "analysis" / "fixtures"

# name: (participants, rounds per block, true effects, seed, with surveys)
DATASETS = {
    "small": (12, 30, replace(StudyEffects(), participant_sd=0.6), 11, True),
    "paper": (26, 100, StudyEffects(), 1, True),
    "large": (200, 100, StudyEffects(), 2, False),
    "null_effect": (26, 100, NULL_EFFECTS, 3, False),
    "high_variance": (26, 100, replace(StudyEffects(), participant_sd=1.5), 4, False),
    # No participant variance at all: the ML sd is 0, lme4's "boundary (singular) fit".
    "singular": (12, 30, replace(StudyEffects(), participant_sd=0.0), 12, False),
    # Few rounds and a large participant variance: the Laplace approximation is visibly off, so
    # nAGQ = 5 and nAGQ = 1 give different fits (by ~1e-2, a thousand times the tolerance).
    "agq": (40, 8, replace(StudyEffects(), participant_sd=3.0), 7, False),
    # Participants who left early (see DROPOUTS): unbalanced blocks, incomplete surveys.
    "dropouts": (26, 60, StudyEffects(), 13, True),
}

# Held-out datasets for the formulas beyond the paper's (not used while writing the code): each
# participant's opponent effects vary (SD 0.55, 0.45, 0.4 for the intercept and the two opponent
# contrasts; the intercept and Non-TE correlated -0.5), and a study of pairs of people (SPEC §7).
SLOPES_COVARIANCE = np.array(
    [[0.3025, -0.12375, 0.0], [-0.12375, 0.2025, 0.054], [0.0, 0.054, 0.16]]
)
EXTRA_DATASETS = {
    "slopes": lambda: with_opponent_slopes(
        synthetic_rounds(30, 60, seed=21), SLOPES_COVARIANCE, seed=21
    ),
    "block_factor": lambda: synthetic_rounds(
        30, 60, replace(StudyEffects(), block_order=0.2), seed=22
    ),
    "pairs": lambda: paired_rounds(40, 60, seed=23),
    # a raw export of pairs some of whose partners left mid-block (see with_fallbacks): the fallback
    # agent's rounds have a blank partner_id, which lme4 (na.omit) and the model leave out
    "pairs_fallback": lambda: with_fallbacks(paired_rounds(30, 40, seed=31), seed=31),
    # the paper's in-person study: 21 participants, 80 trials against each of two robot policies,
    # in the study server's rounds.csv columns (its survey: robot_surveys)
    "robot": lambda: robot_rounds(21, 80, seed=28),
}
#: The extra datasets fitted with the paper's model (cases of their own name, as DATASETS).
DEFAULT_MODEL_EXTRAS = ("robot",)
# case: (dataset, formula); every round dataset is also a case of its own name with the default.
SLOPES = "success ~ opponent * condition + block_order + (1 + opponent | participant_id)"
MODELS = {
    "slopes": ("slopes", SLOPES),
    # the maximal model on data whose slopes do not vary: a boundary (singular) fit
    "slopes_dropouts": ("dropouts", SLOPES),
    "uncorrelated": (
        "slopes",
        "success ~ opponent * condition + block_order + (1 + block_order || participant_id)",
    ),
    # || with a factor: lme4 makes (1 | p) + (0 + opponent | p), one correlated block
    "uncorrelated_factor": (
        "slopes",
        "success ~ opponent * condition + block_order + (1 + opponent || participant_id)",
    ),
    "block_factor": (
        "block_factor",
        "success ~ opponent * condition + factor(block_order) + (1 | participant_id)",
    ),
    "cell_means": (
        "paper",
        "success ~ 0 + opponent:condition + block_order + (1 | participant_id)",
    ),
    "crossed": (
        "pairs",
        "success ~ condition + block_order + (1 | participant_id) + (1 | partner_id)",
    ),
    "crossed_fallback": (
        "pairs_fallback",
        "success ~ condition + block_order + (1 | participant_id) + (1 | partner_id)",
    ),
    "crossed_objective": (
        "pairs",
        "success ~ condition * own_objective + factor(block_order) + (1 | participant_id) + "
        "(1 | partner_id)",
    ),
}


def with_fallbacks(rounds: pd.DataFrame, seed: int, pairs: int = 5) -> pd.DataFrame:
    """``pairs`` pairs (a random block each) whose second seat leaves after a random round: the
    leaver's later rounds are gone, the other's are played against the fallback agent (blank
    ``partner_id``, ``partner_kind`` ``agent_fallback``, success drawn anew at 0.55), as the
    study server exports them."""
    rng = np.random.default_rng(seed)
    rounds = rounds.copy()
    keep = np.ones(len(rounds), dtype=bool)
    blocks = rng.choice(sorted(rounds["block_order"].unique()), size=pairs)
    for block in blocks:
        here = rounds[(rounds["block_order"] == block) & rounds["partner_id"].notna()]
        stayer = rng.choice(sorted(here["participant_id"].unique()))
        leaver = here.loc[here["participant_id"] == stayer, "partner_id"].iloc[0]
        after = int(rng.integers(5, rounds["round_index"].max() - 5))
        late = (rounds["block_order"] == block) & (rounds["round_index"] > after)
        keep &= ~(late & (rounds["participant_id"] == leaver)).to_numpy()
        alone = (late & (rounds["participant_id"] == stayer)).to_numpy()
        rounds.loc[alone, "partner_id"] = np.nan
        rounds.loc[alone, "partner_kind"] = "agent_fallback"
        rounds.loc[alone, "success"] = (rng.random(alone.sum()) < 0.55).astype(int)
    return rounds[keep].reset_index(drop=True)


# dropouts: participant -> (the block they left in, rounds they played in it); 0 rounds means they
# left after the block before it. A block left midway gets no survey.
DROPOUTS = {"P004": (3, 20), "P009": (2, 35), "P017": (3, 0)}
# dropouts: (participant, block, item) answers left blank.
SKIPPED = {("P022", 2, "enjoyment")}

# A survey too small for ties: four participants whose Neg-TE - Non-TE differences are 1, -2, 3, 4
# (no ties, no zeros), so R's wilcox.test uses its exact distribution there.
TINY_SURVEYS = pd.DataFrame(
    [
        (participant, opponent, block, item, response)
        for item, offset in (("intent_clarity", 0), ("predictability", 1))
        for participant, answers in (
            ("A", (2, 1, 3)),
            ("B", (1, 3, 4)),
            ("C", (4, 1, 5)),
            ("D", (5, 1, 2)),
        )
        for block, (opponent, response) in enumerate(
            zip(("neg_te", "non_te", "pos_te"), answers, strict=True), start=1
        )
        if not (offset and participant == "D" and opponent == "pos_te")
    ],
    columns=["participant_id", "opponent", "block_order", "item", "response"],
)


def heldout_surveys() -> pd.DataFrame:
    """Answers kept away from the ordinal model (analysis/clmm.py) while it was written, and
    compared with R's clmm once it was: 40 participants leaning more (sd 1.2), nobody answering 1
    on predictability (its first threshold is "2|3"), and three answers left blank (empty cells,
    which the analysis reads as missing)."""
    surveys = synthetic_surveys(synthetic_rounds(40, 4, seed=21), seed=21, leaning_sd=1.2)
    low = (surveys["item"] == "predictability") & (surveys["response"] == 1)
    surveys.loc[low, "response"] = 2
    surveys["response"] = surveys["response"].astype("Int64")
    surveys.loc[[7, 301, 555], "response"] = pd.NA
    return surveys


def _drop_out(rounds: pd.DataFrame, surveys: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Cut the rounds and surveys of the participants in DROPOUTS and SKIPPED."""
    keep_rounds = pd.Series(True, index=rounds.index)
    keep_surveys = pd.Series(True, index=surveys.index)
    for participant, (block, played) in DROPOUTS.items():
        mine = rounds["participant_id"] == participant
        keep_rounds &= ~(
            mine
            & (
                (rounds["block_order"] > block)
                | ((rounds["block_order"] == block) & (rounds["round_index"] > played))
            )
        )
        keep_surveys &= ~(
            (surveys["participant_id"] == participant) & (surveys["block_order"] >= block)
        )
    for participant, block, item in SKIPPED:
        keep_surveys &= ~(
            (surveys["participant_id"] == participant)
            & (surveys["block_order"] == block)
            & (surveys["item"] == item)
        )
    return rounds[keep_rounds], surveys[keep_surveys]


def write_datasets(directory: Path = FIXTURES) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    # mtime=0 keeps the gzip bytes identical across runs.
    options = {"method": "gzip", "mtime": 0}
    for name, (participants, rounds, effects, seed, with_surveys) in DATASETS.items():
        frame = synthetic_rounds(participants, rounds, effects, seed)
        surveys = synthetic_surveys(frame, seed)
        if name == "dropouts":
            frame, surveys = _drop_out(frame, surveys)
        frame.to_csv(directory / f"{name}.csv.gz", index=False, compression=options)
        if with_surveys:
            surveys.to_csv(directory / f"{name}_surveys.csv.gz", index=False, compression=options)
        if name == "small":  # two opponents, as in the paper's human-robot study
            pair = surveys[surveys["opponent"] != "non_te"]
            pair.to_csv(directory / "pair_surveys.csv.gz", index=False, compression=options)
    TINY_SURVEYS.to_csv(directory / "tiny_surveys.csv.gz", index=False, compression=options)
    heldout_surveys().to_csv(directory / "heldout_surveys.csv.gz", index=False, compression=options)
    for name, make in EXTRA_DATASETS.items():
        frame = make()
        frame.to_csv(directory / f"{name}.csv.gz", index=False, compression=options)
        if name == "robot":
            robot_surveys(frame, seed=28).to_csv(
                directory / "robot_surveys.csv.gz", index=False, compression=options
            )
    cases = {name: {"dataset": name} for name in (*DATASETS, *DEFAULT_MODEL_EXTRAS)}
    cases |= {name: {"dataset": data, "formula": f} for name, (data, f) in MODELS.items()}
    manifest = {"default_formula": DEFAULT_FORMULA, "cases": cases}
    (directory / "models.json").write_text(json.dumps(manifest, indent=2) + "\n")


if __name__ == "__main__":
    write_datasets()
