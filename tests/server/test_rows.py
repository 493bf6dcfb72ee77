"""The participant's store (server.play.store): a row's changes are written by ``write``, one
UPDATE of the changed columns per row, and nothing unless its transaction commits."""

from __future__ import annotations

import pytest
from sqlalchemy import select, update

from server.play import store
from server.play.unit import begin
from tests.server.conftest import Player

PARTICIPANTS = store.PARTICIPANTS


def _stored(app, public_id: str) -> tuple:
    with app.state.engine.connect() as connection:
        query = select(PARTICIPANTS.c.gender, PARTICIPANTS.c.seed).where(
            PARTICIPANTS.c.public_id == public_id
        )
        return tuple(connection.execute(query).one())


def _unit(app, connection, player: Player):
    connection.begin()
    return begin(connection, app.state.pool, None, token_sha256=player.token_sha256)


def test_a_write_sends_only_the_columns_a_row_changed(app, client, study):
    player = Player(client, study)
    public_id = player.state["participant_id"]
    with app.state.sessions.connection() as connection:
        unit = _unit(app, connection, player)
        # Meanwhile, in the same transaction, the seed changes by another statement: a row
        # that wrote all its columns back would put the old seed back.
        connection.execute(
            update(PARTICIPANTS).where(PARTICIPANTS.c.id == unit.participant.id).values(seed=7)
        )
        unit.participant.gender = "renamed"
        assert store.changed(unit.participant) == {"gender": "renamed"}
        with store.watching() as seen:
            unit.store.write()
            unit.store.write()  # nothing changed since: nothing sent
        assert len(seen) == 1 and seen[0].startswith("UPDATE participants SET gender")
        assert store.changed(unit.participant) == {}
        connection.commit()
    assert _stored(app, public_id) == ("renamed", 7)


def test_nothing_is_kept_without_a_commit(app, client, study):
    player = Player(client, study)
    before = _stored(app, player.state["participant_id"])
    with app.state.sessions.connection() as connection:
        unit = _unit(app, connection, player)
        unit.participant.gender = "never"
        unit.store.write()
    assert _stored(app, player.state["participant_id"]) == before


def test_a_row_refuses_a_name_that_is_not_a_column(app, client, study):
    player = Player(client, study)
    with app.state.sessions.connection() as connection:
        unit = _unit(app, connection, player)
        with pytest.raises(AttributeError, match="nmae"):
            unit.participant.nmae = "typo"


def test_the_row_classes_are_the_models_tables():
    for cls in store.ROW_CLASSES:
        assert set(cls.keys) <= set(cls.table.c.keys()), cls
    assert set(store.TurnRow.keys) == set(store.TURNS.c.keys())


def test_a_move_is_two_reads_and_three_writes(app, client, study, clock):
    """A turn in mid-round: the participant with their blocks, the latest rounds with their
    turns; the turn resolved, the next one opened, the participant's move count; one commit."""
    player = Player(client, study)
    player.to_play()
    player.start()
    player.move("left")
    with store.watching() as seen:
        player.move("right")
    assert len(seen) == 5, seen
    assert "FROM participants JOIN blocks" in seen[0]
    assert "JOIN rounds ON" in seen[1] and "LEFT OUTER JOIN turns" in seen[1]
    writes = sorted(" ".join(q.split()[:3]).replace(" SET", "") for q in seen[2:])
    assert writes == ["INSERT INTO turns", "UPDATE participants", "UPDATE turns"]
