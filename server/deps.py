"""Dependencies routes declare through ``Annotated`` aliases.

Routes get a session *factory* (:class:`server.db.Sessions`), not a session, and open the
session themselves: participant routes with ``await db.run(work)``, the experimenter's with
``with db() as session``. A session yielded by a dependency would live across separate calls
(FastAPI runs a dependency and a sync route in different worker-thread calls) and keep its
SQLite write lock in between; with enough concurrent requests every worker thread then waits
for a lock whose holder needs a thread to go on (found by the latency benchmark).
"""

from __future__ import annotations

import hmac
from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, Header, Request

from server.db import Sessions
from server.errors import Unauthorized
from server.offload import Jobs
from server.opponents import OpponentPool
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


async def get_now() -> datetime:
    return datetime.now(UTC)


def _bearer(authorization: str | None) -> str | None:
    if authorization and authorization.lower().startswith("bearer "):
        return authorization[7:].strip()
    return None


DatabaseDep = Annotated[Sessions, Depends(get_sessions)]
PoolDep = Annotated[OpponentPool, Depends(get_pool)]
NowDep = Annotated[datetime, Depends(get_now)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
JobsDep = Annotated[Jobs, Depends(get_jobs)]
RecentDep = Annotated[Recent, Depends(get_recent)]


async def get_token(authorization: Annotated[str | None, Header()] = None) -> str | None:
    """The participant's bearer token; checked against the database inside the route."""
    return _bearer(authorization)


async def require_admin(request: Request, authorization: Annotated[str | None, Header()] = None):
    token = _bearer(authorization)
    # As bytes: compare_digest refuses str with non-ASCII characters. Header values arrive
    # decoded as Latin-1, so that gives back the bytes sent; the token is UTF-8.
    if not token or not hmac.compare_digest(
        token.encode("latin-1"), request.app.state.admin_token.encode()
    ):
        raise Unauthorized("experimenter token missing or wrong (Authorization: Bearer <token>)")


TokenDep = Annotated[str | None, Depends(get_token)]
AdminDep = Depends(require_admin)
