"""The trial runner's frequent requests on compiled statements: set up, start and end a trial,
and the session's state, which the tablet polls twice a second.

Through an ORM session each of them held the writers' turn (SQLite's write lock) for 3-9 ms
(benchmarks/profile_robot.py), and every robot's decision waited behind it. Here they run on
the process's kept connection (as the robot's own requests, ``live``), in a transaction their
caller began: the robot session, its participant and their blocks are read once into the rows
of ``server.play.store`` (statements compiled once per dialect), the service's own rules
(``service.start_trial``, ``end_trial``, a silent link's interruption, the pause and the next
block) change those rows as they would change ORM objects, and :meth:`Rows.commit` writes the
columns that changed. The rarer requests (enrolment, the survey, an override, an interruption)
keep the ORM.
"""

from __future__ import annotations

from collections import namedtuple
from datetime import datetime
from types import SimpleNamespace

from sqlalchemy import Connection, bindparam, func, select

from server.errors import Conflict, NotFound
from server.models import Block, Study
from server.play.store import Store, row_class
from server.robot import live, schemas, service
from server.robot.models import RobotSession, Step, Trial

ROBOTS, TRIALS, STEPS = RobotSession.__table__, Trial.__table__, Step.__table__
RobotRow = row_class("RobotRow", ROBOTS, tuple(ROBOTS.c))
TrialRow = row_class("TrialRow", TRIALS, tuple(TRIALS.c))
StepRow = namedtuple("StepRow", [c.name for c in STEPS.c])
STUDIES = Study.__table__

_ROBOT = (
    select(*ROBOTS.c, STUDIES.c.code)
    .join(STUDIES, STUDIES.c.id == ROBOTS.c.study_id)
    .where(ROBOTS.c.id == bindparam("key"))
)
_TRIAL = select(*TRIALS.c).where(TRIALS.c.id == bindparam("key"))
_OPEN = select(*TRIALS.c).where(
    TRIALS.c.session_id == bindparam("key"),
    TRIALS.c.status.in_([bindparam("ready"), bindparam("running")]),
)
_OPEN_KEYS = {"ready": "ready", "running": "running"}
#: The newest trial (attempt) of a block, and of a session among those ended or interrupted:
#: trials are made in order, so the newest has the largest id.
_LAST_OF_BLOCK = select(*TRIALS.c).where(
    TRIALS.c.id
    == select(func.max(TRIALS.c.id)).where(TRIALS.c.block_id == bindparam("key")).scalar_subquery()
)
_LAST_DONE = select(*TRIALS.c).where(
    TRIALS.c.id
    == select(func.max(TRIALS.c.id))
    .where(
        TRIALS.c.session_id == bindparam("key"),
        TRIALS.c.status.in_([bindparam("ended"), bindparam("interrupted")]),
    )
    .scalar_subquery()
)
_ENDED = select(func.count()).where(
    TRIALS.c.block_id == bindparam("key"), TRIALS.c.status == bindparam("ended")
)
_INTERRUPTED = (
    select(TRIALS.c.block_id, func.count())
    .where(TRIALS.c.session_id == bindparam("key"), TRIALS.c.status == bindparam("interrupted"))
    .group_by(TRIALS.c.block_id)
)
_STEPS = select(*STEPS.c).where(STEPS.c.trial_id == bindparam("key")).order_by(STEPS.c.step)
_SESSION_OF_TRIAL = select(TRIALS.c.session_id).where(TRIALS.c.id == bindparam("key"))


