"""Rate limits, fixed windows counted in the database (so they hold across worker processes
and restarts).

- Moves, per participant: the count lives in the participant's row, which the move's
  transaction holds locked from the moment the token is read (``SELECT ... FOR UPDATE``;
  SQLite's ``BEGIN IMMEDIATE``), so the count is written with the move. The move route commits
  it also when the move is refused, so refused moves count too.
- Enrolments, per client address and study: a row per (study, keyed hash of the address),
  written under the study's lock that enrolment takes anyway. The address itself is not kept.
"""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.errors import TooManyRequests
from server.models import EnrolmentLimit, Participant, Study


def spend_move(participant: Participant, now: datetime, limit: int, window: float) -> None:
    """Count a move of the locked ``participant``; 429 once ``limit`` came within ``window`` s."""
    start = participant.move_window_start
    if start is None or start <= now - timedelta(seconds=window):
        participant.move_window_start, participant.move_count = now, 1
    else:
        participant.move_count += 1
    if participant.move_count > limit:
        raise TooManyRequests(
            f"too many moves: at most {limit} in {window:g} s; wait and send the move again",
            _until_next_window(participant.move_window_start, now, window),
        )


def spend_enrolment(
    session: Session, study: Study, address_sha256: str, now: datetime, limit: int, window: float
) -> None:
    """Count an enrolment request from one address (the study locked); 429 past ``limit``."""
    row = session.scalar(
        select(EnrolmentLimit).where(
            EnrolmentLimit.study_id == study.id, EnrolmentLimit.address_sha256 == address_sha256
        )
    )
    if row is None:
        row = EnrolmentLimit(study_id=study.id, address_sha256=address_sha256, count=0)
        session.add(row)
    if row.window_start is None or row.window_start <= now - timedelta(seconds=window):
        row.window_start, row.count = now, 0
    row.count += 1
    if row.count > limit:
        raise TooManyRequests(
            f"too many sign-ups from your network: at most {limit} in {window:g} s; "
            "please wait a minute and reload the page",
            _until_next_window(row.window_start, now, window),
        )


def _until_next_window(start: datetime, now: datetime, window: float) -> float:
    return (start + timedelta(seconds=window) - now).total_seconds()
