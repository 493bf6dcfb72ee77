"""Dependencies routes declare through ``Annotated`` aliases.

Routes get a session *factory* (:class:`server.db.Sessions`), not a session, and open the
session themselves: ``await db.run(work)``, or the experimenter's ``with db() as session``
(the participant's routes open their unit of work: ``server.play.unit``). A session yielded
by a dependency would live across separate calls (FastAPI runs a dependency and a sync route
in different worker-thread calls) and keep its SQLite write lock in between; with enough
concurrent requests every worker thread then waits for a lock whose holder needs a thread to
go on (found by the latency benchmark).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPBearer

from server.db import Sessions
from server.keys import ServerKey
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


async def get_keys(request: Request) -> ServerKey:
    return request.app.state.keys


def system_clock() -> datetime:
    return datetime.now(UTC)


async def get_now(request: Request) -> datetime:
    """The time of the request: ``app.state.clock()`` (the system's; a test sets its own)."""
    return request.app.state.clock()


DatabaseDep = Annotated[Sessions, Depends(get_sessions)]
PoolDep = Annotated[OpponentPool, Depends(get_pool)]
NowDep = Annotated[datetime, Depends(get_now)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
JobsDep = Annotated[Jobs, Depends(get_jobs)]
KeysDep = Annotated[ServerKey, Depends(get_keys)]
RecentDep = Annotated[Recent, Depends(get_recent)]


#: The experimenter's routes: the token is checked by ``security.AdminGate`` before the route
#: is reached (this dependency only documents it in the OpenAPI schema).
AdminDep = Depends(HTTPBearer(auto_error=False, description="the experimenter token"))
