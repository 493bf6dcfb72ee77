"""Rows as plain objects: read with Core statements, their changes written back as the session
commits, every statement run straight on the DBAPI cursor.

A move reads a participant, their blocks and the latest two rounds with their turns, and
changes three or four of those rows. Through the ORM (identity map, attribute events, the unit
of work sorting its flush) that was most of a move's server time: in a profile under load, 60 %
of it was SQLAlchemy's ORM and 7 % the database itself (docs/server.md, "A move's queries"). A
:class:`Row` is its columns as attributes and notes which of them were set; just before the
session commits, each changed row is written in one ``UPDATE`` of those columns, so a route's
``session.commit()`` writes what the turn state machine changed, as with the ORM, and a session
closed without committing writes nothing. New rows are inserted at once (:func:`insert_row`),
since the rows that follow need their ids.

Even Core's execution (an execution context, parameter construction, a result object) cost
more per statement than SQLite took to run it. A :class:`Statement` is a Core statement
compiled once per dialect, with the bind and result processors of its columns' types
(``UTCDateTime``, JSON, booleans: the conversions Core would make), executed on the DBAPI
cursor of the session's transaction (:func:`_cursor`).

Only the sessions of :class:`server.db.Sessions` and its :class:`server.db.Transaction` write
rows (:func:`write_changed` is the sessions' ``before_commit`` hook and runs first in a
transaction's ``commit``); a row belongs to the session that read or inserted it.
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import cache, lru_cache
from typing import Any

from sqlalchemy import (
    Connection,
    Dialect,
    Executable,
    Insert,
    Table,
    Update,
    bindparam,
    insert,
    update,
)
from sqlalchemy.orm import Session


class Statement:
    """A Core statement compiled for one dialect, run on a DBAPI cursor with the conversions of
    its columns' types. ``column_keys``: the columns an INSERT or UPDATE sets."""

    def __init__(self, statement: Executable, dialect: Dialect, column_keys=None):
        compiled = statement.compile(dialect=dialect, column_keys=column_keys)
        if compiled.literal_execute_params or compiled.post_compile_params:
            raise ValueError("a Statement takes no expanding or literal parameters")
        self.sql = compiled.string
        self.positional = compiled.positional
        self.names = tuple(
            compiled.positiontup if compiled.positional else compiled.bind_names.values()
        )
        bind = compiled._bind_processors
        self._bind = tuple((name, bind[name]) for name in self.names if name in bind)
        self._types = [column.type for column in getattr(statement, "selected_columns", ())]
        if getattr(statement, "_returning", ()):
            self._types = [column.type for column in statement._returning]
        self._dialect = dialect
        self._results = None  # [(index, processor)], made from the first result's description

    def execute(self, session: Session, parameters: dict[str, Any], cursor=None):
        """Run with ``parameters`` (by bind name) in the session's transaction (on ``cursor``,
        or the transaction's own); returns the cursor. The engine's cursor events fire as for
        Core (tests count statements by them)."""
        connection, kept = _cursor(session)
        cursor = cursor if cursor is not None else kept
        if self._bind:
            parameters = dict(parameters)
            for name, process in self._bind:
                parameters[name] = process(parameters[name])
        if self.positional:
            parameters = tuple(parameters[name] for name in self.names)
        events = connection._has_events or connection.engine._has_events
        if events:
            connection.dispatch.before_cursor_execute(
                connection, cursor, self.sql, parameters, None, False
            )
        cursor.execute(self.sql, parameters)
        if events:
            connection.dispatch.after_cursor_execute(
                connection, cursor, self.sql, parameters, None, False
            )
        return cursor

    def fetch(self, session: Session, parameters: dict[str, Any]) -> list[list]:
        """The rows it reads, each a list of converted values."""
        return self.rows_of(self.execute(session, parameters))

    def rows_of(self, cursor) -> list[list]:
        """The rows of this statement's result on ``cursor``, converted."""
        found = cursor.fetchall()
        if self._results is None:
            described = zip(self._types, cursor.description, strict=True)
            self._results = [
                (i, process)
                for i, (kind, column) in enumerate(described)
                if (process := kind._cached_result_processor(self._dialect, column[1]))
            ]
        rows = [list(values) for values in found]
        if self._results:
            for values in rows:
                for i, process in self._results:
                    values[i] = process(values[i])
        return rows


@lru_cache(maxsize=1024)
def statement(executable: Executable, dialect: Dialect, column_keys=None) -> Statement:
    """``executable`` compiled for ``dialect``, once (statements here are module-level)."""
    return Statement(executable, dialect, column_keys)


