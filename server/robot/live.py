"""The robot's hot path: a decision per grid row and the 10-20 Hz positions.

A decision reads one row of the trial (with the session's link time) and the trial's steps,
and writes the step, the trial's newest positions and the link time: five statements and one
commit, in a transaction of its own on the process's kept connection (``Sessions.connection``,
as a participant's move). What never changes in a session (its token's hash, the participant's
seed, the protocol, the blocks' artefacts) is read once per process (:func:`info`). Each
statement is compiled once per dialect and run on the driver's cursor
(``server.play.store.Statement``): through an ORM session and Core's execution the same
statements cost four times what SQLite took to run them (benchmarks/profile_robot.py). The
trial runner's frequent requests work the same way (``server.robot.tablet``); its rarer ones
use the ORM.
"""

from __future__ import annotations

import hmac
import threading
from collections import namedtuple
from dataclasses import dataclass
from datetime import datetime
from functools import cache
from types import SimpleNamespace

import numpy as np
from sqlalchemy import Connection, Dialect, bindparam, insert, select, update

from agents.rules import action_index, next_column
from server.errors import Conflict, NotFound, Unauthorized
from server.models import Block, Participant, Study
from server.opponents import OpponentPool
from server.play.store import Statement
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

#: A step's values, in the order of the insert (the id is the database's).
STEP_KEYS = tuple(c.name for c in STEPS.c if c.name != "id")
TRACK = TrackSample.__table__
TRACK_KEYS = tuple(c.name for c in TRACK.c if c.name != "id")
StepRow = namedtuple("StepRow", [c.name for c in STEPS.c])


@dataclass(frozen=True)
class Statements:
    """The hot path's statements, compiled for one dialect."""

    trial: Statement
    steps: Statement
    step: Statement
    seen: Statement
    save: Statement
    insert_step: Statement
    insert_track: Statement


@cache
def statements(dialect: Dialect) -> Statements:
    """Compiled once per dialect: building a statement (and its cache key) cost more than
    running it."""
    trial = (
        select(*(TRIALS.c[name] for name in LIVE), RobotSession.link_seen_at)
        .join(RobotSession, RobotSession.id == TRIALS.c.session_id)
        .where(TRIALS.c.id == bindparam("trial"), TRIALS.c.session_id == bindparam("session"))
    )
    steps = select(STEPS).where(STEPS.c.trial_id == bindparam("trial")).order_by(STEPS.c.step)
    step = select(STEPS).where(
        STEPS.c.trial_id == bindparam("trial"), STEPS.c.step == bindparam("step")
    )
    seen = (
        update(RobotSession)
        .where(RobotSession.id == bindparam("session"))
        .values(link_seen_at=bindparam("now"))
    )
    save = (
        update(TRIALS)
        .where(TRIALS.c.id == bindparam("trial"))
        .values({name: bindparam(f"new_{name}") for name in CHANGED})
    )
    insert_step = insert(STEPS).values({k: bindparam(k) for k in STEP_KEYS})
    insert_track = insert(TRACK).values({k: bindparam(k) for k in TRACK_KEYS})
    return Statements(
        trial=Statement(trial, dialect, reads=trial.selected_columns),
        steps=Statement(steps, dialect, reads=steps.selected_columns),
        step=Statement(step, dialect, reads=step.selected_columns),
        seen=Statement(seen, dialect, binds={"now": RobotSession.link_seen_at}),
        save=Statement(save, dialect, binds={f"new_{n}": TRIALS.c[n] for n in CHANGED}),
        insert_step=Statement(insert_step, dialect, binds={k: STEPS.c[k] for k in STEP_KEYS}),
        insert_track=Statement(insert_track, dialect, binds={k: TRACK.c[k] for k in TRACK_KEYS}),
    )


class Live:
    """A live request's transaction: the connection (begun by the caller), its driver's
    cursor and the compiled statements."""

    def __init__(self, connection: Connection):
        self.connection = connection
        self.cursor = connection.connection.cursor()
        self.sql = statements(connection.dialect)

    def rows(self, statement: Statement, parameters: dict) -> list[tuple]:
        return statement.rows_of(statement.run(self.cursor, parameters))

    def run(self, statement: Statement, parameters: dict) -> None:
        statement.run(self.cursor, parameters)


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


_TRIAL_NAMES = (*LIVE, "link_seen_at")


