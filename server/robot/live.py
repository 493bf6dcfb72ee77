"""The robot's hot path: a decision per grid row and the 10-20 Hz positions, in Core.

A decision reads one row of the trial (with the session's link time) and the trial's steps,
and writes the step, the trial's newest positions and the link time: four statements and a
commit. What never changes in a session (its token's hash, the participant's seed, the
protocol, the blocks' artefacts) is read once per process (:func:`info`). The ORM's object
graph, used by the trial runner's rarer requests, cost three times as much.
"""

from __future__ import annotations

import hmac
import threading
from dataclasses import dataclass
from datetime import datetime
from types import SimpleNamespace

import numpy as np
from sqlalchemy import Connection, bindparam, insert, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from agents.rules import action_index, next_column
from server.errors import Conflict, NotFound, Unauthorized
from server.models import Block, Participant, Study
from server.opponents import OpponentPool
from server.robot import schemas
from server.robot.geometry import Cell, Grid
from server.robot.models import RobotSession, Step, TrackSample, Trial
from server.robot.service import (
    Invalid,
    _answer,
    _apply,
    _check_frame,
    _check_time,
    _checked,
    token_hash,
)
from study_protocol.schema import Protocol

TRIALS = Trial.__table__
STEPS = Step.__table__
#: The trial's columns a live request reads and may change.
LIVE = (
    "id", "session_id", "block_id", "index", "attempt", "status", "started_at",
    "opponent_objective", "last_t", "human_lateral_m", "human_long_m", "robot_lateral_m",
    "robot_long_m", "human_seen_t", "longest_gap_s", "held_positions", "gap_too_long",
)  # fmt: skip
CHANGED = LIVE[8:]

# Built once: building a statement (and its cache key) cost more than running it.
_TRIAL = (
    select(*(TRIALS.c[name] for name in LIVE), RobotSession.link_seen_at)
    .join(RobotSession, RobotSession.id == TRIALS.c.session_id)
    .where(TRIALS.c.id == bindparam("trial"), TRIALS.c.session_id == bindparam("session"))
)
_STEPS = select(STEPS).where(STEPS.c.trial_id == bindparam("trial")).order_by(STEPS.c.step)
_SEEN = (
    update(RobotSession)
    .where(RobotSession.id == bindparam("session"))
    .values(link_seen_at=bindparam("now"))
)
_SAVE = (
    update(TRIALS)
    .where(TRIALS.c.id == bindparam("trial"))
    .values({name: bindparam(f"new_{name}") for name in CHANGED})
)
_INSERT_STEP = insert(STEPS)
_INSERT_TRACK = insert(TrackSample.__table__)


@dataclass(frozen=True)
class Info:
    """What a session's live requests need that never changes."""

    id: int
    token_sha256: str
    seed: int
    protocol: Protocol
    grid: Grid
    blocks: dict[int, tuple[int, str]]  # block id: (position, artefact sha256)
    paths: dict[str, str | None]  # artefact sha256: its file when the study was made


#: By (database, session id).
_INFO: dict[tuple[str, int], Info] = {}
_LOCK = threading.Lock()


def info(connection: Connection, session_id: int) -> Info:
    """The session's unchanging facts (cached; a session that is gone is not found)."""
    key = (str(connection.engine.url), session_id)
    cached = _INFO.get(key)
    if cached is not None:
        return cached
    row = connection.execute(
        select(
            RobotSession.token_sha256,
            Participant.id,
            Participant.seed,
            Study.protocol_json,
            Study.artefacts,
        )
        .join(Participant, Participant.id == RobotSession.participant_id)
        .join(Study, Study.id == RobotSession.study_id)
        .where(RobotSession.id == session_id)
    ).one_or_none()
    if row is None:
        raise Unauthorized(f"no robot session {session_id}")
    token, participant_id, seed, protocol_json, artefacts = row
    protocol = Protocol.model_validate_json(protocol_json)
    blocks = {
        block_id: (position, sha256)
        for block_id, position, sha256 in connection.execute(
            select(Block.id, Block.position, Block.artefact_sha256).where(
                Block.participant_id == participant_id
            )
        )
    }
    paths = {e["sha256"]: e.get("path") for entries in artefacts.values() for e in entries}
    found = Info(session_id, token, seed, protocol, Grid(protocol.robot.region), blocks, paths)
    with _LOCK:
        if len(_INFO) > 10_000:
            _INFO.clear()
        _INFO[key] = found
    return found


