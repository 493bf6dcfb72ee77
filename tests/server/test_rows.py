"""Rows read with Core (server.rows): changes are written as the session commits, one UPDATE of
the changed columns per row, and nothing without a commit."""

from __future__ import annotations

import pytest
from sqlalchemy import select, update

from server import rows
from server.models import Study
from tests.server.conftest import Player

STUDIES = Study.__table__


def _read(session, code: str) -> rows.Row:
    (values,) = session.connection().execute(
        select(STUDIES.c.id, STUDIES.c.name, STUDIES.c.seed).where(STUDIES.c.code == code)
    )
    return rows.read(session, STUDIES, ("id", "name", "seed"), values)


def _stored(app, code: str) -> tuple:
    with app.state.engine.connect() as connection:
        query = select(STUDIES.c.name, STUDIES.c.seed).where(STUDIES.c.code == code)
        return tuple(connection.execute(query).one())


def test_a_commit_writes_only_the_columns_a_row_changed(app, client, study):
    with app.state.sessions() as session:
        row = _read(session, study)
        # Meanwhile, in the same transaction, the seed changes by another statement: a row
        # that wrote all its columns back would put the old seed back.
        session.connection().execute(
            update(STUDIES).where(STUDIES.c.id == row.id).values(seed=12345)
        )
        row.name = "renamed"
        assert row.name == "renamed" and row.seed != 12345
        session.commit()
    assert _stored(app, study) == ("renamed", 12345)


def test_nothing_is_written_without_a_commit(app, client, study):
    before = _stored(app, study)
    with app.state.sessions() as session:
        _read(session, study).name = "never"
    assert _stored(app, study) == before


def test_a_row_refuses_a_name_that_is_not_a_column(app, client, study):
    with app.state.sessions() as session:
        row = _read(session, study)
        with pytest.raises(AttributeError, match="no column 'nmae'"):
            row.nmae = "typo"


def test_a_move_is_two_reads_and_three_writes(app, client, study, clock):
    """A turn in mid-round: the participant with their blocks, the latest rounds with their
    turns; the turn resolved, the next one opened, the participant's move count; one commit."""
    from tests.server.test_admin import statements

    player = Player(client, study)
    player.to_play()
    player.start()
    player.move("left")
    with statements() as seen:
        player.move("right")
    queries = [s for s in seen if not s.startswith("BEGIN")]
    assert len(queries) == 5, queries
    assert "FROM participants JOIN blocks" in queries[0]
    assert "JOIN rounds ON" in queries[1] and "LEFT OUTER JOIN turns" in queries[1]
    writes = sorted(" ".join(q.split()[:3]).replace(" SET", "") for q in queries[2:])
    assert writes == ["INSERT INTO turns", "UPDATE participants", "UPDATE turns"]
