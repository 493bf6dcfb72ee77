"""The monitor's live plot: success per opponent, condition and round of a block, pooled over
participants, as rounds end.

It is one aggregate over the study's ended rounds, so it stays out of the monitor's per-poll
reads (which never scan rounds). The database does the scan: SQLite steps through it with the
GIL released (Python's driver lets go of it around each step), and returns one row per
(opponent, condition, round), at most a few hundred; PostgreSQL does it in its own process.
It runs on the read-only engine (a snapshot, no write lock), in the thread pool, and an answer
is kept for :data:`KEEP_SECONDS` per study, so that however many experimenters' pages poll,
the scan runs at most once in that time per server process.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from datetime import datetime, timedelta
from typing import TypeVar

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from server import schemas
from server.models import Block, Participant, Round, Study
from server.robot.models import Trial
from server.services.studies import protocol_of

T = TypeVar("T")

KEEP_SECONDS = 5.0


def success_over_rounds(session: Session, study: Study, now: datetime) -> schemas.SuccessOverRounds:
    """Per opponent, condition and round index; for an in-person robot study per trial index,
    of the trials ended (their final outcome; interrupted attempts count for nothing)."""
    p = protocol_of(study)
    played = Trial if p.is_robot else Round
    ended = Trial.status == "ended" if p.is_robot else Round.ended_at.is_not(None)
    rows = session.execute(
        select(
            Block.opponent,
            played.condition,
            played.index,
            func.count(),
            func.sum(case((played.participant_success, 1), else_=0)),
        )
        .join(Block, played.block_id == Block.id)
        .join(Participant, Block.participant_id == Participant.id)
        .where(Participant.study_id == study.id, Block.position > 0, ended)
        .group_by(Block.opponent, played.condition, played.index)
        .order_by(Block.opponent, played.condition, played.index)
    )
    return schemas.SuccessOverRounds(
        study=study.code,
        as_of=now,
        unit="trial" if p.is_robot else "round",
        rounds=p.blocks.rounds,
        opponents=list(p.blocks.opponents),
        cells=[
            schemas.SuccessCell(
                opponent=opponent,
                condition=condition,
                round_index=index,
                rounds=rounds,
                successes=successes,
            )
            for opponent, condition, index, rounds, successes in rows
        ],
    )


class Recent:
    """Answers kept for ``seconds`` (of the request's clock) per key; one computation at a time
    per key, so that callers arriving together share it."""

    def __init__(self, seconds: float = KEEP_SECONDS):
        self.keep = timedelta(seconds=seconds)
        self._answers: dict[str, tuple[datetime, object]] = {}
        self._locks: dict[str, asyncio.Lock] = {}

    async def get(self, key: str, now: datetime, compute: Callable[[], Awaitable[T]]) -> T:
        async with self._locks.setdefault(key, asyncio.Lock()):
            kept = self._answers.get(key)
            if kept is not None and timedelta(0) <= now - kept[0] < self.keep:
                return kept[1]
            answer = await compute()
            self._answers[key] = (now, answer)
            return answer
