"""The robot study's logic: enrolment, the trial runner's states, the policy's decisions and the
tracked positions (SPEC §6).

A session's participant meets the protocol's opponents in a counterbalanced order (the web
study's own rule, ``services.assignment``), one block of trials each. A trial is set up
(``ready``: its start position and objective read out), started (``running``: the robot asks
for a decision per grid row and streams positions), then ended (the outcome judged from the
track; the experimenter may override it, and both are kept) or interrupted (the robot link went
silent, or the experimenter stopped it). An interrupted trial counts for nothing: the next
trial is its repeat (same start and objectives, the next attempt), so a block always ends with
its number of complete trials. Everything is in the database as it happens: a restarted server
resumes each session at the trial it was on.

Bad data never makes a decision: a position outside the region, a non-finite number, another
frame or unit, a late or out-of-order time are refused (422) with the field named.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
from sqlalchemy import bindparam, func, select
from sqlalchemy.orm import Session, selectinload

from agents.rules import ACTIONS, COLUMNS, TURNS, action_index, condition, next_column, success
from server.errors import Conflict, NotFound, ServiceError, Unauthorized
from server.models import Block, Participant, Study, SurveyResponse
from server.robot import schemas
from server.robot.geometry import Grid
from server.robot.models import RobotSession, Step, Trial
from server.services.assignment import choose_artefact, choose_block_order, round_setup
from server.services.participants import arrival_and_seed
from server.services.studies import protocol_of
from study_protocol.schema import Protocol


class Invalid(ServiceError):
    """Data the robot sent that no decision may be made on (the message names the field)."""

    status_code = 422


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def robot_protocol(study: Study) -> Protocol:
    protocol = protocol_of(study)
    if not protocol.is_robot:
        raise Conflict(f"study {study.code} is a web study, not an in-person robot study")
    return protocol


# --- enrolment -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Enrolled:
    session: RobotSession
    participant: Participant
    token: str  # the robot's credential for this session: shown once


def enrol(session: Session, study: Study, body: schemas.Enrol, now: datetime) -> Enrolled:
    """A participant who consented, with their demographics, and the robot's session."""
    protocol = robot_protocol(study)
    if not body.consent:
        raise ServiceError("consent: the participant has not consented; nothing is recorded")
    demographics = protocol.demographics
    if not demographics.min_age <= body.age <= demographics.max_age:
        raise ServiceError(
            f"age: {body.age} is outside {demographics.min_age}..{demographics.max_age}"
        )
    if body.gender not in demographics.genders:
        raise ServiceError(f"gender: choose one of {list(demographics.genders)}")
    if study.status != "open":
        raise Conflict(f"study {study.code} is {study.status}: no new sessions")
    arrival, seed = arrival_and_seed(session, study)
    order = choose_block_order(session, study, protocol.blocks.opponents, now, body.simulated)
    participant = Participant(
        public_id="p" + secrets.token_hex(4),
        study=study,
        token_sha256=token_hash(secrets.token_urlsafe(24)),  # no web token: never handed out
        arrival_index=arrival,
        seed=seed,
        stage="play",
        current_block=1,
        block_order=order,
        url_params={},
        consent_at=now,
        last_seen_at=now,
        age=body.age,
        gender=body.gender,
        user_agent="in-person robot session",
        protocol_sha256=study.protocol_sha256,
        simulated=body.simulated,
    )
    session.add(participant)
    for position, opponent in enumerate(order, start=1):
        participant.blocks.append(
            Block(
                position=position,
                opponent=opponent,
                artefact_sha256=choose_artefact(session, study, opponent, now, body.simulated),
                rounds=protocol.blocks.rounds,
                started_at=now if position == 1 else None,
            )
        )
        session.flush()
    token = secrets.token_urlsafe(24)
    robot = RobotSession(
        study_id=study.id,
        participant_id=participant.id,
        token_sha256=token_hash(token),
        created_at=now,
    )
    session.add(robot)
    session.commit()
    return Enrolled(robot, participant, token)


# --- finding things --------------------------------------------------------------------------


@dataclass
class Context:
    """A session with what its requests read: the participant, study, protocol and grid."""

    robot: RobotSession
    participant: Participant
    study: Study
    protocol: Protocol
    grid: Grid

    def block(self, position: int | None = None) -> Block:
        position = self.participant.current_block if position is None else position
        return next(b for b in self.participant.blocks if b.position == position)