class Rows:
    """One trial-runner request's rows: the robot session's, its participant's (with their
    blocks) and the trials it reads; stands in for the ORM session where the service's rules
    only commit, count a trial's steps or get a block."""

    def __init__(self, connection: Connection, session_id: int):
        self.connection = connection
        self.store = Store(connection)
        found = self.store.fetch(_ROBOT, {"key": session_id})
        if not found:
            raise NotFound(f"no robot session {session_id}")
        *values, code = found[0]
        robot = self.store.keep(RobotRow, tuple(values))
        participant = self.store.participant(id=robot.participant_id)
        facts = live.info(connection, session_id)
        self.ctx = service.Context(
            robot, participant, SimpleNamespace(code=code), facts.protocol, facts.grid
        )

    # what the service's rules ask of a session
    def commit(self) -> None:
        """Write what changed and commit; the request goes on in a new transaction."""
        self.finish()
        self.connection.begin()

    def finish(self) -> None:
        """Write what changed and commit: the request's last write."""
        self.store.write()
        self.connection.commit()

    def scalar(self, statement, parameters: dict):
        """A count (``service._DECIDED``)."""
        found = self.store.fetch(statement, parameters)
        return found[0][0] if found else None

    def get(self, model, key: int):
        if model is not Block:
            raise TypeError(f"Rows.get: blocks only, not {model.__name__}")
        return next(b for b in self.ctx.participant.blocks if b.id == key)

    # trials
    def trial(self, query, **parameters) -> TrialRow | None:
        found = self.store.fetch(query, parameters)
        return self.store.keep(TrialRow, found[0]) if found else None

    def open_trial(self) -> TrialRow | None:
        return self.trial(_OPEN, key=self.ctx.robot.id, **_OPEN_KEYS)

    def view(self, trial) -> dict:
        steps = [StepRow(*row) for row in self.store.fetch(_STEPS, {"key": trial.id})]
        return service.view_of(self.ctx, trial, self.get(Block, trial.block_id).position, steps)


def _session_of_trial(connection: Connection, trial_id: int) -> int:
    found = Store(connection).fetch(_SESSION_OF_TRIAL, {"key": trial_id})
    if not found:
        raise NotFound(f"no trial {trial_id}")
    return found[0][0]


def _with_trial(connection: Connection, trial_id: int) -> tuple[Rows, TrialRow]:
    rows = Rows(connection, _session_of_trial(connection, trial_id))
    return rows, rows.trial(_TRIAL, key=trial_id)


def next_trial(connection: Connection, session_id: int, now: datetime) -> dict:
    """The trial to run now (its view): the one set up or running, else the repeat of an
    interrupted one, else the block's next."""
    rows = Rows(connection, session_id)
    ctx = rows.ctx
    service.end_pause_if_over(ctx, now)
    trial = rows.open_trial()
    if trial is not None and not service.interrupt_if_silent(rows, ctx, trial, now):
        view = rows.view(trial)
        rows.finish()
        return view
    if ctx.participant.stage != "play":
        raise Conflict(service.stage_message(ctx))
    block = ctx.block()
    last = rows.trial(_LAST_OF_BLOCK, key=block.id)
    if last is not None and last.status == "interrupted":
        index, attempt, repeat_of = last.index, last.attempt + 1, last.id
    else:
        index = 1 + rows.scalar(_ENDED, {"key": block.id, "ended": "ended"})
        attempt, repeat_of = 1, None
    if index > block.rounds:
        raise Conflict(f"block {block.position} has all its {block.rounds} trials")
    trial = rows.store.insert(
        TrialRow,
        session_id=ctx.robot.id,
        block_id=block.id,
        index=index,
        attempt=attempt,
        repeat_of_id=repeat_of,
        status="ready",
        **service.trial_setup(ctx, block, index),
    )
    ctx.participant.last_seen_at = now
    view = rows.view(trial)
    rows.finish()
    return view


def start(connection: Connection, trial_id: int, now: datetime) -> dict:
    rows, trial = _with_trial(connection, trial_id)
    service.start_trial(rows, rows.ctx, trial, now)
    view = rows.view(trial)
    rows.finish()
    return view


def end(connection: Connection, trial_id: int, body: schemas.EndTrial, now: datetime) -> dict:
    rows, trial = _with_trial(connection, trial_id)
    service.end_trial(rows, rows.ctx, trial, body, now)  # a silent trial's interruption commits
    view = rows.view(trial)
    rows.finish()
    return view


def state(connection: Connection, session_id: int, now: datetime) -> dict:
    """``service.state`` on rows: the pause ended if over, an overdue running trial
    interrupted, then the session as the tablet shows it."""
    rows = Rows(connection, session_id)
    ctx = rows.ctx
    service.end_pause_if_over(ctx, now)
    trial = rows.open_trial()
    if service.interrupt_if_silent(rows, ctx, trial, now):
        trial = None  # interrupted: no trial is open
    last = rows.trial(_LAST_DONE, key=ctx.robot.id, ended="ended", interrupted="interrupted")
    found = rows.store.fetch(_INTERRUPTED, {"key": ctx.robot.id, "interrupted": "interrupted"})
    view = service.state_of(
        ctx,
        now,
        rows.view(trial) if trial is not None else None,
        rows.view(last) if last is not None else None,
        dict(found),
    )
    rows.finish()
    return view
