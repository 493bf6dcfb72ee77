"""Write the parity datasets the R reference scripts and the tests read (tests/analysis/fixtures/).

Run from the repository root: ``python -m analysis.reference.make_datasets``. Seeded, so rerunning
it reproduces the committed files byte for byte.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pandas as pd

from analysis.synthetic import NULL_EFFECTS, StudyEffects, synthetic_rounds, synthetic_surveys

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


if __name__ == "__main__":
    write_datasets()
