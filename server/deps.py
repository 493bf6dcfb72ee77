"""Dependencies routes declare through ``Annotated`` aliases."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, Header, Request
from sqlalchemy.orm import Session

from server.errors import Unauthorized
from server.models import Participant
from server.opponents import OpponentPool
from server.services.participants import by_token
from server.settings import Settings


def get_session(request: Request) -> Iterator[Session]:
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


def get_app_settings(request: Request) -> Settings:
    return request.app.state.settings


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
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