def _cursor(session: Session) -> tuple[Connection, Any]:
    """The connection and a DBAPI cursor of the session's transaction (begun if none is):
    kept while the transaction lasts, so that a request asks SQLAlchemy for them once."""
    transaction = session.get_transaction()
    kept = session.info.get("cursor")
    if transaction is None or kept is None or kept[0] is not transaction:
        connection = session.connection()
        cursor = connection.connection.cursor()
        kept = session.info["cursor"] = (session.get_transaction(), connection, cursor)
    return kept[1], kept[2]


def fetch(session: Session, executable: Executable, parameters: dict[str, Any]) -> list[list]:
    """The rows ``executable`` (a module-level select) reads in the session's transaction."""
    return statement(executable, session.get_bind().dialect).fetch(session, parameters)


def fetch_together(session: Session, *queries: tuple[Executable, dict[str, Any]]) -> list:
    """The rows of each (select, parameters), the selects sent together: on PostgreSQL in one
    round trip (psycopg's pipeline mode; with the transaction's BEGIN, when it is the first),
    in order, each seeing what the one before it locked."""
    dialect = session.get_bind().dialect
    runs = [(statement(query, dialect), parameters) for query, parameters in queries]
    if dialect.name != "postgresql":
        return [compiled.fetch(session, parameters) for compiled, parameters in runs]
    dbapi = _cursor(session)[0].connection
    with dbapi.driver_connection.pipeline():
        sent = [
            (compiled, compiled.execute(session, parameters, dbapi.cursor()))
            for compiled, parameters in runs
        ]
    return [compiled.rows_of(cursor) for compiled, cursor in sent]


# Statements are made once per table and executed with parameters: building a statement (and
# its cache key) per row cost more than executing it.
@cache
def _insert(table: Table) -> Insert:
    return insert(table).returning(table.c.id)


@cache
def _update(table: Table) -> Update:
    """``UPDATE`` of the columns named by the parameters other than ``row_id``."""
    return update(table).where(table.c.id == bindparam("row_id"))


@cache
def _defaults(table: Table) -> dict[str, Any]:
    """The scalar defaults of the table's columns: what Core would insert for a column left out."""
    return {
        column.key: column.default.arg
        for column in table.c
        if column.default is not None and column.default.is_scalar
    }


@cache
def _unknown(table: Table) -> dict[str, None]:
    """The row's other columns: None, as far as Python knows (a server default is not read)."""
    return dict.fromkeys(column.key for column in table.c)


class Row:
    """One table row: ``row.column`` reads, ``row.column = value`` changes it (written at
    commit). Attributes that are not columns (a round's ``turns``) are set with :meth:`keep`."""

    def __init__(self, table: Table, values: Iterable[tuple[str, Any]]):
        object.__setattr__(self, "_table", table)
        object.__setattr__(self, "_changed", set())
        self.__dict__.update(values)

    def __setattr__(self, name: str, value: Any) -> None:
        if name not in self._table.c:
            raise AttributeError(f"{self._table.name} has no column {name!r}")
        self.__dict__[name] = value
        self._changed.add(name)

    def keep(self, name: str, value: Any) -> Any:
        """Hold ``value`` (rows read with this one, say) under ``name``; never written."""
        object.__setattr__(self, name, value)
        return value

    def __repr__(self) -> str:
        return f"<{self._table.name} row {self.__dict__.get('id')}>"


def track(session: Session, row: Row) -> Row:
    """Let ``session`` write the row's changes when it commits."""
    session.info.setdefault("rows", []).append(row)
    return row


def read(session: Session, table: Table, names: tuple[str, ...], values: Iterable) -> Row:
    """A row of ``table`` from the ``values`` of a query's columns ``names``, tracked."""
    return track(session, Row(table, zip(names, values, strict=True)))


def insert_row(session: Session, table: Table, **values: Any) -> Row:
    """Insert a row now (its id is needed by the rows that follow); returns it, tracked.
    Columns left out get their scalar defaults (as Core would give them)."""
    values = {**_defaults(table), **values}
    insert_ = statement(_insert(table), session.get_bind().dialect, tuple(sorted(values)))
    ((row_id,),) = insert_.fetch(session, values)
    row = Row(table, {**_unknown(table), **values}.items())
    row.__dict__["id"] = row_id
    return track(session, row)


def write_changed(session: Session) -> None:
    """The ``before_commit`` hook: one ``UPDATE`` per changed row, of the columns changed."""
    rows = session.info.get("rows")
    if not rows:
        return
    dialect = session.get_bind().dialect
    for row in rows:
        if row._changed:
            keys = tuple(sorted(row._changed))
            values = {name: row.__dict__[name] for name in keys}
            values["row_id"] = row.id
            statement(_update(row._table), dialect, keys).execute(session, values)
            row._changed.clear()
