"""The participant's rows and the statements that read and write them.

A move reads a participant, their blocks and the current block's latest rounds with their
turns, and changes three or four of those rows. Through the ORM (identity map, attribute
events, the unit of work sorting its flush) that was most of a move's server time, and even
Core's execution (an execution context, parameter construction, a result object) cost more per
statement than SQLite took to run it (docs/server.md, "A move's queries"). So:

- Each table has a row class (:data:`ROW_CLASSES`: a slotted dataclass made from the model's
  table, its fields the columns). A row keeps the values it was read or last written with
  (``saved``); :meth:`Store.write` sends one ``UPDATE`` of the columns that differ, per row.
- Every statement is a SQLAlchemy Core statement compiled once per dialect
  (``statement.compile(dialect=...)``) and run on the DBAPI cursor of the request's
  connection, its values converted by :data:`CONVERTERS`, the explicit table of what the
  driver needs for our column types (``UTCDateTime``, JSON, booleans on SQLite).

A :class:`Store` works inside a transaction its caller began and commits
(:mod:`server.play.unit`); it never begins or commits one itself. Tests count its statements
with :func:`watching`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import field, make_dataclass
from datetime import datetime
from functools import cache
from operator import attrgetter
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Column,
    Connection,
    Dialect,
    Executable,
    Select,
    Table,
    bindparam,
    insert,
    select,
    update,
)

from server import models
from server.models import UTCDateTime

# -- the conversions ---------------------------------------------------------------------------


def _bool(value):
    return None if value is None else bool(value)


def _json_text(value):
    return None if value is None else json.dumps(value)


def _json_value(value):
    return None if value is None else json.loads(value)


def _naive_utc(value: datetime | None):
    return None if value is None else models.naive_utc(value)


def _remembered(convert: Callable, most: int = 10_000) -> Callable:
    """``convert``, its answers kept (up to ``most``, then forgotten at once): a move reads
    some sixty datetimes, nearly all of them read by the moves before it too (the latest
    rounds' turns), and a dict lookup costs a third of a parse. Datetimes are immutable, so
    sharing one is safe."""
    kept: dict = {}

    def remembered(value):
        found = kept.get(value)
        if found is None and value is not None:
            if len(kept) >= most:
                kept.clear()
            found = kept[value] = convert(value)
        return found

    return remembered


def _pg_json(value):
    from psycopg.types.json import Json

    return None if value is None else Json(value)


#: (dialect name, column type) -> (to the driver, from the driver); None: as it is. Every
#: other type (integers, floats, strings) the drivers take and give as Python has them.
CONVERTERS: dict[tuple[str, type], tuple[Callable | None, Callable | None]] = {
    ("sqlite", UTCDateTime): (models.sqlite_text, _remembered(models.from_sqlite_text)),
    ("sqlite", JSON): (_json_text, _json_value),
    ("sqlite", Boolean): (None, _bool),
    ("postgresql", UTCDateTime): (_naive_utc, _remembered(models.aware_utc)),
    ("postgresql", JSON): (_pg_json, None),  # psycopg parses json itself
    ("postgresql", Boolean): (None, None),
}


def _converter(dialect: Dialect, column: Column, way: int) -> Callable | None:
    for kind in type(column.type).__mro__:
        found = CONVERTERS.get((dialect.name, kind))
        if found is not None:
            return found[way]
    return None


# -- the statements ----------------------------------------------------------------------------

#: Called with each statement's SQL before it runs (see :func:`watching`).
_watchers: list[Callable[[str], None]] = []


@contextmanager
def watching() -> Iterator[list[str]]:
    """The SQL of every statement a store runs meanwhile (tests count a move's statements)."""
    seen: list[str] = []
    _watchers.append(seen.append)
    try:
        yield seen
    finally:
        _watchers.remove(seen.append)


class Statement:
    """A Core statement compiled for one dialect, run on a DBAPI cursor.

    ``binds``: the bound parameters' columns, for their conversions; ``reads``: the columns
    its result holds, in order (a select's, or what an INSERT returns)."""

    def __init__(self, statement: Executable, dialect: Dialect, binds=None, reads=()):
        compiled = statement.compile(dialect=dialect)
        self.sql = compiled.string
        self.names = tuple(compiled.positiontup or ()) if compiled.positional else None
        binds = binds or {}
        self.binds = tuple(
            (name, convert)
            for name, column in binds.items()
            if (convert := _converter(dialect, column, 0)) is not None
        )
        self.results = tuple(
            (i, convert)
            for i, column in enumerate(reads)
            if (convert := _converter(dialect, column, 1)) is not None
        )

    def run(self, cursor, parameters: dict[str, Any]):
        """Run with ``parameters`` (by bind name) on ``cursor``; returns the cursor."""
        if self.binds:
            parameters = dict(parameters)
            for name, convert in self.binds:
                parameters[name] = convert(parameters[name])
        if self.names is not None:
            parameters = tuple(parameters[name] for name in self.names)
        for watch in _watchers:
            watch(self.sql)
        cursor.execute(self.sql, parameters)
        return cursor

    def rows_of(self, cursor) -> list[tuple]:
        """The rows of this statement's result on ``cursor``, converted."""
        found = cursor.fetchall()
        if not self.results:
            return found
        converted = []
        for values in found:
            values = list(values)
            for i, convert in self.results:
                values[i] = convert(values[i])
            converted.append(tuple(values))
        return converted


# -- the rows ----------------------------------------------------------------------------------

PARTICIPANTS, BLOCKS, ROUNDS, TURNS, SURVEY_RESPONSES, STUDIES, PAIRS, LOBBY = (
    m.__table__
    for m in (
        models.Participant, models.Block, models.Round, models.Turn, models.SurveyResponse,
        models.Study, models.Pair, models.LobbyEntry,
    )
)  # fmt: skip

#: The participant's columns that requests read and change (not the JSON ones enrolment
#: writes, nor the hashes and ids the participant's requests never look at).
PARTICIPANT_COLUMNS = tuple(
    PARTICIPANTS.c[name]
    for name in (
        "id", "public_id", "study_id", "seed", "stage", "current_block", "paused",
        "idle_rounds", "last_seen_at", "protocol_sha256", "move_window_start", "move_count",
        "age", "gender", "completed_at", "recruitment_id", "address_sha256", "simulated",
    )
)  # fmt: skip
#: What matching reads of a waiting participant (never paired: one recruitment id, one address).
LOBBY_PARTICIPANT = ("recruitment_id", "address_sha256", "simulated", "protocol_sha256")
#: ... and of the block they wait at (pairs are made within a block position).
LOBBY_BLOCK = ("position",)
#: The study's columns a participant's request may need (rarely: see ``unit.Unit.study``).
STUDY_COLUMNS = tuple(STUDIES.c[n] for n in ("id", "protocol_json", "artefacts", "preview"))


def row_class(name: str, table: Table, columns, related: dict[str, type] | None = None):
    """A slotted dataclass with a field per column (typed as the model's), the ``related``
    rows read with it (never written), and ``saved``: the column values as last read or
    written."""
    specs = [(c.key, c.type.python_type | None) for c in columns]
    specs += [(key, kind, field(default=None)) for key, kind in (related or {}).items()]
    specs.append(("saved", tuple, field(default=(), repr=False)))
    cls = make_dataclass(name, specs, slots=True, eq=False)
    cls.table, cls.columns = table, tuple(columns)
    cls.keys = tuple(c.key for c in columns)
    cls.values = attrgetter(*cls.keys)
    return cls


ParticipantRow = row_class("ParticipantRow", PARTICIPANTS, PARTICIPANT_COLUMNS, {"blocks": list})
BlockRow = row_class("BlockRow", BLOCKS, tuple(BLOCKS.c), {"recent": list})
RoundRow = row_class("RoundRow", ROUNDS, tuple(ROUNDS.c), {"turns": list})
TurnRow = row_class("TurnRow", TURNS, tuple(TURNS.c))
SurveyResponseRow = row_class("SurveyResponseRow", SURVEY_RESPONSES, tuple(SURVEY_RESPONSES.c))
StudyRow = row_class("StudyRow", STUDIES, STUDY_COLUMNS)
PairRow = row_class("PairRow", PAIRS, tuple(PAIRS.c))
LobbyEntryRow = row_class("LobbyEntryRow", LOBBY, tuple(LOBBY.c))
ROW_CLASSES = (
    ParticipantRow, BlockRow, RoundRow, TurnRow, SurveyResponseRow, StudyRow, PairRow,
    LobbyEntryRow,
)  # fmt: skip


def _make(cls, values: tuple):
    row = cls(*values)
    row.saved = values
    return row


def changed(row) -> dict[str, Any]:
    """The row's columns whose values differ from those last read or written (compared by
    value, so a JSON value changed in place would not show: set a new one)."""
    now = row.values(row)
    if now == row.saved:
        return {}
    return {k: v for k, v, old in zip(row.keys, now, row.saved, strict=True) if v != old}


# -- the queries -------------------------------------------------------------------------------


# A request's queries are made once: building a statement and its cache key cost more than
# running it. (One query joining all four tables repeated the participant's and the blocks'
# columns on every turn's row, and took longer than these two, on SQLite and PostgreSQL.)
@cache
def _participant_query(key: str) -> Select:
    return (
        select(*PARTICIPANT_COLUMNS, *BLOCKS.c)
        .join_from(PARTICIPANTS, BLOCKS, BLOCKS.c.participant_id == PARTICIPANTS.c.id)
        .where(PARTICIPANTS.c[key] == bindparam("key"))
        .order_by(BLOCKS.c.position)
        .with_for_update(of=PARTICIPANTS)
    )


@cache
def _current_rounds_query(key: str) -> Select:
    """The rounds of the participant's current block from the last ended one on, with their
    turns, newest first, found by the participant's key (so that on PostgreSQL it goes in the
    same round trip as the participant's query, without waiting for its answer)."""
    current = BLOCKS.join(
        PARTICIPANTS,
        (PARTICIPANTS.c.id == BLOCKS.c.participant_id)
        & (BLOCKS.c.position == PARTICIPANTS.c.current_block),
    )
    rounds = current.join(
        ROUNDS, (ROUNDS.c.block_id == BLOCKS.c.id) & (ROUNDS.c.index >= BLOCKS.c.rounds_played)
    ).outerjoin(TURNS, TURNS.c.round_id == ROUNDS.c.id)
    return (
        select(*ROUNDS.c, *TURNS.c)
        .select_from(rounds)
        .where(PARTICIPANTS.c[key] == bindparam("key"))
        .order_by(ROUNDS.c.index.desc(), TURNS.c.index)
    )


@cache
def _rounds_query(latest: bool) -> Select:
    """A block's rounds with their turns, newest first: from ``first`` on, or only ``first``."""
    first = bindparam("first")
    index = ROUNDS.c.index >= first if latest else ROUNDS.c.index == first
    return (
        select(*ROUNDS.c, *TURNS.c)
        .outerjoin_from(ROUNDS, TURNS, TURNS.c.round_id == ROUNDS.c.id)
        .where(ROUNDS.c.block_id == bindparam("block"), index)
        .order_by(ROUNDS.c.index.desc(), TURNS.c.index)
    )


_STUDY_QUERY = select(*STUDY_COLUMNS).where(STUDIES.c.id == bindparam("key"))


@cache
def _flag_rounds(column: str):
    """Rounds ``after`` < index <= ``last`` of a block: ``column`` set true."""
    return (
        update(ROUNDS)
        .where(
            ROUNDS.c.block_id == bindparam("block"),
            ROUNDS.c.index > bindparam("after"),
            ROUNDS.c.index <= bindparam("last"),
        )
        .values({column: bindparam("v_flag")})
    )


# A human block's (SPEC §7): the pair, the participant's open lobby entry, and the study's
# lobby (the open entries, oldest first, with what matching needs of their participants).
_PAIR_QUERY = select(*PAIRS.c).where(PAIRS.c.id == bindparam("key"))
_OPEN_ENTRY_QUERY = select(*LOBBY.c).where(
    LOBBY.c.participant_id == bindparam("key"), LOBBY.c.outcome.is_(None)
)
_LOBBY_QUERY = (
    select(
        *LOBBY.c,
        *(PARTICIPANTS.c[n] for n in LOBBY_PARTICIPANT),
        *(BLOCKS.c[n] for n in LOBBY_BLOCK),
    )
    .join_from(LOBBY, PARTICIPANTS, PARTICIPANTS.c.id == LOBBY.c.participant_id)
    .join(BLOCKS, BLOCKS.c.id == LOBBY.c.block_id)
    .where(LOBBY.c.study_id == bindparam("key"), LOBBY.c.outcome.is_(None))
    .order_by(LOBBY.c.entered_at, LOBBY.c.id)
)


def with_open_turn(*conditions) -> Select:
    """Ids of the participants with an open turn (meeting ``conditions``): read from the index
    of open turns, at most one per playing participant, however many rounds were played."""
    open_rounds = select(TURNS.c.round_id).where(TURNS.c.resolved_at.is_(None), *conditions)
    return (
        select(BLOCKS.c.participant_id)
        .join(ROUNDS, ROUNDS.c.block_id == BLOCKS.c.id)
        .where(ROUNDS.c.id.in_(open_rounds))
    )


@cache
def _defaults(table: Table) -> dict[str, Any]:
    """The scalar defaults of the table's columns: what Core would insert for a column left out."""
    return {
        column.key: column.default.arg
        for column in table.c
        if column.default is not None and column.default.is_scalar
    }


def _insert(table: Table, keys: tuple[str, ...]):
    statement = insert(table).values({k: bindparam(f"v_{k}") for k in keys})
    return statement.returning(table.c.id), {f"v_{k}": table.c[k] for k in keys}


def _update(table: Table, keys: tuple[str, ...]):
    statement = (
        update(table)
        .where(table.c.id == bindparam("row_id"))
        .values({k: bindparam(f"v_{k}") for k in keys})
    )
    return statement, {f"v_{k}": table.c[k] for k in keys}


class Store:
    """The participant's rows in the transaction of ``connection`` (begun by the caller): read
    once per request, new ones inserted at once (the rows that follow need their ids), the
    changes of the others written by :meth:`write`."""

    def __init__(self, connection: Connection):
        self.dialect = connection.dialect
        self._dbapi = connection.connection  # the DBAPI connection (SQLAlchemy's pool proxy)
        self._cursor = self._dbapi.cursor()
        self._statements = _statements(self.dialect)
        self.rows: list = []  # the rows read or inserted, whose changes :meth:`write` writes

    # statements
    def _statement(self, key, make: Callable[[], tuple]) -> Statement:
        found = self._statements.get(key)
        if found is None:
            statement, binds, reads = make()
            found = self._statements[key] = Statement(statement, self.dialect, binds, reads)
        return found

    def _select(self, query: Select) -> Statement:
        return self._statement(query, lambda: (query, None, query.selected_columns))

    def _fetch(self, query: Select, parameters: dict) -> list[tuple]:
        compiled = self._select(query)
        return compiled.rows_of(compiled.run(self._cursor, parameters))

    def _pipeline(self):
        """On PostgreSQL, what is sent meanwhile goes in one round trip (psycopg's pipeline
        mode); SQLite has no round trips to save."""
        if self.dialect.name != "postgresql":
            return nullcontext()
        return self._dbapi.driver_connection.pipeline()

    def _keep(self, row):
        self.rows.append(row)
        return row

    def fetch(self, query: Select, parameters: dict) -> list[tuple]:
        """The rows of ``query`` (compiled once per dialect; every bound parameter named in
        ``parameters``), converted."""
        return self._fetch(query, parameters)

    def keep(self, cls, values: tuple):
        """A row of ``cls`` made from ``values`` (as read), whose changes :meth:`write` writes."""
        return self._keep(_make(cls, values))

    # reads
    def participant(self, **key) -> Any | None:
        """The participant of ``key`` (``id=...`` or ``token_sha256=...``) with their blocks,
        the current block's latest rounds with their turns read with them. Their row stays
        locked until the transaction ends (``FOR UPDATE`` on PostgreSQL; on SQLite
        ``BEGIN IMMEDIATE`` already holds the database), so two requests of one participant,
        on any two workers, take turns."""
        ((column, value),) = key.items()
        queries = (_participant_query(column), _current_rounds_query(column))
        if self.dialect.name == "postgresql":
            # Both in one round trip (with the transaction's BEGIN), each on its own cursor.
            with self._pipeline():
                sent = [
                    (compiled, compiled.run(self._dbapi.cursor(), {"key": value}))
                    for compiled in map(self._select, queries)
                ]
            found, latest = (compiled.rows_of(cursor) for compiled, cursor in sent)
        else:
            found, latest = (self._fetch(query, {"key": value}) for query in queries)
        if not found:
            return None
        cut = len(PARTICIPANT_COLUMNS)
        participant = self._keep(_make(ParticipantRow, found[0][:cut]))
        participant.blocks = [self._keep(_make(BlockRow, values[cut:])) for values in found]
        for block in participant.blocks:
            if block.position == participant.current_block:
                block.recent = self._rounds_of(latest)
        return participant

    def recent_rounds(self, block) -> list:
        """The block's rounds from the last ended one on (``rounds_played`` rounds have ended,
        in order), newest first, with their turns: read once per request. Rounds opened
        during the request join the front."""
        if block.recent is None:
            block.recent = []
            if block.started_at is not None:
                block.recent = self.rounds(block, block.rounds_played, latest=True)
        return block.recent

    def rounds(self, block, first: int, latest: bool) -> list:
        """The block's rounds with their turns, newest first: from ``first`` on (``latest``),
        or only round ``first``."""
        found = self._fetch(_rounds_query(latest), {"block": block.id, "first": first})
        return self._rounds_of(found)

    def _rounds_of(self, found: list[tuple]) -> list:
        """Round rows with their turns, from a rounds query's rows (rounds then turns columns)."""
        rounds: dict[int, Any] = {}
        cut = len(ROUNDS.c)
        for values in found:
            round_ = rounds.get(values[0])
            if round_ is None:
                round_ = rounds[values[0]] = self._keep(_make(RoundRow, values[:cut]))
                round_.turns = []
            if values[cut] is not None:
                round_.turns.append(self._keep(_make(TurnRow, values[cut:])))
        return list(rounds.values())

    def study(self, study_id: int):
        """The study's row (its protocol, artefacts and whether it is a preview); not written."""
        (values,) = self._fetch(_STUDY_QUERY, {"key": study_id})
        return _make(StudyRow, values)

    # writes
    def insert(self, cls, **values: Any):
        """Insert a row of ``cls`` now; returns it. Columns left out get their scalar defaults
        (as Core would give them), the others None."""
        table = cls.table
        values = {**_defaults(table), **values}
        keys = tuple(sorted(values))
        compiled = self._statement(
            (table, "insert", keys), lambda: (*_insert(table, keys), [table.c.id])
        )
        ((row_id,),) = compiled.rows_of(
            compiled.run(self._cursor, {f"v_{k}": values[k] for k in keys})
        )
        values["id"] = row_id
        return self._keep(_make(cls, tuple(values.get(k) for k in cls.keys)))

    def flag_inactive(self, block, after: int, last: int, column: str = "inactive") -> None:
        """Rounds ``after`` < index <= ``last`` of the block: flagged ``inactive`` (or another
        flag ``column``) now, and so are those of them read here (written again with their
        other changes)."""
        statement = _flag_rounds(column)
        compiled = self._statement(statement, lambda: (statement, None, ()))
        parameters = {"block": block.id, "after": after, "last": last, "v_flag": True}
        compiled.run(self._cursor, parameters)
        for round_ in self.recent_rounds(block):
            if after < round_.index <= last:
                setattr(round_, column, True)

    # a human block's
    def pair(self, pair_id: int):
        """The pair's row (kept: its end is written with the rest)."""
        found = self._fetch(_PAIR_QUERY, {"key": pair_id})
        return self._keep(_make(PairRow, found[0])) if found else None

    def open_entry(self, participant_id: int):
        """The participant's lobby entry still waiting, or None."""
        found = self._fetch(_OPEN_ENTRY_QUERY, {"key": participant_id})
        return self._keep(_make(LobbyEntryRow, found[0])) if found else None

    def lobby(self, study_id: int) -> list[tuple[Any, tuple]]:
        """The study's waiting entries, oldest first, each with its participant's
        :data:`LOBBY_PARTICIPANT` and its block's :data:`LOBBY_BLOCK` values."""
        cut = len(LOBBY.c)
        return [
            (self._keep(_make(LobbyEntryRow, values[:cut])), values[cut:])
            for values in self._fetch(_LOBBY_QUERY, {"key": study_id})
        ]

    def write(self) -> None:
        """One ``UPDATE`` per changed row, of the columns changed (on PostgreSQL all in one
        round trip)."""
        updates = [(row, found) for row in self.rows if (found := changed(row))]
        with self._pipeline() if len(updates) > 1 else nullcontext():
            for row, found in updates:
                table, keys = row.table, tuple(sorted(found))
                compiled = self._statement(
                    (table, "update", keys), lambda t=table, k=keys: (*_update(t, k), ())
                )
                compiled.run(self._cursor, {"row_id": row.id, **{f"v_{k}": found[k] for k in keys}})
                row.saved = row.values(row)


@cache
def _statements(dialect: Dialect) -> dict:
    """The statements compiled for ``dialect`` (one dialect object per engine)."""
    return {}
