"""Two people in one corridor (SPEC §7): the lobby, the paired turn, the partner who leaves.

On SQLite (the paired request locks both participants: docs/server.md says why PostgreSQL is
not covered yet)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update

from agents import rules
from server.models import Block, LobbyEntry, Pair, Participant, Round, Turn
from tests.server.conftest import Player, create_study, protocol_content

pytestmark = pytest.mark.parametrize("db_url", ["sqlite"], indirect=True)

#: One human block of 4 rounds, no practice; the lobby waits 30 s, then the Non-TE agent.
PAIRS = {
    "blocks": {"rounds": 4, "opponents": ["human"]},
    "practice": {"rounds": 0},
    "human": {"max_wait_seconds": 30, "fallback": "non_te", "lobby_idle_seconds": 10},
}


def pair_study(client, tmp_path, **human):
    sections = {**PAIRS, "human": {**PAIRS["human"], **human}}
    return create_study(client, protocol_content(tmp_path / "protocol", **sections))


class Person(Player):
    """A player enrolling from an address of their own (``address``)."""

    def __init__(self, client, code, address="10.0.0.1", url_params=None):
        own = TestClient(client.app, client=(address, 50000))
        super().__init__(own, code, url_params)
        self.client = client


def waiting(client, code, *addresses):
    people = [Person(client, code, address) for address in addresses]
    for person in people:
        person.to_play()
    return people


def test_the_first_waits_in_the_lobby_with_the_time_waited(client, tmp_path, clock):
    code = pair_study(client, tmp_path)
    (a,) = waiting(client, code, "10.0.0.1")
    game = a.start()
    assert game["status"] == "lobby" and game["round"] is None
    assert game["lobby"] == {"waited_seconds": 0.0, "max_wait_seconds": 30.0, "told": True}
    clock.advance(4)
    assert a.refresh()["game"]["lobby"]["waited_seconds"] == 4.0


def test_two_arrivals_are_paired_and_see_one_round_from_both_sides(client, tmp_path, clock, rows):
    code = pair_study(client, tmp_path)
    a, b = waiting(client, code, "10.0.0.1", "10.0.0.2")
    assert a.start()["status"] == "lobby"
    clock.advance(3)
    game_b = b.start()
    assert game_b["status"] == "outcome" and game_b["partner"] == "human"
    assert a.refresh()["game"]["status"] == "outcome"
    clock.advance(game_b["opens_in"])
    ga, gb = a.refresh()["game"], b.refresh()["game"]
    assert ga["status"] == gb["status"] == "turn"
    ra, rb = ga["round"], gb["round"]
    # each at the bottom, the other's start turned half a turn
    assert ra["participant_path"][0]["y"] == rb["participant_path"][0]["y"] == rules.ROWS - 1
    assert ra["opponent_path"][0] == {
        "x": 4 - rb["participant_path"][0]["x"], "y": 10 - rb["participant_path"][0]["y"],
    }  # fmt: skip
    (pair,) = rows(select(Pair.first_id, Pair.second_id, Pair.ended_at))
    ids = dict(rows(select(Participant.public_id, Participant.id)))
    assert pair == (ids[a.state["participant_id"]], ids[b.state["participant_id"]], None)
    objectives = dict(
        rows(
            select(
                Participant.public_id, Round.participant_objective + "/" + Round.opponent_objective
            )
            .join(Block, Block.participant_id == Participant.id)
            .join(Round, Round.block_id == Block.id)
        )
    )
    mine, theirs = objectives[a.state["participant_id"]].split("/")
    assert objectives[b.state["participant_id"]] == f"{theirs}/{mine}"
    assert ra["objective"] == mine and rb["objective"] == theirs


def started_pair(client, tmp_path, clock, **human):
    code = pair_study(client, tmp_path, **human)
    a, b = waiting(client, code, "10.0.0.1", "10.0.0.2")
    a.start()
    b.start()
    clock.advance(b.state["game"]["opens_in"])
    a.refresh()
    b.refresh()
    return code, a, b


def test_a_turn_resolves_when_both_moved_each_seeing_the_other_mirrored(client, tmp_path, clock):
    _, a, b = started_pair(client, tmp_path, clock)
    clock.advance(1)
    sent = a.move("left")
    assert sent["turn"] is None and sent["state"]["game"]["awaiting_partner"]
    # the partner sees nothing of it
    seen_by_b = b.refresh()["game"]
    assert seen_by_b["turn"] == 1 and not seen_by_b["awaiting_partner"]
    assert seen_by_b["last_turn"] is None
    assert a.move("left")["turn"] is None  # the same move again: idempotent
    a.move("right", expect=409)  # another move for the same turn: refused
    clock.advance(1)
    done = b.move("left")["turn"]
    assert done["participant_action"] == "left" and done["opponent_action"] == "right"
    mine = a.refresh()["game"]["last_turn"]
    assert mine["participant_action"] == "left" and mine["opponent_action"] == "right"
    assert mine["opponent_after"] == {
        "x": 4 - done["participant_after"]["x"], "y": 10 - done["participant_after"]["y"],
    }  # fmt: skip
    assert a.state["game"]["turn"] == b.state["game"]["turn"] == 2


def test_at_the_deadline_the_one_who_did_not_move_goes_straight(client, tmp_path, clock, rows):
    _, a, b = started_pair(client, tmp_path, clock)
    a.move("right")
    clock.advance(5.4)
    last = a.refresh()["game"]["last_turn"]
    assert last["participant_action"] == "right" and not last["timed_out"]
    assert last["opponent_action"] == "straight"
    theirs = b.refresh()["game"]["last_turn"]
    assert theirs["timed_out"] and theirs["opponent_action"] == "left"
    found = rows(
        select(
            Turn.timed_out,
            Turn.partner_timed_out,
            Turn.client_reaction_ms,
            Turn.partner_reaction_ms,
        )
        .where(Turn.resolved_at.is_not(None))
        .order_by(Turn.id)
    )
    assert sorted(found, key=str) == sorted(
        [(False, True, 420.0, None), (True, False, None, 420.0)], key=str
    )
