"""The robot study's routes.

- ``/api/robot/sessions/{id}/...``: the robot's, with the session's own bearer token (made at
  enrolment, shown once; never the experimenter's): its current trial, a decision per grid
  row, the tracked positions (a batch over HTTP, or a 10-20 Hz stream over a WebSocket).
- ``/api/admin/robot/...``: the trial runner's (the experimenter's tablet), behind the
  experimenter token like the rest of ``/api/admin/``.
"""

from __future__ import annotations

import json
import time
from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Header, Path, Query, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from server.deps import DatabaseDep, NowDep, PoolDep
from server.errors import ServiceError
from server.robot import live, schemas, service, tablet
from server.security import bearer
from server.services.studies import protocol_of, study_by_code

robot = APIRouter(prefix="/api/robot", tags=["robot"])
runner = APIRouter(prefix="/api/admin/robot", tags=["robot trial runner"])

Authorization = Annotated[str | None, Header()]
#: A session's or trial's id: a database row id, an INTEGER (at most 2**31 - 1 on PostgreSQL,
#: 2**63 - 1 on SQLite); a larger number was a 500.
RowId = Annotated[int, Path(ge=1, le=2**31 - 1)]


# --- the robot's ------------------------------------------------------------------------------


@robot.get("/sessions/{session_id}")
async def robot_session(
    session_id: RowId, db: DatabaseDep, now: NowDep, authorization: Authorization = None
) -> dict:
    """The trial the robot runs now (its start cell in the frame) and the stream's settings."""

    def work(session):
        ctx = service.by_robot_token(session, session_id, bearer(authorization))
        return service.robot_view(session, ctx, now)

    return await db.run(work)


@robot.post("/sessions/{session_id}/decisions", response_model=schemas.Decision)
async def decision(
    session_id: RowId,
    body: schemas.DecisionRequest,
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
    authorization: Authorization = None,
) -> schemas.Decision:
    """The policy's action at the robot's grid step, the next waypoint in metres, the policy's
    probabilities and TE. Idempotent per (trial, step)."""
    token = bearer(authorization)
    return await db.offload(lambda: _live(db, live.decide, pool, session_id, token, body, now))


@robot.post("/sessions/{session_id}/track", response_model=schemas.TrackAccepted)
async def track(
    session_id: RowId,
    body: schemas.TrackRequest,
    db: DatabaseDep,
    now: NowDep,
    authorization: Authorization = None,
) -> schemas.TrackAccepted:
    """Tracked positions (the participant's may be null: a tracker dropout, the last one held)."""
    token = bearer(authorization)
    return await db.offload(lambda: _live(db, live.track, session_id, token, body, now))


def _live(db, work, *args):
    """``work(connection, *args)`` in a transaction of its own on the kept connection (the
    work commits; what it did not is rolled back)."""
    with db.connection() as connection:
        connection.begin()
        return work(connection, *args)


def _problem(error: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in error.errors())


@robot.websocket("/sessions/{session_id}/stream")
async def stream(websocket: WebSocket, session_id: RowId, token: str | None = Query(None)):
    """The position stream: one JSON message per sample, ``{"type": "track", "trial", "frame",
    "unit", "t", "human", "robot"}``, or a decision request ``{"type": "decision", ...}`` (the
    body of POST .../decisions). Each gets an answer: ``{"type": "ack", "t"}``, the decision,
    or ``{"type": "error", "status", "detail"}`` naming the field, each with ``server_ms`` (the
    server's own time); bad data never closes it."""
    app = websocket.app
    db, pool = app.state.sessions, app.state.pool
    token = token or bearer(websocket.headers.get("authorization"))

    def authorise(session):
        service.by_robot_token(session, session_id, token)

    try:
        await db.run(authorise)
    except ServiceError as error:
        await websocket.close(code=4401, reason=error.message[:120])
        return
    await websocket.accept()
    while True:
        try:
            text = await websocket.receive_text()
        except WebSocketDisconnect:
            return
        now = _now(app)
        started = time.perf_counter()
        try:
            answer = await db.offload(
                lambda text=text, now=now: _live(db, _message, pool, session_id, token, text, now)
            )
        except ServiceError as error:
            answer = {"type": "error", "status": error.status_code, "detail": error.message}
        answer["server_ms"] = round(1e3 * (time.perf_counter() - started), 3)
        await websocket.send_text(json.dumps(answer))


def _now(app) -> datetime:
    """The time of a stream message: the app's clock (``app.state.clock``, as ``get_now``)."""
    return app.state.clock()


def parse_message(text: str):
    """A stream message as ("decision" | "track", its checked body)."""
    try:
        message = json.loads(text)
    except json.JSONDecodeError as error:
        raise service.Invalid(f"message: not JSON ({error.msg})") from None
    if not isinstance(message, dict):
        raise service.Invalid("message: send a JSON object")
    kind = message.pop("type", None)
    try:
        if kind == "decision":
            return kind, schemas.DecisionRequest.model_validate(message)
        if kind == "track":
            batch = {key: message.pop(key) for key in ("trial", "frame", "unit") if key in message}
            return kind, schemas.TrackRequest.model_validate({**batch, "samples": [message]})
    except ValidationError as error:
        raise service.Invalid(_problem(error).replace("samples.0.", "")) from None
    raise service.Invalid(f"type: 'track' or 'decision', not {kind!r}")


def _message(connection, pool, session_id: int, token: str | None, text: str, now: datetime):
    kind, body = parse_message(text)
    if kind == "decision":
        decision = live.decide(connection, pool, session_id, token, body, now)
        return {"type": "decision", **decision.model_dump()}
    try:
        accepted = live.track(connection, session_id, token, body, now)
    except service.Invalid as error:  # a stream message is one sample: name its own field
        raise service.Invalid(error.message.removeprefix("samples.0.")) from None
    return {"type": "ack", "t": body.samples[0].t, **accepted.model_dump()}