def _context(session: Session, robot: RobotSession) -> Context:
    participant = session.get(Participant, robot.participant_id)
    study = session.get(Study, robot.study_id)
    protocol = robot_protocol(study)
    return Context(robot, participant, study, protocol, Grid(protocol.robot.region))


def _with_context(trial: bool = False):
    """A select of the robot session (after its trial, with ``trial``), its participant (their
    blocks loaded too) and study: one round of reads where ``session.get`` took one each (the
    trial runner's requests hold the write lock that every robot's decision waits for)."""
    query = select(RobotSession)
    if trial:
        query = select(Trial, RobotSession).join(RobotSession, RobotSession.id == Trial.session_id)
    return (
        query.add_columns(Participant, Study)
        .join(Participant, Participant.id == RobotSession.participant_id)
        .join(Study, Study.id == RobotSession.study_id)
        .options(selectinload(Participant.blocks))
    )


# Built once (with bound parameters): building a select and its cache key cost as much as
# running it.
_BY_ID = _with_context().where(RobotSession.id == bindparam("id"))
_BY_TRIAL = _with_context(trial=True).where(Trial.id == bindparam("id"))
_OPEN = select(Trial).where(
    Trial.session_id == bindparam("session"), Trial.status.in_(("ready", "running"))
)
_DECIDED = select(func.count()).where(Step.trial_id == bindparam("trial"))
_STEPS = select(Step).where(Step.trial_id == bindparam("trial")).order_by(Step.step)


def _made(robot: RobotSession, participant: Participant, study: Study) -> Context:
    protocol = robot_protocol(study)
    return Context(robot, participant, study, protocol, Grid(protocol.robot.region))


def by_id(session: Session, session_id: int) -> Context:
    row = session.execute(_BY_ID, {"id": session_id}).one_or_none()
    if row is None:
        raise NotFound(f"no robot session {session_id}")
    return _made(*row)


def by_robot_token(session: Session, session_id: int, token: str | None) -> Context:
    """The session whose robot credential this is (401 for none or another's)."""
    if not token:
        raise Unauthorized("missing robot token (Authorization: Bearer <the session's token>)")
    robot = session.get(RobotSession, session_id)
    if robot is None or not hmac.compare_digest(robot.token_sha256, token_hash(token)):
        raise Unauthorized(f"not the robot token of session {session_id}")
    return _context(session, robot)


def sessions_of(session: Session, study: Study) -> list[RobotSession]:
    return list(
        session.scalars(
            select(RobotSession).where(RobotSession.study_id == study.id).order_by(RobotSession.id)
        )
    )


def _trial(session: Session, ctx: Context, trial_id: int) -> Trial:
    trial = session.get(Trial, trial_id)
    if trial is None or trial.session_id != ctx.robot.id:
        raise NotFound(f"no trial {trial_id} in robot session {ctx.robot.id}")
    return trial


def trial_by_id(session: Session, trial_id: int) -> tuple[Context, Trial]:
    row = session.execute(_BY_TRIAL, {"id": trial_id}).one_or_none()
    if row is None:
        raise NotFound(f"no trial {trial_id}")
    trial, *context = row
    return _made(*context), trial


def _open_trial(session: Session, ctx: Context) -> Trial | None:
    return session.scalar(_OPEN, {"session": ctx.robot.id})


# --- the robot link --------------------------------------------------------------------------


def link_state(ctx: Context, now: datetime) -> tuple[str, float | None]:
    """(never | connected | silent, seconds since the robot's last message)."""
    seen = ctx.robot.link_seen_at
    if seen is None:
        return "never", None
    ago = (now - seen).total_seconds()
    return ("connected" if ago <= ctx.protocol.robot.link_timeout_seconds else "silent"), ago


def interrupt_if_silent(session: Session, ctx: Context, trial: Trial | None, now: datetime) -> bool:
    """A running trial whose robot has been silent past the protocol's link timeout is
    interrupted (its steps and track stay, marked; it counts for nothing). True if it was."""
    if trial is None or trial.status != "running":
        return False
    last = max(filter(None, (ctx.robot.link_seen_at, trial.started_at)))
    silent = (now - last).total_seconds()
    if silent <= ctx.protocol.robot.link_timeout_seconds:
        return False
    trial.status = "interrupted"
    trial.interrupted_reason = "link_lost"
    trial.ended_at = now
    session.commit()
    return True


