"""The participant's routes once enrolled: the state, the pages, the game.

Each route is FastAPI's plain way: the ``Request`` in, a ``Response`` out (no dependency:
solving even one, the time, cost a move 20 µs). The body is validated from its JSON in one step
(``Model.model_validate_json``; a bad one is the same 422 as any route's), the work runs in the
participant's unit of work (:func:`server.play.unit.run`), and the answer's model is encoded
once (``model_dump_json``). FastAPI's usual way (the body parsed to Python, then validated, the
returned model validated again before it is encoded, a dependency per argument) was a fifth of
a move's server time. The OpenAPI schema still names the body, the token and the answer
(``openapi_extra``, ``response_model``), so clients and the fuzzer see what is served.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from typing import TypeVar

from fastapi import APIRouter, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError

from agents.rules import TURNS
from server import schemas
from server.errors import Conflict
from server.play import machine, unit, views
from server.security import bearer
from server.services.studies import close_when_full

router = APIRouter(prefix="/api")

#: The participant's bearer token, as the schema names it.
_TOKEN = {
    "name": "authorization",
    "in": "header",
    "required": False,
    "schema": {"type": "string"},
    "description": "Bearer <the participant's token>",
}


def documented(body: type[BaseModel] | None = None) -> dict:
    """The OpenAPI of what a route reads itself: the token header, and the body's model."""
    extra: dict = {"parameters": [_TOKEN]}
    if body is not None:
        schema = body.model_json_schema(ref_template="#/components/schemas/{model}")
        extra["requestBody"] = {
            "required": True,
            "content": {"application/json": {"schema": schema}},
        }
    return extra


M = TypeVar("M", bound=BaseModel)
T = TypeVar("T")


def parsed(model: type[M], body: bytes) -> M:
    """The body validated from its JSON; a 422 as FastAPI gives (``body.<field>: ...``)."""
    try:
        return model.model_validate_json(body)
    except ValidationError as error:
        errors = [{"loc": ("body", *e["loc"]), "msg": e["msg"], "type": e["type"]}
                  for e in error.errors(include_url=False)]  # fmt: skip
        raise RequestValidationError(errors) from None


async def answer(request: Request, work: Callable[[unit.Unit], BaseModel]) -> Response:
    """``work`` in the unit of work of the request's participant at the app's time
    (``app.state.clock``), its answer encoded."""
    result = await _in_unit(request, work)
    return Response(result.model_dump_json(), media_type="application/json")


async def _in_unit(request: Request, work: Callable[[unit.Unit], T]) -> T:
    """``work`` in the participant's unit of work; once committed, the held lobby waits of
    those it paired are woken."""
    state = request.app.state
    token = bearer(request.headers.get("authorization"))
    woken: list[int] = []

    def noting(u: unit.Unit):
        result = work(u)
        woken.extend(u.woken)
        return result

    result = await unit.run(state.sessions, state.pool, token, state.clock(), noting)
    if woken:
        lobby_waits(request.app).wake(woken)
    return result


class LobbyWaits:
    """The lobby waits held by this process's requests, by participant id: a request of this
    process that pairs one wakes it at once (another worker's pairing is seen at the held
    request's next look, within :data:`LOBBY_STEP_SECONDS`)."""

    def __init__(self):
        self._events: dict[int, set[asyncio.Event]] = {}

    @contextmanager
    def holding(self, participant_id: int) -> Iterator[asyncio.Event]:
        event = asyncio.Event()
        held = self._events.setdefault(participant_id, set())
        held.add(event)
        try:
            yield event
        finally:
            held.discard(event)
            if not held:
                del self._events[participant_id]

    def wake(self, participant_ids) -> None:
        for participant_id in participant_ids:
            for event in self._events.get(participant_id, ()):
                event.set()


def lobby_waits(app) -> LobbyWaits:
    waits = getattr(app.state, "lobby_waits", None)
    if waits is None:
        waits = app.state.lobby_waits = LobbyWaits()
    return waits


#: The longest a lobby request is held, and how often meanwhile it looks (keeping the seat).
LOBBY_HOLD_MAX_SECONDS = 25.0
LOBBY_STEP_SECONDS = 1.0


# -- the game ----------------------------------------------------------------------------------


@router.get("/game", tags=["game"], response_model=schemas.GameView, openapi_extra=documented())
async def read_game(request: Request) -> Response:
    def work(u: unit.Unit):
        machine.advance(u)
        if u.participant.stage != "play":
            raise Conflict(f"the participant is at {u.participant.stage}, not playing")
        return views.game_view(u)

    return await answer(request, work)


@router.post(
    "/game/start",
    tags=["game"],
    response_model=schemas.ParticipantState,
    openapi_extra=documented(),
)
async def start_block(request: Request) -> Response:
    def work(u: unit.Unit):
        machine.start_block(u)
        return views.participant_state(u)

    return await answer(request, work)


