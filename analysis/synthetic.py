"""Seeded synthetic studies in the export format of SPEC §4.

They stand in for real exports wherever the analysis needs data with known structure: the R parity
fixtures, the benchmark and (later) power analysis all draw from this one generator, so R and Python
always see the same rows.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from analysis.data import CONDITIONS, OPPONENTS, SURVEY_ITEMS

# Every (participant objective, opponent objective) pair once per 4 rounds (SPEC §3).
_OBJECTIVE_PAIRS = (("pass", "pass"), ("pass", "meet"), ("meet", "pass"), ("meet", "meet"))
# Counterbalancing: the six block orders, used in turn as participants arrive.
_BLOCK_ORDERS = tuple(itertools.permutations(OPPONENTS))


@dataclass(frozen=True)
class StudyEffects:
    """True log-odds of a participant's success; defaults are near the paper's human study."""

    intercept: float = 0.9
    opponent: dict[str, float] = field(
        default_factory=lambda: {"neg_te": 0.0, "non_te": 0.14, "pos_te": 0.22}
    )
    competition: float = -1.0
    competition_by_opponent: dict[str, float] = field(
        default_factory=lambda: {"neg_te": 0.0, "non_te": -0.15, "pos_te": -0.08}
    )
    block_order: float = 0.03
    participant_sd: float = 0.35


NULL_EFFECTS = StudyEffects(
    opponent={name: 0.0 for name in OPPONENTS},
    competition_by_opponent={name: 0.0 for name in OPPONENTS},
    block_order=0.0,
)


def synthetic_rounds(
    n_participants: int,
    rounds_per_block: int,
    effects: StudyEffects = StudyEffects(),
    seed: int = 0,
) -> pd.DataFrame:
    """One row per round, columns as the server exports them (SPEC §4)."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(n_participants):
        participant_id = f"P{p + 1:03d}"
        intercept = effects.intercept + rng.normal(0.0, effects.participant_sd)
        for block, opponent in enumerate(_BLOCK_ORDERS[p % len(_BLOCK_ORDERS)], start=1):
            for round_index in range(rounds_per_block):
                if round_index % 4 == 0:
                    pairs = rng.permutation(len(_OBJECTIVE_PAIRS))
                own, other = _OBJECTIVE_PAIRS[pairs[round_index % 4]]
                condition = CONDITIONS[0] if own == other else CONDITIONS[1]
                eta = intercept + effects.opponent[opponent] + effects.block_order * block
                if condition == "competition":
                    eta += effects.competition + effects.competition_by_opponent[opponent]
                success = int(rng.random() < 1.0 / (1.0 + np.exp(-eta)))
                rows.append(
                    (participant_id, opponent, condition, block, round_index + 1, own, success)
                )
    return pd.DataFrame(
        rows,
        columns=[
            "participant_id",
            "opponent",
            "condition",
            "block_order",
            "round_index",
            "own_objective",
            "success",
        ],
    )


def synthetic_surveys(rounds: pd.DataFrame, seed: int = 0, leaning_sd: float = 0.8) -> pd.DataFrame:
    """Likert answers (1..5) for each participant, opponent and item, in the long survey format.

    Each participant leans up or down on every answer (sd ``leaning_sd`` on the latent scale), as
    people do: that between-participant variance is what a within-subject test removes.
    """
    rng = np.random.default_rng(seed)
    shift = {"neg_te": -0.2, "non_te": 0.0, "pos_te": 0.3}
    blocks = rounds[["participant_id", "opponent", "block_order"]].drop_duplicates()
    leaning = {p: rng.normal(0.0, leaning_sd) for p in blocks["participant_id"].unique()}
    rows = []
    for participant_id, opponent, block_order in blocks.itertuples(index=False):
        for item in SURVEY_ITEMS:
            latent = 3.0 + leaning[participant_id] + shift[opponent] + rng.normal(0.0, 1.0)
            response = int(np.clip(np.rint(latent), 1, 5))
            rows.append((participant_id, opponent, int(block_order), item, response))
    return pd.DataFrame(
        rows, columns=["participant_id", "opponent", "block_order", "item", "response"]
    )