# --- the trial runner ------------------------------------------------------------------------


def trial_setup(ctx: Context, block: Block, index: int) -> dict:
    """A trial's objectives and start columns, drawn from the participant's seed (the same for
    every attempt at it)."""
    mine, theirs, _, _ = round_setup(
        ctx.participant.seed, block.position, index, ctx.protocol.blocks.objective_group
    )
    rng = np.random.default_rng([ctx.participant.seed, block.position, index, 7])
    starts = ctx.protocol.robot.start_positions
    own = int(starts[int(rng.integers(len(starts)))])
    robot_start = ctx.protocol.robot.robot_start
    theirs_start = int(rng.integers(COLUMNS)) if robot_start == "random" else int(robot_start)
    return {
        "participant_objective": mine,
        "opponent_objective": theirs,
        "condition": condition(mine, theirs),
        "participant_start": own,
        "opponent_start": theirs_start,
    }


def end_pause_if_over(ctx: Context, now: datetime) -> None:
    until = ctx.robot.pause_until
    if ctx.participant.stage == "pause" and until is not None and until <= now:
        end_pause(ctx, now)


def end_pause(ctx: Context, now: datetime) -> None:
    """The next block begins (the pause over, or ended early by the experimenter)."""
    if ctx.participant.stage != "pause":
        raise Conflict(f"the session is at {ctx.participant.stage}, not in a pause")
    ctx.participant.stage = "play"
    ctx.robot.pause_until = None
    ctx.block().started_at = now


def stage_message(ctx: Context) -> str:
    stage = ctx.participant.stage
    if stage == "survey":
        return f"block {ctx.participant.current_block} is over: its survey comes first"
    if stage == "pause":
        until = ctx.robot.pause_until
        return f"the pause between blocks lasts until {until.isoformat(timespec='seconds')}"
    return f"the session is {stage}"


def start_trial(session: Session, ctx: Context, trial: Trial, now: datetime) -> Trial:
    if trial.status == "running":
        return trial  # a retried start
    if trial.status != "ready":
        raise Conflict(f"trial {trial.id} is {trial.status}; only a trial set up can start")
    trial.status = "running"
    trial.started_at = now
    ctx.participant.last_seen_at = now
    session.commit()
    return trial


def interrupt(session: Session, ctx: Context, trial: Trial, reason: str, now: datetime) -> Trial:
    if trial.status == "interrupted":
        return trial
    if trial.status not in ("ready", "running"):
        raise Conflict(f"trial {trial.id} is {trial.status}: it cannot be interrupted")
    trial.status = "interrupted"
    trial.interrupted_reason = reason
    trial.ended_at = now
    session.commit()
    return trial


def judge(ctx: Context, trial: Trial) -> str:
    """meet or pass from the newest positions, by the protocol's meet rule."""
    rule = ctx.protocol.robot.meet
    human = (trial.human_lateral_m, trial.human_long_m)
    robot = (trial.robot_lateral_m, trial.robot_long_m)
    if rule.rule == "lateral_distance":
        return "meet" if abs(human[0] - robot[0]) <= rule.lateral_threshold_m else "pass"
    same = ctx.grid.cell(*human).column == ctx.grid.cell(*robot).column
    return "meet" if same else "pass"


def _score(block: Block, trial: Trial, sign: int) -> None:
    block.participant_score += sign * bool(trial.participant_success)
    block.opponent_score += sign * bool(trial.opponent_success)


def _set_outcome(trial: Trial, outcome: str) -> None:
    trial.final_outcome = outcome
    trial.participant_success = success(trial.participant_objective, outcome)
    trial.opponent_success = success(trial.opponent_objective, outcome)