@router.get(
    "/game/lobby",
    tags=["game"],
    response_model=schemas.ParticipantState,
    openapi_extra=documented(),
)
async def wait_in_lobby(
    request: Request,
    wait: float = Query(
        20.0,
        ge=0,
        le=LOBBY_HOLD_MAX_SECONDS,
        description="hold the answer up to this many seconds while the participant waits",
    ),
) -> Response:
    """Wait in a human block's lobby: the participant's state as soon as the wait ends (paired,
    the fallback agent seated, the block skipped, or left), else after ``wait`` seconds with
    the lobby as it is. Meanwhile, every second, the request keeps the seat and looks for a
    partner, as a poll of the state does. Outside the lobby it answers at once. The page asks
    again from each answer, not from a timer: a hidden tab's timers are throttled (to once a
    minute in Chrome), its requests' answers are not."""
    loop = asyncio.get_running_loop()
    until = loop.time() + wait
    me: list[int] = []

    def look(u: unit.Unit):
        machine.advance(u)
        me[:] = [u.participant.id]
        return views.participant_state(u)

    result = await _in_unit(request, look)
    if not _in_lobby(result) or wait == 0:
        return Response(result.model_dump_json(), media_type="application/json")
    with lobby_waits(request.app).holding(me[0]) as woken:
        while _in_lobby(result) and (left := until - loop.time()) > 0:
            with suppress(TimeoutError):
                await asyncio.wait_for(woken.wait(), min(LOBBY_STEP_SECONDS, left))
            woken.clear()
            if await request.is_disconnected():
                break  # the page is gone: the seat lapses after the lobby's idle time
            result = await _in_unit(request, look)
    return Response(result.model_dump_json(), media_type="application/json")


def _in_lobby(state: schemas.ParticipantState) -> bool:
    return state.game is not None and state.game.status == "lobby"


@router.post(
    "/game/leave",
    tags=["game"],
    response_model=schemas.ParticipantState,
    responses={409: {"model": schemas.Message, "description": "not waiting in the lobby"}},
    openapi_extra=documented(),
)
async def leave_lobby(request: Request) -> Response:
    """Leave a human block's lobby (the seat is free for others); Start enters it again."""

    def work(u: unit.Unit):
        machine.advance(u)
        machine.leave_lobby(u)
        return views.participant_state(u)

    return await answer(request, work)


@router.post(
    "/game/resume",
    tags=["game"],
    response_model=schemas.ParticipantState,
    openapi_extra=documented(),
)
async def resume(request: Request) -> Response:
    def work(u: unit.Unit):
        machine.resume(u)
        return views.participant_state(u)

    return await answer(request, work)


@router.post(
    "/game/moves",
    tags=["game"],
    response_model=schemas.MoveResult,
    responses={409: {"model": schemas.Message, "description": "the turn is not open"}},
    openapi_extra=documented(schemas.MoveCreate),
)
async def move(request: Request) -> Response:
    body = parsed(schemas.MoveCreate, await request.body())
    settings = request.app.state.settings

    def work(u: unit.Unit):
        round_, turn = machine.play_move(
            u, body, settings.move_rate_limit, settings.move_rate_window_seconds
        )
        ended = turn.index == TURNS and round_.ended_at is not None
        return schemas.MoveResult(
            turn=views.turn_public(turn) if turn.resolved_at is not None else None,
            round_result=views.round_result(u, round_) if ended else None,
            state=views.participant_state(u),
        )

    return await answer(request, work)


# -- the participant's state and pages ---------------------------------------------------------


@router.get(
    "/participant",
    tags=["participant"],
    response_model=schemas.ParticipantState,
    openapi_extra=documented(),
)
async def read_state(request: Request) -> Response:
    def work(u: unit.Unit):
        machine.advance(u)
        return views.participant_state(u)

    return await answer(request, work)


@router.post(
    "/participant/demographics",
    tags=["participant"],
    response_model=schemas.ParticipantState,
    openapi_extra=documented(schemas.Demographics),
)
async def demographics(request: Request) -> Response:
    body = parsed(schemas.Demographics, await request.body())

    def work(u: unit.Unit):
        machine.record_demographics(u, body.age, body.gender)
        return views.participant_state(u)

    return await answer(request, work)


@router.post(
    "/participant/instructions",
    tags=["participant"],
    response_model=schemas.ParticipantState,
    openapi_extra=documented(),
)
async def instructions(request: Request) -> Response:
    def work(u: unit.Unit):
        machine.finish_instructions(u)
        return views.participant_state(u)

    return await answer(request, work)


@router.post(
    "/participant/survey",
    tags=["participant"],
    response_model=schemas.ParticipantState,
    openapi_extra=documented(schemas.SurveySubmit),
)
async def survey(request: Request) -> Response:
    body = parsed(schemas.SurveySubmit, await request.body())

    def work(u: unit.Unit):
        machine.record_survey(u, body.block, body.responses)
        return views.participant_state(u)

    return await answer(request, work)


@router.post(
    "/participant/debrief",
    tags=["participant"],
    response_model=schemas.ParticipantState,
    openapi_extra=documented(),
)
async def debrief(request: Request) -> Response:
    """The last page: complete; then, in a transaction of its own (so that of two finishing
    at once, the one committing last counts both), the study closes if that met its target."""
    finished = []

    def work(u: unit.Unit):
        machine.finish_debrief(u)
        finished.append((u.participant.study_id, u.protocol.participation.target_finished))
        return views.participant_state(u)

    response = await answer(request, work)
    sessions = request.app.state.sessions
    await sessions.run(lambda session: close_when_full(session, *finished[0]))
    return response
