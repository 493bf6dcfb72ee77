"""A restart is not the participant's timeout.

Deadlines live in the database and expired turns are resolved lazily, so a server that was down
would, on coming back, resolve every turn whose deadline passed meanwhile as the participant's
own timeout. Instead, while serving, the server notes every few seconds that it is up (its
heartbeat), and when it starts again (:func:`reopen_interrupted_turns`, before it serves):

- what expired while it was still up is resolved as before, at the times it expired: those
  were the participant's own timeouts (a closed tab, say);
- the turn each participant had open when it stopped opens again now, with the full turn
  time, marked ``reopened_after_restart``; the round goes on where it was.

This happens as the first worker of a start (``corridor serve`` names each start) begins to
serve, so the full turn time is not spent while the other workers come up; the others see the
start's id on the heartbeat and leave the turns alone.

The heartbeat is at most ``HEARTBEAT_SECONDS`` old when the server stops, so a turn that expired
in its last seconds is reopened too: the doubt goes to the participant.
"""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Participant, ServerHeartbeat
from server.opponents import OpponentPool
from server.play import machine, unit
from server.play.store import with_open_turn

HEARTBEAT_SECONDS = 2.0


def _reopen(work: unit.Unit, stopped: datetime) -> int:
    """Resolve what expired before ``stopped``, then reopen the turn open then in full from
    the unit's time; 1 if a turn was reopened."""
    machine.advance(work, stopped)
    participant, now = work.participant, work.now
    if participant.paused or participant.stage != "play":
        return 0
    block = machine.current_block(participant)
    round_ = machine.latest_round(work, block) if block is not None else None
    turn = machine.open_turn(round_) if round_ is not None else None
    if turn is None or turn.opened_at >= now:
        return 0  # a turn still to open (the outcome on screen) keeps its time
    turn.opened_at = now
    turn.deadline = now + timedelta(seconds=work.protocol.timing.turn_seconds)
    turn.reopened_after_restart = True
    return 1


def beat(session: Session, now: datetime) -> None:
    """Note that the server is up at ``now`` (committed). The row is made by the migration."""
    row = session.get(ServerHeartbeat, 1)
    if row.alive_at < now:
        row.alive_at = now
    session.commit()


def reopen_interrupted_turns(
    session: Session, pool: OpponentPool, now: datetime, start_id: str
) -> int:
    """Reopen, in full from ``now``, every turn that was open when the server stopped; returns
    how many were (committed). Only the first worker of start ``start_id`` does it."""
    row = session.get(ServerHeartbeat, 1, with_for_update=True)
    if row.start_id == start_id:
        return 0
    stopped = row.alive_at
    playing = session.scalars(
        select(Participant.id).where(
            Participant.id.in_(with_open_turn()), Participant.stage == "play"
        )
    ).all()
    reopened = 0
    for participant_id in playing:
        # In this session's transaction (its heartbeat row locked), written before it commits.
        work = unit.begin(session.connection(), pool, now, id=participant_id)
        if work is not None:
            reopened += _reopen(work, min(stopped, now))
            work.store.write()
    row.start_id = start_id
    beat(session, now)
    return reopened