def end_trial(
    session: Session, ctx: Context, trial: Trial, body: schemas.EndTrial, now: datetime
) -> Trial:
    """Judge the outcome from the track (the final positions given, or the newest streamed)."""
    if trial.status == "ended":
        return trial  # a retried end
    if interrupt_if_silent(session, ctx, trial, now):
        raise Conflict(f"trial {trial.id} was interrupted: the robot link went silent")
    if trial.status != "running":
        raise Conflict(f"trial {trial.id} is {trial.status}; only a running trial ends")
    decided = session.scalar(_DECIDED, {"trial": trial.id})
    if decided < TURNS:
        raise Conflict(
            f"trial {trial.id} has {decided} of its {TURNS} decisions: the robot has not "
            "reached the finish line (interrupt it to repeat it)"
        )
    if body.positions is not None:
        _check_frame(ctx, body.frame or "", body.unit, "")
        human, robot = _checked(ctx, body.positions, "positions.")
        _check_time(ctx, trial, body.positions.t, "positions.t")
        _apply(ctx, trial, body.positions.t, human, robot)
    if trial.human_lateral_m is None:
        raise Conflict(f"trial {trial.id}: the participant was never tracked; interrupt it")
    block = session.get(Block, trial.block_id)
    trial.judged_outcome = judge(ctx, trial)
    _set_outcome(trial, trial.judged_outcome)
    trial.status = "ended"
    trial.ended_at = now
    block.rounds_played += 1
    _score(block, trial, +1)
    ctx.participant.last_seen_at = now
    if block.rounds_played >= block.rounds:
        block.finished_at = now
        if ctx.protocol.robot.survey_after_each_block:
            ctx.participant.stage = "survey"
        else:
            _next_block(ctx, now)
    session.commit()
    return trial


def override(
    session: Session, ctx: Context, trial: Trial, body: schemas.Outcome, now: datetime
) -> Trial:
    """The final outcome set by the experimenter; the judged one stays beside it."""
    if trial.status != "ended":
        raise Conflict(f"trial {trial.id} is {trial.status}: only an ended trial has an outcome")
    if body.outcome == trial.final_outcome:
        return trial
    block = session.get(Block, trial.block_id)
    _score(block, trial, -1)
    _set_outcome(trial, body.outcome)
    _score(block, trial, +1)
    trial.overridden_by = body.by if body.outcome != trial.judged_outcome else None
    trial.overridden_at = now
    session.commit()
    return trial


def _next_block(ctx: Context, now: datetime) -> None:
    last = max(b.position for b in ctx.participant.blocks)
    if ctx.participant.current_block >= last:
        ctx.participant.stage = "complete"
        ctx.participant.completed_at = now
        return
    ctx.participant.current_block += 1
    minutes = ctx.protocol.robot.pause_between_blocks_minutes
    if minutes > 0:
        ctx.participant.stage = "pause"
        ctx.robot.pause_until = now + timedelta(minutes=minutes)
    else:
        ctx.participant.stage = "play"
        ctx.block().started_at = now


def record_survey(session: Session, ctx: Context, body: schemas.Survey, now: datetime) -> None:
    if ctx.participant.stage != "survey":
        raise Conflict(f"no survey is open: {stage_message(ctx)}")
    if body.block != ctx.participant.current_block:
        raise Conflict(
            f"the survey open is about block {ctx.participant.current_block}, not {body.block}"
        )
    items = [i.key for i in ctx.protocol.survey.items]
    if sorted(body.responses) != sorted(items):
        raise ServiceError(f"responses: answer exactly these items: {items}")
    block = ctx.block()
    for item in items:
        session.add(
            SurveyResponse(
                participant_id=ctx.participant.id,
                block_id=block.id,
                item=item,
                response=body.responses[item],
                submitted_at=now,
            )
        )
    _next_block(ctx, now)
    session.commit()


# --- positions -------------------------------------------------------------------------------


def _check_frame(ctx: Context, frame: str, unit: str, prefix: str) -> None:
    if unit != "m":
        raise Invalid(f"{prefix}unit: positions are in metres ('m'), not {unit!r}")
    want = ctx.protocol.robot.region.frame
    if frame != want:
        raise Invalid(
            f"{prefix}frame: positions must be in this study's frame {want!r}, not {frame!r}"
        )


def _region_point(ctx: Context, point, field: str) -> tuple[float, float]:
    lateral, long = ctx.grid.to_region(point.x, point.y)
    outside = ctx.grid.outside_by(lateral, long)
    if outside > ctx.protocol.robot.region.tolerance_m:
        raise Invalid(
            f"{field}: ({point.x:g}, {point.y:g}) lies {outside:.2f} m outside the region "
            f"({ctx.protocol.robot.region.width_m:g} x {ctx.protocol.robot.region.length_m:g} m,"
            f" tolerance {ctx.protocol.robot.region.tolerance_m:g} m)"
        )
    return lateral, long


