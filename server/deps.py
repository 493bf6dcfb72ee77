"""Dependencies routes declare through ``Annotated`` aliases."""

from __future__ import annotations

import hmac
from collections.abc import AsyncIterator
from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, Header, Request
from sqlalchemy.orm import Session

from server.errors import Unauthorized
from server.models import Participant
from server.opponents import OpponentPool
from server.services.participants import by_token


async def get_session(request: Request) -> AsyncIterator[Session]:
    """One session per request. On SQLite, where every transaction takes the write lock, requests
    queue for the database here, in arrival order, rather than in SQLite's busy handler, whose
    sleeps (up to 100 ms a retry) stretched the latency tail to seconds under load."""
    async with request.app.state.database_queue:
        with request.app.state.sessions() as session:
            yield session


def get_pool(request: Request) -> OpponentPool:
    return request.app.state.pool


def get_now() -> datetime:
    return datetime.now(UTC)


def _bearer(authorization: str | None) -> str | None:
    if authorization and authorization.lower().startswith("bearer "):
        return authorization[7:].strip()
    return None


SessionDep = Annotated[Session, Depends(get_session)]
PoolDep = Annotated[OpponentPool, Depends(get_pool)]
NowDep = Annotated[datetime, Depends(get_now)]


def get_participant(
    session: SessionDep, authorization: Annotated[str | None, Header()] = None
) -> Participant:
    return by_token(session, _bearer(authorization))


def require_admin(request: Request, authorization: Annotated[str | None, Header()] = None):
    token = _bearer(authorization)
    if not token or not hmac.compare_digest(token, request.app.state.admin_token):
        raise Unauthorized("experimenter token missing or wrong (Authorization: Bearer <token>)")


ParticipantDep = Annotated[Participant, Depends(get_participant)]
AdminDep = Depends(require_admin)