# --- the trial runner's -----------------------------------------------------------------------


def _study(session, code: str):
    study = study_by_code(session, code)
    service.robot_protocol(study)
    return study


@runner.get("/studies")
def robot_studies(db: DatabaseDep) -> list[dict]:
    """The robot studies, newest first."""
    from server.services.studies import list_studies

    with db.read() as session:
        return [
            {"code": s.code, "name": s.name, "status": s.status}
            for s in list_studies(session)
            if protocol_of(s).is_robot
        ]


@runner.get("/studies/{code}")
def robot_study(code: str, db: DatabaseDep) -> dict:
    """What the tablet shows: the texts filled in, the demographics asked, the survey."""
    with db.read() as session:
        study = _study(session, code)
    p = protocol_of(study)
    texts = p.shown_texts
    return {
        "code": study.code,
        "name": study.name,
        "status": study.status,
        "texts": {"title": texts.title, "consent": texts.consent,
                  "instructions": texts.instructions, "debrief": texts.debrief},
        "demographics": {"min_age": p.demographics.min_age, "max_age": p.demographics.max_age,
                         "genders": list(p.demographics.genders)},
        "trials_per_block": p.blocks.rounds,
        "opponents": list(p.blocks.opponents),
        "stream_hz": p.robot.stream_hz,
    }  # fmt: skip


@runner.post("/studies/{code}/sessions", status_code=201)
def enrol(code: str, body: schemas.Enrol, db: DatabaseDep, now: NowDep) -> dict:
    """A participant who consented on the tablet, and the robot's session for them: the
    robot's token is in this answer only."""
    with db() as session:
        enrolled = service.enrol(session, _study(session, code), body, now)
        ctx = service.by_id(session, enrolled.session.id)
        return {"robot_token": enrolled.token, **service.state(session, ctx, now)}


@runner.get("/studies/{code}/sessions")
def sessions(code: str, db: DatabaseDep, now: NowDep) -> list[dict]:
    """Every session of the study with its stage (a restarted tablet picks its own again)."""
    with db() as session:
        out = []
        for robot_session in service.sessions_of(session, _study(session, code)):
            ctx = service.by_id(session, robot_session.id)
            link, _ = service.link_state(ctx, now)
            out.append(
                {
                    "session": robot_session.id,
                    "participant_id": ctx.participant.public_id,
                    "stage": ctx.participant.stage,
                    "current_block": ctx.participant.current_block,
                    "simulated": ctx.participant.simulated,
                    "link": link,
                }
            )
        return out


# The tablet's frequent requests (its poll, set up, start, end) run as the robot's do, on the
# kept connection with compiled statements (server.robot.tablet): through the ORM each held
# the write lock every robot's decision waits for for 3-9 ms.


@runner.get("/sessions/{session_id}")
async def session_state(session_id: RowId, db: DatabaseDep, now: NowDep) -> dict:
    """The session as the tablet shows it (polled twice a second)."""
    return await db.offload(lambda: _live(db, tablet.state, session_id, now))


@runner.post("/sessions/{session_id}/trials")
async def next_trial(session_id: RowId, db: DatabaseDep, now: NowDep) -> dict:
    """The trial to run now, set up (start position and objective to read out): the open one,
    the repeat of an interrupted one, or the block's next."""
    return await db.offload(lambda: _live(db, tablet.next_trial, session_id, now))


@runner.post("/sessions/{session_id}/pause/end")
def end_pause(session_id: RowId, db: DatabaseDep, now: NowDep) -> dict:
    with db() as session:
        ctx = service.by_id(session, session_id)
        service.end_pause(ctx, now)
        session.commit()
        return service.state(session, ctx, now)


@runner.post("/sessions/{session_id}/survey")
def survey(session_id: RowId, body: schemas.Survey, db: DatabaseDep, now: NowDep) -> dict:
    with db() as session:
        ctx = service.by_id(session, session_id)
        service.record_survey(session, ctx, body, now)
        return service.state(session, ctx, now)


@runner.post("/trials/{trial_id}/start")
async def start(trial_id: RowId, db: DatabaseDep, now: NowDep) -> dict:
    return await db.offload(lambda: _live(db, tablet.start, trial_id, now))


@runner.post("/trials/{trial_id}/end")
async def end(
    trial_id: RowId, db: DatabaseDep, now: NowDep, body: schemas.EndTrial | None = None
) -> dict:
    """End a trial: the outcome judged from the track (both judged and final kept)."""
    body = body or schemas.EndTrial()
    return await db.offload(lambda: _live(db, tablet.end, trial_id, body, now))


@runner.post("/trials/{trial_id}/outcome")
def outcome(trial_id: RowId, body: schemas.Outcome, db: DatabaseDep, now: NowDep) -> dict:
    """The one-tap override: the final outcome, with who set it."""
    with db() as session:
        ctx, trial = service.trial_by_id(session, trial_id)
        return service.trial_view(session, ctx, service.override(session, ctx, trial, body, now))


@runner.post("/trials/{trial_id}/interrupt")
def interrupt(
    trial_id: RowId, db: DatabaseDep, now: NowDep, body: schemas.Interrupt | None = None
) -> dict:
    """Stop a trial: it counts for nothing, and the next trial repeats it."""
    with db() as session:
        ctx, trial = service.trial_by_id(session, trial_id)
        reason = (body or schemas.Interrupt()).reason
        return service.trial_view(session, ctx, service.interrupt(session, ctx, trial, reason, now))


def mount(app, responses: dict) -> None:
    """The robot's and the trial runner's routes on the app (server.app's one line)."""
    for router in (robot, runner):
        app.include_router(router, responses=responses)
