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
from analysis.paper import ROBOT_OPPONENTS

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


#: How far each opponent moves the answers on the latent scale (``synthetic_surveys``).
SURVEY_SHIFT = {"neg_te": -0.2, "non_te": 0.0, "pos_te": 0.3}


def synthetic_surveys(
    rounds: pd.DataFrame,
    seed: int = 0,
    leaning_sd: float = 0.8,
    shift: dict[str, float] | None = None,
) -> pd.DataFrame:
    """Likert answers (1..5) for each participant, opponent and item, in the long survey format.

    Each participant leans up or down on every answer (sd ``leaning_sd`` on the latent scale), as
    people do: that between-participant variance is what a within-subject test removes. ``shift``:
    each opponent's move on the latent scale (default :data:`SURVEY_SHIFT`).
    """
    rng = np.random.default_rng(seed)
    shift = SURVEY_SHIFT if shift is None else shift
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


def _fixed_log_odds(rounds: pd.DataFrame, effects: StudyEffects) -> np.ndarray:
    """The fixed part of each round's log-odds of success under ``effects`` (vectorised)."""
    opponent = rounds["opponent"].astype(str)
    competition = (rounds["condition"] == CONDITIONS[1]).to_numpy()
    eta = effects.intercept + effects.block_order * rounds["block_order"].to_numpy(float)
    eta = eta + opponent.map(effects.opponent).fillna(0.0).to_numpy(float)
    by_opponent = opponent.map(effects.competition_by_opponent).fillna(0.0).to_numpy(float)
    return eta + competition * (effects.competition + by_opponent)


def with_opponent_slopes(
    rounds: pd.DataFrame, covariance: np.ndarray, effects: StudyEffects = StudyEffects(), seed=0
) -> pd.DataFrame:
    """The same rounds with their successes drawn again, each participant's intercept and
    opponent effects varying: (intercept, Non-TE - Neg-TE, Pos-TE - Neg-TE) ~ N(0, covariance),
    the structure ``(1 + opponent | participant_id)`` estimates (Barr et al. 2013)."""
    rng = np.random.default_rng(seed)
    participants = pd.Categorical(rounds["participant_id"])
    drawn = rng.multivariate_normal(np.zeros(3), covariance, len(participants.categories))
    opponent = rounds["opponent"].astype(str).to_numpy()
    columns = np.column_stack(
        [np.ones(len(rounds)), opponent == OPPONENTS[1], opponent == OPPONENTS[2]]
    )
    eta = _fixed_log_odds(rounds, effects) + np.einsum(
        "ij,ij->i", columns, drawn[participants.codes]
    )
    return rounds.assign(success=(rng.random(len(rounds)) < 1 / (1 + np.exp(-eta))).astype(int))


def paired_rounds(
    n_participants: int,
    rounds_per_block: int,
    effects: StudyEffects = StudyEffects(),
    partner_sd: float = 0.3,
    seed: int = 0,
    blocks: int = 3,
) -> pd.DataFrame:
    """A study of two people in one corridor (SPEC §7): in each block the participants are paired
    by arrival (a fresh shuffle per block), every round of a pair is a row for each of them from
    their own side (their objective, their success), with ``partner_id`` and ``partner_kind``.
    Objectives are balanced per 4 rounds as against an agent. A person's log-odds of success add
    their own intercept (SD ``effects.participant_sd``) and their partner's effect on them (how
    readable the partner is; SD ``partner_sd``): the crossed random intercepts
    ``(1 | participant_id) + (1 | partner_id)`` estimate both."""
    if n_participants < 2 or n_participants % 2:
        raise ValueError("a paired study needs an even number of participants (at least 2)")
    rng = np.random.default_rng(seed)
    ids = [f"P{p + 1:03d}" for p in range(n_participants)]
    own = dict(zip(ids, rng.normal(0.0, effects.participant_sd, n_participants), strict=True))
    readable = dict(zip(ids, rng.normal(0.0, partner_sd, n_participants), strict=True))
    rows = []
    for block in range(1, blocks + 1):
        order = rng.permutation(ids)
        for first, second in zip(order[::2], order[1::2], strict=True):
            for round_index in range(rounds_per_block):
                if round_index % 4 == 0:  # each objective pair once per 4 rounds, as with agents
                    pairs = rng.permutation(len(_OBJECTIVE_PAIRS))
                objectives = _OBJECTIVE_PAIRS[pairs[round_index % 4]]
                condition = CONDITIONS[0] if objectives[0] == objectives[1] else CONDITIONS[1]
                for me, partner, objective in (
                    (first, second, objectives[0]),
                    (second, first, objectives[1]),
                ):
                    eta = effects.intercept + effects.block_order * block + own[me]
                    eta += readable[partner] + (condition == CONDITIONS[1]) * effects.competition
                    success = int(rng.random() < 1.0 / (1.0 + np.exp(-eta)))
                    rows.append(
                        (
                            me,
                            "human",
                            condition,
                            block,
                            round_index + 1,
                            objective,
                            success,
                            partner,
                            "human",
                        )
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
            "partner_id",
            "partner_kind",
        ],
    )


# --- the paper's in-person (human-robot) design -------------------------------------------------