def _checked(ctx: Context, positions: schemas.Positions, prefix: str):
    human = None
    if positions.human is not None:
        human = _region_point(ctx, positions.human, f"{prefix}human")
    return human, _region_point(ctx, positions.robot, f"{prefix}robot")


def _check_time(ctx: Context, trial: Trial, t: float, field: str) -> None:
    """Refuse a time older than the trial's newest position by more than the protocol allows."""
    last = trial.last_t
    late = ctx.protocol.robot.late_after_seconds
    if last is not None and t < last - late:
        raise Invalid(
            f"{field}: {t:g} s is {last - t:.3f} s older than the newest position ({last:g} s);"
            f" positions more than {late:g} s late are refused"
        )


def _apply(ctx: Context, trial: Trial, t: float, human, robot) -> bool:
    """The trial's newest positions; a participant not seen keeps the last position (held,
    counted) and the gap is measured. True if the position was held."""
    held = human is None
    seen = trial.human_seen_t
    # a gap is the time the participant was not seen: from the last sighting to this held
    # position, or to this sighting after held ones (sparse positions are no gap)
    in_gap = held or (seen is not None and trial.last_t is not None and seen < trial.last_t)
    gap = t - seen if in_gap and seen is not None else 0.0
    if held:
        trial.held_positions += 1
    else:
        trial.human_lateral_m, trial.human_long_m = human
        trial.human_seen_t = t
    trial.longest_gap_s = max(trial.longest_gap_s or 0.0, gap)
    if trial.longest_gap_s > ctx.protocol.robot.max_gap_seconds:
        trial.gap_too_long = True
    trial.robot_lateral_m, trial.robot_long_m = robot
    trial.last_t = t if trial.last_t is None else max(trial.last_t, t)
    return held


# --- decisions -------------------------------------------------------------------------------


def _answer(ctx: Context, step: Step, repeated: bool) -> schemas.Decision:
    next_row = step.robot_row + 1
    column = next_column(step.robot_column, action_index(step.action))
    return schemas.Decision(
        trial=step.trial_id,
        step=step.step,
        action=step.action,
        waypoint=schemas.Point(x=step.waypoint_x_m, y=step.waypoint_y_m),
        waypoint_cell=schemas.Cell(column=column, row=next_row),
        probabilities=schemas.Probabilities(
            left=step.p_left, straight=step.p_straight, right=step.p_right
        ),
        te=step.te,
        robot_cell=schemas.Cell(column=step.robot_column, row=step.robot_row),
        human_cell=schemas.Cell(column=step.human_column, row=step.human_row),
        ideal_human_row=step.ideal_human_row,
        human_held=step.human_held,
        repeated=repeated,
    )


# --- what the tablet and the robot read ------------------------------------------------------


def _positions(ctx: Context, trial: Trial) -> dict:
    out = {}
    for who in ("human", "robot"):
        lateral = getattr(trial, f"{who}_lateral_m")
        long = getattr(trial, f"{who}_long_m")
        if lateral is None:
            out[who] = None
            continue
        cell = ctx.grid.cell(lateral, long)
        x, y = ctx.grid.to_frame(lateral, long)
        out[who] = {
            "x": round(x, 3),
            "y": round(y, 3),
            "lateral_m": round(lateral, 3),
            "long_m": round(long, 3),
            "column": cell.column,
            "row": cell.row,
        }
    return out


def trial_view(session: Session, ctx: Context, trial: Trial) -> dict:
    steps = session.scalars(_STEPS, {"trial": trial.id})
    return view_of(ctx, trial, session.get(Block, trial.block_id).position, steps)


def view_of(ctx: Context, trial, block_position: int, steps) -> dict:
    """The trial as the tablet shows it (``trial`` and ``steps``: ORM objects or rows)."""
    start = ctx.grid.to_frame(*ctx.grid.centre(trial.opponent_start, 0))
    return {
        "id": trial.id,
        "block": block_position,
        "index": trial.index,
        "attempt": trial.attempt,
        "repeat_of": trial.repeat_of_id,
        "status": trial.status,
        "start_position": trial.participant_start,
        "objective": trial.participant_objective,
        "robot_objective": trial.opponent_objective,
        "condition": trial.condition,
        "robot_start": {"column": trial.opponent_start, "x": start[0], "y": start[1]},
        "judged_outcome": trial.judged_outcome,
        "final_outcome": trial.final_outcome,
        "overridden_by": trial.overridden_by,
        "success": trial.participant_success,
        "interrupted_reason": trial.interrupted_reason,
        "held_positions": trial.held_positions,
        "longest_gap_s": round(trial.longest_gap_s or 0.0, 3),
        "gap_too_long": trial.gap_too_long,
        "positions": _positions(ctx, trial),
        "steps": [
            {
                "step": s.step,
                "action": s.action,
                "robot": [s.robot_column, s.robot_row],
                "human": [s.human_column, s.human_row],
                "human_held": s.human_held,
                "te": s.te,
            }
            for s in steps
        ],
    }


