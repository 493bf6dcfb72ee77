"""A participant's request as one unit of work: begun, the participant locked, committed.

:func:`participant_request` is the one place a participant's request begins and commits. It
opens the transaction, reads the participant of the bearer token (locked) with the rows their
requests work on, notes their activity, hands the work a :class:`Unit`, and commits what the
work changed. A request refused by a rule (a :class:`ServiceError`: a move too early, too many
moves) is committed too before its answer goes out: it still counts as activity, against the
move rate limit, and the timeouts resolved on the way stay resolved. Anything else (a bug, a
lost connection) rolls back.

The state machine (:mod:`server.play.machine`) and the views (:mod:`server.play.views`) take
the unit; neither commits.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any, TypeVar

from sqlalchemy import Connection

from server.db import Sessions
from server.errors import ServiceError, Unauthorized
from server.keys import token_hash
from server.opponents import OpponentPool
from server.play.store import Store
from server.services.studies import protocol_of
from study_protocol import Protocol

T = TypeVar("T")

#: Not read yet (a unit's lobby entry: None is "there is none").
UNREAD = object()
#: ``last_seen_at`` is written at most this often by requests that change nothing else.
SEEN_RESOLUTION = timedelta(seconds=30)


@dataclass(slots=True)
class Unit:
    """What a participant's request works on: the store of its transaction, the participant
    (locked; with their blocks, ``participant.blocks``), the protocol they enrolled under,
    the opponents, and the time of the request."""

    store: Store
    participant: Any  # a store.ParticipantRow
    protocol: Protocol
    pool: OpponentPool
    now: datetime
    _study: Any = field(default=None, repr=False)
    #: A human block's (``machine``): the partner's unit once read, the open lobby entry.
    partner: Any = field(default=None, repr=False)
    entry: Any = field(default=UNREAD, repr=False)
    #: Participants whose lobby wait this request ended (paired with them): their held lobby
    #: requests (``GET /api/game/lobby``) are woken once it commits.
    woken: list = field(default_factory=list, repr=False)

    def study(self):
        """The participant's study (read the first time it is asked for; seldom needed)."""
        if self._study is None:
            self._study = self.store.study(self.participant.study_id)
        return self._study


#: The protocols by hash: a hash names one canonical protocol text, so each is parsed once per
#: process and a request need not read its study at all.
_PROTOCOLS: dict[str, Protocol] = {}


def begin(connection: Connection, pool: OpponentPool, now: datetime, **key) -> Unit | None:
    """The unit of the participant of ``key`` (``id=...`` or ``token_sha256=...``), in the
    transaction of ``connection`` (begun by the caller); None if there is none."""
    store = Store(connection)
    participant = store.participant(**key)
    if participant is None:
        return None
    return _unit(store, participant, pool, now)


def _unit(store: Store, participant, pool: OpponentPool, now: datetime) -> Unit:
    unit = Unit(store, participant, None, pool, now)
    protocol = _PROTOCOLS.get(participant.protocol_sha256)
    if protocol is None:
        protocol = _PROTOCOLS.setdefault(participant.protocol_sha256, protocol_of(unit.study()))
    unit.protocol = protocol
    return unit


def alongside(unit: Unit, participant_id: int) -> Unit | None:
    """Another participant's unit in the same transaction and store (a human partner: both
    sides change together and are written by the one ``store.write()``); None if there is
    none. Their row is locked too (``FOR UPDATE`` on PostgreSQL); their activity is not noted."""
    participant = unit.store.participant(id=participant_id)
    if participant is None:
        return None
    return _unit(unit.store, participant, unit.pool, unit.now)


def seen(participant, now: datetime) -> None:
    """Note a request of the participant's (the abandonment clock starts again)."""
    last = participant.last_seen_at
    if last is None or now - last >= SEEN_RESOLUTION or now < last:
        participant.last_seen_at = now


@contextmanager
def _committed(connection: Connection, unit: Unit) -> Iterator[Unit]:
    try:
        yield unit
    except ServiceError:
        unit.store.write()  # a refused request still counts as activity
        connection.commit()
        raise
    unit.store.write()
    connection.commit()


@contextmanager
def participant_request(
    sessions: Sessions, pool: OpponentPool, token: str | None, now: datetime
) -> Iterator[Unit]:
    """The unit of work of the participant whose bearer token this is (401 if none is)."""
    if not token:
        raise Unauthorized("missing participant token (Authorization: Bearer <token>)")
    with sessions.connection() as connection:
        connection.begin()
        unit = begin(connection, pool, now, token_sha256=token_hash(token))
        if unit is None:
            raise Unauthorized("unknown participant token (withdrawn, or from another database)")
        seen(unit.participant, now)
        with _committed(connection, unit):
            yield unit


@contextmanager
def participant_work(
    sessions: Sessions, pool: OpponentPool, participant_id: int, now: datetime
) -> Iterator[Unit | None]:
    """The unit of work of a participant the server itself works on (their timeouts, for the
    experimenter's monitor): not their activity; None if they were withdrawn meanwhile."""
    with sessions.connection() as connection:
        connection.begin()
        unit = begin(connection, pool, now, id=participant_id)
        if unit is None:
            yield None
            return
        with _committed(connection, unit):
            yield unit


async def run(
    sessions: Sessions,
    pool: OpponentPool,
    token: str | None,
    now: datetime,
    work: Callable[[Unit], T],
) -> T:
    """``work(unit)`` in the participant's unit of work, where the app runs database work (on
    the event loop for SQLite, in the thread pool for PostgreSQL: ``Sessions.offload``)."""

    def in_unit():
        for attempt in range(DEADLOCK_RETRIES + 1):
            try:
                with participant_request(sessions, pool, token, now) as unit:
                    return work(unit)
            except Exception as error:
                # PostgreSQL: the two sides of a pair, each request holding its own participant
                # and asking for the other's (``alongside``), deadlock; the one chosen to fail
                # was rolled back whole, so it runs again (and then finds the turn resolved).
                if getattr(error, "sqlstate", None) != DEADLOCK or attempt == DEADLOCK_RETRIES:
                    raise

    return await sessions.offload(in_unit)


#: PostgreSQL's SQLSTATE for a deadlock, and how often a request it rolled back runs again.
DEADLOCK, DEADLOCK_RETRIES = "40P01", 3
