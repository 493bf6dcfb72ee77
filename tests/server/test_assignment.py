"""Counterbalancing over arrivals: block orders, artefacts, objectives."""

from __future__ import annotations

import itertools
from collections import Counter

import pytest
from sqlalchemy import select

from agents.rules import OBJECTIVES
from server.models import Block, Participant
from server.services.assignment import round_setup
from tests.server.conftest import ADMIN, Player


def test_the_six_block_orders_are_used_equally_over_arrivals(client, study, rows):
    for _ in range(12):
        Player(client, study)
    counts = Counter(tuple(order) for (order,) in rows(select(Participant.block_order)))
    artefacts = Counter(
        rows(select(Block.opponent, Block.artefact_sha256).where(Block.position > 0))
    )
    assert len(counts) == 6 and set(counts.values()) == {2}
    # Two artefacts per type: each serves half of the participants.
    assert len(artefacts) == 6 and set(artefacts.values()) == {6}


def test_a_withdrawn_participants_order_goes_to_the_next_arrival(client, study):
    players = [Player(client, study) for _ in range(6)]
    monitor = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    order = monitor["participants"][2]["block_order"]
    r = client.delete(
        f"/api/admin/studies/{study}/participants/{players[2].state['participant_id']}",
        headers=ADMIN,
    )
    assert r.status_code == 200
    Player(client, study)
    monitor = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    assert monitor["participants"][-1]["block_order"] == order


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_round_setup_is_reproducible_and_balanced(seed):
    rounds = [round_setup(seed, 2, r, 4) for r in range(1, 101)]
    assert rounds == [round_setup(seed, 2, r, 4) for r in range(1, 101)]
    pairs = sorted(itertools.product(OBJECTIVES, OBJECTIVES))
    for g in range(0, 100, 4):
        assert sorted(r[:2] for r in rounds[g : g + 4]) == pairs
    starts = Counter(r[2] for r in rounds) + Counter(r[3] for r in rounds)
    assert set(starts) == set(range(5))
    assert rounds != [round_setup(seed + 1, 2, r, 4) for r in range(1, 101)]
