"""The move endpoint's rate limit: a fixed window per participant, counted in the database.

The count lives in the participant's row, which the move's transaction holds locked from the
moment the token is read (``SELECT ... FOR UPDATE``; SQLite's ``BEGIN IMMEDIATE``), so counting
on the loaded row holds across worker processes and restarts, and the count is written with
the move. The move route commits it also when the move is refused, so refused moves count too.
"""

from __future__ import annotations

from datetime import datetime, timedelta

from server.errors import TooManyRequests
from server.models import Participant


def spend_move(participant: Participant, now: datetime, limit: int, window: float) -> None:
    """Count a move of the locked ``participant``; 429 once ``limit`` came within ``window`` s."""
    start = participant.move_window_start
    if start is None or start <= now - timedelta(seconds=window):
        participant.move_window_start, participant.move_count = now, 1
    else:
        participant.move_count += 1
    if participant.move_count > limit:
        raise TooManyRequests(
            f"too many moves: at most {limit} in {window:g} s; wait and send the move again"
        )
