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


def nested_rounds(
    n_participants: int,
    rounds_per_block: int,
    effects: StudyEffects = StudyEffects(),
    seed: int | tuple[int, ...] = 0,
) -> pd.DataFrame:
    """The first ``n_participants`` of an endless seeded study, with ``synthetic_rounds``' design
    and columns: the power analysis's common random numbers.

    Participants come in groups of six (one per block order), each group drawn from its own stream
    (``seed`` then the group's index), and every random number is drawn whatever the effects: each
    participant's standard-normal intercept deviate (times ``participant_sd``), the order of the
    objective pairs, and one uniform per round (a success when below the round's probability). So
    a study of 24 is the first 24 participants of the study of 30, and raising an effect only turns
    failures into successes. Vectorised: about 2 ms for 24 participants of 300 rounds, where
    ``synthetic_rounds`` takes 70 ms (its stream is kept as it is: the R fixtures come from it).
    """
    seed = tuple(np.atleast_1d(seed).tolist())
    groups = -(-n_participants // len(_BLOCK_ORDERS))
    fours = -(-rounds_per_block // 4)
    deviates, orders, uniforms = [], [], []
    for group in range(groups):
        rng = np.random.default_rng([*seed, group])
        deviates.append(rng.standard_normal(len(_BLOCK_ORDERS)))
        keys = rng.random((len(_BLOCK_ORDERS), len(OPPONENTS), fours, 4))
        orders.append(np.argsort(keys, axis=-1).reshape(len(_BLOCK_ORDERS), len(OPPONENTS), -1))
        uniforms.append(rng.random((len(_BLOCK_ORDERS), len(OPPONENTS), rounds_per_block)))
    n = n_participants
    deviate = np.concatenate(deviates)[:n]
    pair = np.concatenate(orders)[:n, :, :rounds_per_block]  # index into _OBJECTIVE_PAIRS
    uniform = np.concatenate(uniforms)[:n]
    opponent_index = np.array([[OPPONENTS.index(o) for o in order] for order in _BLOCK_ORDERS])
    opponent = np.broadcast_to(
        opponent_index[np.arange(n) % len(_BLOCK_ORDERS)][:, :, None], pair.shape
    )
    own = np.array([a for a, _ in _OBJECTIVE_PAIRS])[pair]
    competition = np.array([a != b for a, b in _OBJECTIVE_PAIRS])[pair]
    block = np.broadcast_to(np.arange(1, len(OPPONENTS) + 1)[None, :, None], pair.shape)
    main = np.array([effects.opponent[o] for o in OPPONENTS])
    extra = np.array([effects.competition_by_opponent[o] for o in OPPONENTS])
    eta = (
        effects.intercept
        + effects.participant_sd * deviate[:, None, None]
        + main[opponent]
        + effects.block_order * block
        + competition * (effects.competition + extra[opponent])
    )
    success = (uniform < 1.0 / (1.0 + np.exp(-eta))).astype(int)
    ids = np.array([f"P{p + 1:03d}" for p in range(n)])
    return pd.DataFrame(
        {
            "participant_id": np.repeat(ids, pair[0].size),
            "opponent": np.asarray(OPPONENTS)[opponent].ravel(),
            "condition": np.asarray(CONDITIONS)[competition.astype(int)].ravel(),
            "block_order": block.ravel(),
            "round_index": np.broadcast_to(np.arange(1, rounds_per_block + 1), pair.shape).ravel(),
            "own_objective": own.ravel(),
            "success": success.ravel(),
        }
    )
