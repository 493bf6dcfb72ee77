"""Dependencies routes declare through ``Annotated`` aliases.

Routes get a session *factory* (:class:`server.db.Sessions`), not a session, and open the
session themselves: participant routes with ``await db.run(work)``, the experimenter's with
``with db() as session``. A session yielded by a dependency would live across separate calls
(FastAPI runs a dependency and a sync route in different worker-thread calls) and keep its
SQLite write lock in between; with enough concurrent requests every worker thread then waits
for a lock whose holder needs a thread to go on (found by the latency benchmark).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated, get_type_hints

from fastapi import Depends, Header, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from fastapi.security import HTTPBearer
from pydantic import BaseModel, ValidationError

from server.db import Sessions
from server.keys import ServerKey
from server.offload import Jobs
from server.opponents import OpponentPool
from server.security import bearer
from server.services.progress import Recent
from server.settings import Settings


# The dependencies are ``async`` so that they run on the event loop, not in a worker thread.
async def get_sessions(request: Request) -> Sessions:
    return request.app.state.sessions


async def get_pool(request: Request) -> OpponentPool:
    return request.app.state.pool


async def get_jobs(request: Request) -> Jobs:
    return request.app.state.jobs


async def get_recent(request: Request) -> Recent:
    return request.app.state.recent


async def get_app_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_keys(request: Request) -> ServerKey:
    return request.app.state.keys


async def get_now() -> datetime:
    return datetime.now(UTC)


DatabaseDep = Annotated[Sessions, Depends(get_sessions)]
PoolDep = Annotated[OpponentPool, Depends(get_pool)]
NowDep = Annotated[datetime, Depends(get_now)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
JobsDep = Annotated[Jobs, Depends(get_jobs)]
KeysDep = Annotated[ServerKey, Depends(get_keys)]
RecentDep = Annotated[Recent, Depends(get_recent)]


async def get_token(authorization: Annotated[str | None, Header()] = None) -> str | None:
    """The participant's bearer token; checked against the database inside the route."""
    return bearer(authorization)


TokenDep = Annotated[str | None, Depends(get_token)]


@dataclass(frozen=True, slots=True)
class Play:
    """What a request of the game works with: the app's sessions, opponents and settings, the
    participant's bearer token and the time."""

    db: Sessions
    pool: OpponentPool
    settings: Settings
    token: str | None
    now: datetime


async def get_play(
    request: Request, now: NowDep, authorization: Annotated[str | None, Header()] = None
) -> Play:
    state = request.app.state
    return Play(state.sessions, state.pool, state.settings, bearer(authorization), now)


PlayDep = Annotated[Play, Depends(get_play)]


class GameRoute(APIRoute):
    """A route of the game (a move, a block's start): documented, and validated, as FastAPI
    reads its signature (``play: PlayDep``, optionally one body model), but served without
    FastAPI's per-request machinery.

    A move's server time was a fifth FastAPI's: solving its dependencies, parsing the body to
    Python and validating it, and checking the returned model again before encoding it. Here
    the body is validated from its JSON (pydantic-core, in one step), :class:`Play` is read
    off the app, and the returned model is encoded once (``model_dump_json``). What differs
    from FastAPI's handler is nothing a client sees: a bad body is the same 422, an error the
    same answer; a test's clock (``dependency_overrides[get_now]``) still applies.
    """

    def get_route_handler(self):
        endpoint = self.endpoint
        hints = get_type_hints(endpoint)
        bodies = [n for n, t in hints.items() if isinstance(t, type) and issubclass(t, BaseModel)]
        plays = [n for n, t in hints.items() if t is Play]
        if len(plays) != 1 or len(bodies) > 1 or len(hints) - ("return" in hints) > 2:
            raise TypeError(f"{endpoint.__name__}: a GameRoute takes play and at most one body")
        body_name = bodies[0] if bodies else None
        body_model = hints[body_name] if body_name else None

        async def handler(request: Request) -> Response:
            arguments = {plays[0]: await _play(request)}
            if body_model is not None:
                arguments[body_name] = _validated(body_model, await request.body())
            result = await endpoint(**arguments)
            return Response(result.model_dump_json(), media_type="application/json")

        return handler


def _validated(model: type[BaseModel], body: bytes) -> BaseModel:
    try:
        return model.model_validate_json(body)
    except ValidationError as error:
        errors = [{"loc": ("body", *e["loc"]), "msg": e["msg"], "type": e["type"]}
                  for e in error.errors(include_url=False)]  # fmt: skip
        raise RequestValidationError(errors) from None


async def _play(request: Request) -> Play:
    state = request.app.state
    clock = request.app.dependency_overrides.get(get_now, get_now)
    now = clock()
    if inspect.isawaitable(now):
        now = await now
    token = bearer(request.headers.get("authorization"))
    return Play(state.sessions, state.pool, state.settings, token, now)


#: The experimenter's routes: the token is checked by ``security.AdminGate`` before the route
#: is reached (this dependency only documents it in the OpenAPI schema).
AdminDep = Depends(HTTPBearer(auto_error=False, description="the experimenter token"))