def authorised(connection: Connection, session_id: int, token: str | None) -> Info:
    if not token:
        raise Unauthorized("missing robot token (Authorization: Bearer <the session's token>)")
    found = info(connection, session_id)
    if not hmac.compare_digest(found.token_sha256, token_hash(token)):
        _INFO.pop((str(connection.engine.url), session_id), None)  # a restored database?
        found = info(connection, session_id)
        if not hmac.compare_digest(found.token_sha256, token_hash(token)):
            raise Unauthorized(f"not the robot token of session {session_id}")
    return found


def _live_trial(connection: Connection, found: Info, trial_id: int) -> SimpleNamespace:
    row = connection.execute(_TRIAL, {"trial": trial_id, "session": found.id}).one_or_none()
    if row is None:
        raise NotFound(f"no trial {trial_id} in robot session {found.id}")
    return SimpleNamespace(**row._mapping)


def _running(connection: Connection, found: Info, trial: SimpleNamespace, now: datetime) -> None:
    """A trial not running is refused; one whose robot was silent past the link timeout is
    interrupted now (and refused): a decision after the gap would count on a stale trial."""
    if trial.status == "running":
        last = max(filter(None, (trial.link_seen_at, trial.started_at)))
        timeout = found.protocol.robot.link_timeout_seconds
        silent = (now - last).total_seconds()
        if silent <= timeout:
            return
        connection.execute(
            update(TRIALS)
            .where(TRIALS.c.id == trial.id, TRIALS.c.status == "running")
            .values(status="interrupted", interrupted_reason="link_lost", ended_at=now)
        )
        connection.commit()
        raise Conflict(
            f"trial {trial.id} was interrupted: the robot link was silent for {silent:.1f} s "
            f"(more than {timeout:g} s); the next trial repeats it"
        )
    raise Conflict(f"trial {trial.id} is {trial.status}, not running")


def _save(connection: Connection, trial: SimpleNamespace, session_id: int, now: datetime):
    connection.execute(
        _SAVE, {"trial": trial.id, **{f"new_{name}": getattr(trial, name) for name in CHANGED}}
    )
    connection.execute(_SEEN, {"session": session_id, "now": now})


def reachable(previous: int, column: int) -> int:
    """The column nearest ``column`` that one step can reach from ``previous`` (a lateral move
    is one column at most). A participant who crossed two columns within a row, or a noisy
    tracker, would otherwise give the policy a history it has no state for; the metres are
    kept as sent."""
    return min(max(column, previous - 1), previous + 1)