def _live_trial(live: Live, found: Info, trial_id: int) -> SimpleNamespace:
    rows = live.rows(live.sql.trial, {"trial": trial_id, "session": found.id})
    if not rows:
        raise NotFound(f"no trial {trial_id} in robot session {found.id}")
    return SimpleNamespace(**dict(zip(_TRIAL_NAMES, rows[0], strict=True)))


def _running(live: Live, found: Info, trial: SimpleNamespace, now: datetime) -> None:
    """A trial not running is refused; one whose robot was silent past the link timeout is
    interrupted now (and refused): a decision after the gap would count on a stale trial."""
    if trial.status == "running":
        last = max(filter(None, (trial.link_seen_at, trial.started_at)))
        timeout = found.protocol.robot.link_timeout_seconds
        silent = (now - last).total_seconds()
        if silent <= timeout:
            return
        live.connection.execute(
            update(TRIALS)
            .where(TRIALS.c.id == trial.id, TRIALS.c.status == "running")
            .values(status="interrupted", interrupted_reason="link_lost", ended_at=now)
        )
        live.connection.commit()
        raise Conflict(
            f"trial {trial.id} was interrupted: the robot link was silent for {silent:.1f} s "
            f"(more than {timeout:g} s); the next trial repeats it"
        )
    raise Conflict(f"trial {trial.id} is {trial.status}, not running")


def _save(live: Live, trial: SimpleNamespace, session_id: int, now: datetime):
    values = {f"new_{name}": getattr(trial, name) for name in CHANGED}
    live.run(live.sql.save, {"trial": trial.id, **values})
    live.run(live.sql.seen, {"session": session_id, "now": now})


def reachable(previous: int, column: int) -> int:
    """The column nearest ``column`` that one step can reach from ``previous`` (a lateral move
    is one column at most). A participant who crossed two columns within a row, or a noisy
    tracker, would otherwise give the policy a history it has no state for; the metres are
    kept as sent."""
    return min(max(column, previous - 1), previous + 1)


def decide(
    connection: Connection,
    pool: OpponentPool,
    session_id: int,
    token: str | None,
    body: schemas.DecisionRequest,
    now: datetime,
) -> schemas.Decision:
    """The policy's action at the robot's step: both positions to cells, the participant's row
    replaced by the ideal one (level with the robot), the opponent artefact asked, the next
    cell's centre answered as the waypoint. A retry of a (trial, step) gets the stored answer;
    bad data (see ``service``) is refused before anything is decided or kept. ``connection``:
    in a transaction its caller began; committed here."""
    live = Live(connection)
    found = authorised(connection, session_id, token)
    trial = _live_trial(live, found, body.trial)
    steps = [StepRow(*row) for row in live.rows(live.sql.steps, {"trial": trial.id})]
    if body.step < len(steps):
        live.run(live.sql.seen, {"session": session_id, "now": now})
        connection.commit()
        return _answer(found, steps[body.step], repeated=True)
    _running(live, found, trial, now)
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
        live.run(live.sql.insert_step, values)
        _save(live, trial, session_id, now)
        connection.commit()
    except connection.dialect.loaded_dbapi.IntegrityError:
        # the same (trial, step) decided at once elsewhere (another worker): that answer
        connection.rollback()
        connection.begin()
        (stored,) = live.rows(live.sql.step, {"trial": trial.id, "step": body.step})
        connection.commit()
        return _answer(found, StepRow(*stored), repeated=True)
    return _answer(found, SimpleNamespace(**values), repeated=False)


def track(
    connection: Connection, session_id: int, token: str | None, body: schemas.TrackRequest, now
) -> schemas.TrackAccepted:
    """Streamed positions, every one checked before any is kept (a bad one refuses the batch);
    a participant the tracker lost (``human`` null) keeps the last position, flagged.
    ``connection``: in a transaction its caller began; committed here."""
    live = Live(connection)
    found = authorised(connection, session_id, token)
    trial = _live_trial(live, found, body.trial)
    _running(live, found, trial, now)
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
    for row in rows:
        live.run(live.sql.insert_track, row)
    _save(live, trial, session_id, now)
    connection.commit()
    return schemas.TrackAccepted(
        trial=trial.id,
        accepted=len(rows),
        held=held,
        longest_gap_s=trial.longest_gap_s,
        gap_too_long=trial.gap_too_long,
    )
