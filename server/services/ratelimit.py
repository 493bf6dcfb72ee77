"""The move endpoint's rate limit: a fixed window per participant, counted in the database.

The count lives in the participant's row and is bumped by one atomic UPDATE, so it holds across
worker processes and restarts. It is part of the move's transaction; the move route commits it
also when the move is refused, so refused moves count too.
"""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import bindparam, case, or_, update
from sqlalchemy.orm import Session

from server.errors import TooManyRequests
from server.models import Participant, UTCDateTime


def spend_move(
    session: Session, participant: Participant, now: datetime, limit: int, window: float
) -> None:
    """Count one move of ``participant``; 429 once ``limit`` moves arrived within ``window`` s."""
    at = bindparam("at", now, type_=UTCDateTime())
    expired = or_(
        Participant.move_window_start.is_(None),
        Participant.move_window_start
        <= bindparam("since", now - timedelta(seconds=window), type_=UTCDateTime()),
    )
    count = session.execute(
        update(Participant)
        .where(Participant.id == participant.id)
        .values(
            move_window_start=case((expired, at), else_=Participant.move_window_start),
            move_count=case((expired, 1), else_=Participant.move_count + 1),
        )
        .returning(Participant.move_count)
        .execution_options(synchronize_session=False)
    ).scalar_one()
    if count > limit:
        raise TooManyRequests(
            f"too many moves: at most {limit} in {window:g} s; wait and send the move again"
        )