#: True log-odds of the in-person study: the paper's contrasts (tab:human-robot-glmm) as the true
#: effects, Neg-TE − Pos-TE −0.21 in collaboration and −0.07 in competition, and a higher success
#: rate than against the virtual agents ("much better" in the paper; its levels are not given).
ROBOT_EFFECTS = StudyEffects(
    intercept=1.3,
    opponent={"neg_te": 0.0, "pos_te": 0.21},
    competition=-0.9,
    competition_by_opponent={"neg_te": 0.0, "pos_te": -0.14},
    block_order=0.08,
    participant_sd=0.35,
)
#: The study server's rounds.csv columns (server/services/export.py), in its order.
EXPORT_ROUND_COLUMNS = (
    "participant_id",
    "opponent",
    "condition",
    "block_order",
    "round_index",
    "own_objective",
    "success",
    "opponent_objective",
    "outcome",
    "opponent_success",
    "participant_score",
    "opponent_score",
    "timed_out_turns",
    "inactive",
    "artefact_sha256",
    "started_at",
    "ended_at",
    "participant_status",
    "opponent_played",
)
#: Seconds a trial of the in-person study takes (a 6.5 m walk), and the pause between blocks.
_TRIAL_SECONDS, _BLOCK_PAUSE_SECONDS = 24, 600


def robot_rounds(
    n_participants: int = 21,
    trials_per_block: int = 80,
    effects: StudyEffects = ROBOT_EFFECTS,
    seed: int = 0,
    changed: float = 0.0,
    gaps: float = 0.0,
) -> pd.DataFrame:
    """The paper's in-person study: each participant walks ``trials_per_block`` trials against
    each of the two robot policies (Pos-TE and Neg-TE), the order counterbalanced by arrival as
    the web study does, objectives balanced per 4 trials; one row per trial in the study
    server's rounds.csv columns (:data:`EXPORT_ROUND_COLUMNS`), outcomes, the robot's success
    and the running scores following from the objectives as the rules make them.

    With ``changed`` or ``gaps`` (shares of trials) the robot server's columns
    ``judged_outcome`` and ``gap_too_long`` follow (drawn from a stream of their own, so the
    trials are the same): a trial where the participant met the robot is judged a pass from the
    track with probability ``changed`` (they stopped further away than the threshold: the
    paper's proxemics) and the experimenter's override is the final outcome."""
    rng = np.random.default_rng(seed)
    orders = tuple(itertools.permutations(ROBOT_OPPONENTS))
    artefact = {o: f"{i + 1:x}" * 64 for i, o in enumerate(ROBOT_OPPONENTS)}
    session = pd.Timestamp("2026-03-02T09:00:00", tz="UTC")
    rows = []
    for p in range(n_participants):
        participant_id = f"R{p + 1:03d}"
        intercept = effects.intercept + rng.normal(0.0, effects.participant_sd)
        clock = session + pd.Timedelta(hours=2 * p)
        for block, opponent in enumerate(orders[p % len(orders)], start=1):
            mine = theirs = 0
            for trial in range(trials_per_block):
                if trial % 4 == 0:
                    pairs = rng.permutation(len(_OBJECTIVE_PAIRS))
                own, other = _OBJECTIVE_PAIRS[pairs[trial % 4]]
                condition = CONDITIONS[0] if own == other else CONDITIONS[1]
                eta = intercept + effects.opponent[opponent] + effects.block_order * block
                if condition == CONDITIONS[1]:
                    eta += effects.competition + effects.competition_by_opponent[opponent]
                success = int(rng.random() < 1.0 / (1.0 + np.exp(-eta)))
                outcome = own if success else ("pass" if own == "meet" else "meet")
                robot_success = int(outcome == other)
                mine, theirs = mine + success, theirs + robot_success
                started = clock + pd.Timedelta(seconds=trial * _TRIAL_SECONDS)
                ended = started + pd.Timedelta(seconds=_TRIAL_SECONDS - 4)
                rows.append(
                    (
                        participant_id,
                        opponent,
                        condition,
                        block,
                        trial + 1,
                        own,
                        success,
                        other,
                        outcome,
                        robot_success,
                        mine,
                        theirs,
                        0,
                        0,
                        artefact[opponent],
                        started.isoformat(timespec="microseconds"),
                        ended.isoformat(timespec="microseconds"),
                        "finished",
                        opponent,
                    )
                )
            clock += pd.Timedelta(seconds=trials_per_block * _TRIAL_SECONDS + _BLOCK_PAUSE_SECONDS)
    frame = pd.DataFrame(rows, columns=list(EXPORT_ROUND_COLUMNS))
    if changed or gaps:
        track = np.random.default_rng([seed, 1])
        met = (frame["outcome"] == "meet").to_numpy()
        judged_pass = met & (track.random(len(frame)) < changed)
        frame["judged_outcome"] = np.where(judged_pass, "pass", frame["outcome"])
        frame["gap_too_long"] = (track.random(len(frame)) < gaps).astype(int)
    return frame


#: The in-person study's survey: subtle differences only ("Statistical tests did not reveal
#: significant differences", the paper).
ROBOT_SURVEY_SHIFT = {"neg_te": 0.0, "pos_te": 0.15}


def robot_surveys(rounds: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """The survey after each policy of :func:`robot_rounds`, in the survey export's columns
    (with ``submitted_at``: when the block's last trial ended)."""
    surveys = synthetic_surveys(rounds, seed=seed, shift=ROBOT_SURVEY_SHIFT)
    ended = rounds.groupby(["participant_id", "block_order"])["ended_at"].max()
    keys = pd.MultiIndex.from_frame(surveys[["participant_id", "block_order"]])
    return surveys.assign(submitted_at=ended.reindex(keys).to_numpy())
