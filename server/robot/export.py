"""A robot study's exports, in the web study's columns where they mean the same.

- rounds: one row per completed trial (the attempt that ended; interrupted attempts count for
  nothing and are only counted here), with ``services.export.ROUND_COLUMNS`` first
  (``round_index`` is the trial's number in its block, ``outcome`` and ``success`` the final
  outcome's, ``timed_out_turns`` and ``inactive`` 0: an in-person trial has no timer), then
  the robot's own columns (:data:`ROBOT_ROUND_COLUMNS`).
- turns: one row per decision of every attempt, interrupted ones included (marked).
- track: every streamed position of every attempt.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from datetime import datetime

from sqlalchemy import Connection, String, select, type_coerce

from server.models import Block, Participant, Study
from server.robot.models import Step, TrackSample, Trial

#: After the web study's round columns, in this order (the analysis side reads them by name).
ROBOT_ROUND_COLUMNS = (
    "start_position",
    "robot_start",
    "judged_outcome",
    "overridden_by",
    "attempt",
    "interrupted_attempts",
    "held_positions",
    "longest_gap_s",
    "gap_too_long",
    "trial_id",
)
STEP_COLUMNS = (
    "participant_id", "opponent", "block_order", "round_index", "attempt", "trial_status",
    "turn_index", "t", "received_at", "human_x_m", "human_y_m", "robot_x_m", "robot_y_m",
    "human_held", "participant_x_before", "participant_y_before", "ideal_participant_y",
    "opponent_x_before", "opponent_y_before", "opponent_action", "opponent_p_left",
    "opponent_p_straight", "opponent_p_right", "opponent_te", "waypoint_x_m", "waypoint_y_m",
    "trial_id",
)  # fmt: skip
TRACK_COLUMNS = (
    "participant_id", "opponent", "block_order", "round_index", "attempt", "trial_status", "t",
    "human_x_m", "human_y_m", "robot_x_m", "robot_y_m", "held", "trial_id",
)  # fmt: skip


def _iso(value) -> str:
    from server.services.export import _iso as iso

    return iso(value)


def _b(value) -> int | str:
    return "" if value is None else int(value)


def round_rows(connection: Connection, study: Study, now: datetime) -> Iterator[tuple]:
    from server.services.export import status_column

    status = dict(
        connection.execute(
            select(Participant.public_id, status_column(study, now)).where(
                Participant.study_id == study.id
            )
        ).all()
    )
    interrupted: Counter = Counter(
        connection.execute(
            select(Trial.block_id, Trial.index).where(Trial.status == "interrupted")
        ).all()
    )
    query = (
        select(
            Participant.public_id,
            Block.opponent,
            Block.position,
            Block.artefact_sha256,
            Block.id,
            Trial.index,
            Trial.attempt,
            Trial.condition,
            Trial.participant_objective,
            Trial.opponent_objective,
            Trial.final_outcome,
            Trial.participant_success,
            Trial.opponent_success,
            Trial.judged_outcome,
            Trial.overridden_by,
            Trial.participant_start,
            Trial.opponent_start,
            Trial.held_positions,
            Trial.longest_gap_s,
            Trial.gap_too_long,
            Trial.id,
            type_coerce(Trial.started_at, String),
            type_coerce(Trial.ended_at, String),
        )
        .join(Block, Block.participant_id == Participant.id)
        .join(Trial, Trial.block_id == Block.id)
        .where(Participant.study_id == study.id, Trial.status == "ended")
        .order_by(Participant.arrival_index, Block.position, Trial.index)
    )
    scores: dict[int, list[int]] = {}
    for row in connection.execute(query):
        (public_id, opponent, position, artefact, block_id, index, attempt, cond, mine, theirs,
         outcome, success, their_success, judged, by, start, robot_start, held, gap, too_long,
         trial_id, started, ended) = row  # fmt: skip
        score = scores.setdefault(block_id, [0, 0])
        score[0] += bool(success)
        score[1] += bool(their_success)
        yield (
            public_id,
            opponent,
            cond,
            position,
            index,
            mine,
            _b(success),
            theirs,
            outcome,
            _b(their_success),
            score[0],
            score[1],
            0,
            0,
            artefact,
            _iso(started),
            _iso(ended),
            status.get(public_id, ""),
            opponent,  # opponent_played: a robot block plays its one policy
            start,
            robot_start,
            judged,
            by or "",
            attempt,
            interrupted[(block_id, index)],
            held,
            round(gap or 0.0, 3),
            _b(too_long),
            trial_id,
        )


def step_rows(connection: Connection, study: Study, now: datetime) -> Iterator[tuple]:
    query = (
        select(
            Participant.public_id,
            Block.opponent,
            Block.position,
            Trial.index,
            Trial.attempt,
            Trial.status,
            Step.step,
            Step.t,
            type_coerce(Step.received_at, String),
            Step.human_x_m,
            Step.human_y_m,
            Step.robot_x_m,
            Step.robot_y_m,
            Step.human_held,
            Step.human_column,
            Step.human_row,
            Step.ideal_human_row,
            Step.robot_column,
            Step.robot_row,
            Step.action,
            Step.p_left,
            Step.p_straight,
            Step.p_right,
            Step.te,
            Step.waypoint_x_m,
            Step.waypoint_y_m,
            Trial.id,
        )
        .join(Block, Block.participant_id == Participant.id)
        .join(Trial, Trial.block_id == Block.id)
        .join(Step, Step.trial_id == Trial.id)
        .where(Participant.study_id == study.id)
        .order_by(Participant.arrival_index, Block.position, Trial.index, Trial.attempt, Step.step)
    )
    for row in connection.execute(query):
        row = list(row)
        row[8] = _iso(row[8])
        row[13] = _b(row[13])
        yield tuple(row)


def track_rows(connection: Connection, study: Study, now: datetime) -> Iterator[tuple]:
    query = (
        select(
            Participant.public_id,
            Block.opponent,
            Block.position,
            Trial.index,
            Trial.attempt,
            Trial.status,
            TrackSample.t,
            TrackSample.human_x_m,
            TrackSample.human_y_m,
            TrackSample.robot_x_m,
            TrackSample.robot_y_m,
            TrackSample.held,
            Trial.id,
        )
        .join(Block, Block.participant_id == Participant.id)
        .join(Trial, Trial.block_id == Block.id)
        .join(TrackSample, TrackSample.trial_id == Trial.id)
        .where(Participant.study_id == study.id)
        .order_by(
            Participant.arrival_index, Block.position, Trial.index, Trial.attempt, TrackSample.t
        )
    )
    for row in connection.execute(query):
        row = list(row)
        row[7] = "" if row[7] is None else row[7]
        row[8] = "" if row[8] is None else row[8]
        row[11] = _b(row[11])
        yield tuple(row)


def sources(round_columns: tuple[str, ...]) -> dict:
    """kind: (columns, rows, whether text from outside may be in it), for a robot study."""
    return {
        "rounds": (round_columns + ROBOT_ROUND_COLUMNS, round_rows, False),
        "turns": (STEP_COLUMNS, step_rows, False),
        "track": (TRACK_COLUMNS, track_rows, False),
    }