def decide(
    session: Session,
    pool: OpponentPool,
    session_id: int,
    token: str | None,
    body: schemas.DecisionRequest,
    now: datetime,
) -> schemas.Decision:
    """The policy's action at the robot's step: both positions to cells, the participant's row
    replaced by the ideal one (level with the robot), the opponent artefact asked, the next
    cell's centre answered as the waypoint. A retry of a (trial, step) gets the stored answer;
    bad data (see ``service``) is refused before anything is decided or kept."""
    connection = session.connection()
    found = authorised(connection, session_id, token)
    trial = _live_trial(connection, found, body.trial)
    steps = connection.execute(_STEPS, {"trial": trial.id}).all()
    if body.step < len(steps):
        connection.execute(_SEEN, {"session": session_id, "now": now})
        session.commit()
        return _answer(found, steps[body.step], repeated=True)
    _running(connection, found, trial, now)
    _check_frame(found, body.frame, body.unit, "")
    human, robot = _checked(found, body, "")
    _check_time(found, trial, body.t, "t")
    if body.step != len(steps):
        raise Conflict(
            f"step {body.step} of trial {trial.id} comes after step {len(steps)}, "
            "which has not been decided"
        )
    grid = found.grid
    robot_cell = grid.cell(*robot)
    if robot_cell.row != body.step:
        raise Invalid(
            f"robot.y: the robot is in grid row {robot_cell.row}; step {body.step} is decided "
            f"in row {body.step} (one decision per grid unit along the region)"
        )
    if human is None and trial.human_lateral_m is None:
        raise Invalid("human: the participant has not been tracked in this trial yet")
    held = _apply(found, trial, body.t, human, robot)
    human_cell = grid.cell(trial.human_lateral_m, trial.human_long_m)
    if steps:  # the policy's state: columns the rules can reach from the last step's
        robot_cell = Cell(reachable(steps[-1].robot_column, robot_cell.column), robot_cell.row)
        human_cell = Cell(reachable(steps[-1].human_column, human_cell.column), human_cell.row)
    position, sha256 = found.blocks[trial.block_id]
    opponent = pool.get(sha256, lambda: found.paths.get(sha256))
    own_path = [s.robot_column for s in steps] + [robot_cell.column]
    other_path = [s.human_column for s in steps] + [human_cell.column]
    rng = np.random.default_rng([found.seed, position, trial.index, trial.attempt, body.step])
    decision = opponent.decide(trial.opponent_objective, own_path, other_path, rng)
    column = next_column(robot_cell.column, action_index(decision.action))
    waypoint = grid.to_frame(*grid.centre(column, body.step + 1))
    used = (
        (body.human.x, body.human.y)
        if not held
        else grid.to_frame(trial.human_lateral_m, trial.human_long_m)
    )
    left, straight, right = decision.probabilities
    values = {
        "trial_id": trial.id, "step": body.step, "t": body.t, "received_at": now,
        "human_x_m": used[0], "human_y_m": used[1], "robot_x_m": body.robot.x,
        "robot_y_m": body.robot.y, "human_held": held, "human_column": human_cell.column,
        "human_row": human_cell.row, "ideal_human_row": Grid.ideal_human_row(body.step),
        "robot_column": robot_cell.column, "robot_row": robot_cell.row,
        "action": decision.action, "p_left": left, "p_straight": straight, "p_right": right,
        "te": decision.te, "waypoint_x_m": waypoint[0], "waypoint_y_m": waypoint[1],
    }  # fmt: skip
    try:
        connection.execute(_INSERT_STEP, values)
        _save(connection, trial, session_id, now)
        session.commit()
    except IntegrityError:  # the same (trial, step) decided at once elsewhere: that answer
        session.rollback()
        stored = (
            session.connection()
            .execute(select(STEPS).where(STEPS.c.trial_id == trial.id, STEPS.c.step == body.step))
            .one()
        )
        return _answer(found, stored, repeated=True)
    return _answer(found, SimpleNamespace(**values), repeated=False)


def track(
    session: Session, session_id: int, token: str | None, body: schemas.TrackRequest, now
) -> schemas.TrackAccepted:
    """Streamed positions, every one checked before any is kept (a bad one refuses the batch);
    a participant the tracker lost (``human`` null) keeps the last position, flagged."""
    connection = session.connection()
    found = authorised(connection, session_id, token)
    trial = _live_trial(connection, found, body.trial)
    _running(connection, found, trial, now)
    _check_frame(found, body.frame, body.unit, "")
    checked = []
    last = trial.last_t
    for i, sample in enumerate(body.samples):
        field = f"samples.{i}"
        human, robot = _checked(found, sample, f"{field}.")
        if last is not None and sample.t <= last:
            raise Invalid(
                f"{field}.t: {sample.t:g} s is not after the previous position ({last:g} s):"
                " out of order"
            )
        last = sample.t
        checked.append((sample, human, robot))
    rows = []
    held = 0
    for sample, human, robot in checked:
        was_held = _apply(found, trial, sample.t, human, robot)
        held += was_held
        rows.append(
            {
                "trial_id": trial.id,
                "t": sample.t,
                "human_x_m": None if sample.human is None else sample.human.x,
                "human_y_m": None if sample.human is None else sample.human.y,
                "robot_x_m": sample.robot.x,
                "robot_y_m": sample.robot.y,
                "held": was_held,
            }
        )
    connection.execute(_INSERT_TRACK, rows)
    _save(connection, trial, session_id, now)
    session.commit()
    return schemas.TrackAccepted(
        trial=trial.id,
        accepted=len(rows),
        held=held,
        longest_gap_s=trial.longest_gap_s,
        gap_too_long=trial.gap_too_long,
    )