def state(session: Session, ctx: Context, now: datetime) -> dict:
    """The session as the tablet shows it (an overdue running trial is interrupted first)."""
    end_pause_if_over(ctx, now)
    trial = _open_trial(session, ctx)
    interrupt_if_silent(session, ctx, trial, now)
    session.commit()
    trial = _open_trial(session, ctx)
    last = session.scalar(
        select(Trial)
        .where(Trial.session_id == ctx.robot.id, Trial.status.in_(("ended", "interrupted")))
        .order_by(Trial.id.desc())
        .limit(1)
    )
    interrupted = {
        block.id: session.scalar(
            select(func.count()).where(Trial.block_id == block.id, Trial.status == "interrupted")
        )
        for block in ctx.participant.blocks
    }
    return state_of(
        ctx,
        now,
        trial_view(session, ctx, trial) if trial is not None else None,
        trial_view(session, ctx, last) if last is not None else None,
        interrupted,
    )


def state_of(ctx: Context, now: datetime, trial: dict | None, last: dict | None,
             interrupted: dict[int, int]) -> dict:  # fmt: skip
    """The tablet's view of the session: the trial set up or running and the last one ended
    or interrupted (their views), and each block's interrupted trials (by block id)."""
    link, ago = link_state(ctx, now)
    blocks = [
        {
            "position": block.position,
            "opponent": block.opponent,
            "trials": block.rounds,
            "ended": block.rounds_played,
            "interrupted": interrupted.get(block.id, 0),
            "score": block.participant_score,
        }
        for block in sorted(ctx.participant.blocks, key=lambda b: b.position)
    ]
    p = ctx.participant
    region = ctx.protocol.robot.region
    return {
        "session": ctx.robot.id,
        "study": ctx.study.code,
        "participant_id": p.public_id,
        "stage": p.stage,
        "current_block": p.current_block,
        "blocks": blocks,
        "trial": trial,
        "last_trial": last,
        "link": {"state": link, "seconds_since": None if ago is None else round(ago, 1)},
        "pause_until": ctx.robot.pause_until.isoformat() if ctx.robot.pause_until else None,
        "survey": (
            {
                "block": p.current_block,
                "scale": [ctx.protocol.survey.scale_min_label, ctx.protocol.survey.scale_max_label],
                "items": [{"key": i.key, "text": i.text} for i in ctx.protocol.survey.items],
            }
            if p.stage == "survey"
            else None
        ),
        "region": {
            "width_m": region.width_m,
            "length_m": region.length_m,
            "frame": region.frame,
            "rows": region.rows,
            "columns": region.columns,
        },
        "actions": list(ACTIONS),
    }


def robot_view(session: Session, ctx: Context, now: datetime) -> dict:
    """What the robot polls: the trial it runs now (if any) and where it starts; the poll is a
    message of the link too."""
    ctx.robot.link_seen_at = now
    trial = _open_trial(session, ctx)
    if trial is not None:
        interrupt_if_silent(session, ctx, trial, now)
    session.commit()
    trial = _open_trial(session, ctx)
    region = ctx.protocol.robot.region
    view = {
        "session": ctx.robot.id,
        "stage": ctx.participant.stage,
        "frame": region.frame,
        "unit": "m",
        "stream_hz": ctx.protocol.robot.stream_hz,
        "pace_mps": ctx.protocol.robot.pace_mps,
        "region": region.model_dump(mode="json"),
        "trial": None,
    }
    if trial is not None:
        decided = session.scalar(_DECIDED, {"trial": trial.id})
        start = ctx.grid.to_frame(*ctx.grid.centre(trial.opponent_start, 0))
        view["trial"] = {
            "id": trial.id,
            "status": trial.status,
            "next_step": decided,
            "start": {"x": start[0], "y": start[1], "column": trial.opponent_start},
        }
    return view
