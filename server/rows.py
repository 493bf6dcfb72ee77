"""Rows as plain objects: read with Core queries, their changes written back as the session
commits.

A move reads a participant, their blocks and the latest two rounds with their turns, and
changes three or four of those rows. Through the ORM (identity map, attribute events, the unit
of work sorting its flush) that was most of a move's server time: in a profile under load, 60 %
of it was SQLAlchemy's ORM and 7 % the database itself (docs/server.md, "A move's queries"). A
:class:`Row` is its columns as attributes and notes which of them were set; just before the
session commits, each changed row is written in one ``UPDATE`` of those columns, so a route's
``session.commit()`` writes what the turn state machine changed, as with the ORM, and a session
closed without committing writes nothing. New rows are inserted at once (:func:`insert`), since
the rows that follow need their ids.

Only the sessions of :class:`server.db.Sessions` write rows (:func:`write_changed` is their
``before_commit`` hook); a row belongs to the session that read or inserted it.
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import cache
from typing import Any

from sqlalchemy import Insert, Table, Update, bindparam, insert, update
from sqlalchemy.orm import Session


# Statements are made once per table and executed with parameters: building a statement (and
# its cache key) per row cost more than executing it.
@cache
def _insert(table: Table) -> Insert:
    return insert(table)


@cache
def _update(table: Table) -> Update:
    """``UPDATE`` of the columns named by the parameters other than ``row_id``."""
    return update(table).where(table.c.id == bindparam("row_id"))


@cache
def _defaults(table: Table) -> dict[str, Any]:
    """What an INSERT that leaves a column out stores in it, as far as Python knows."""
    return {
        column.key: column.default.arg
        if column.default is not None and column.default.is_scalar
        else None
        for column in table.c
    }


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
    """Insert a row now (its id is needed by the rows that follow); returns it, tracked."""
    result = session.connection().execute(_insert(table), values)
    row = Row(table, {**_defaults(table), **values}.items())
    row.__dict__["id"] = result.inserted_primary_key[0]
    return track(session, row)


def write_changed(session: Session) -> None:
    """The ``before_commit`` hook: one ``UPDATE`` per changed row, of the columns changed."""
    rows = session.info.get("rows")
    if not rows:
        return
    connection = session.connection()
    for row in rows:
        if row._changed:
            values = {name: row.__dict__[name] for name in row._changed}
            connection.execute(_update(row._table), {"row_id": row.id, **values})
            row._changed.clear()
