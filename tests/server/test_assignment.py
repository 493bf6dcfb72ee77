"""Counterbalancing over arrivals: block orders, artefacts, objectives."""

from __future__ import annotations

import csv
import io
import itertools
from collections import Counter

import numpy as np
import pytest
from sqlalchemy import select

from agents.rules import OBJECTIVES
from server.models import Block, Participant
from server.services.assignment import round_setup
from tests.server.conftest import ADMIN, Player, create_study, protocol_content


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


def test_an_abandoned_participants_order_goes_to_the_next_arrival(client, study, clock, rows):
    players = [Player(client, study) for _ in range(6)]
    clock.advance(10 * 60)
    for i, player in enumerate(players):
        if i != 2:
            player.refresh()
    clock.advance(6 * 60)  # 16 min since participant 2 was last seen, 6 min for the others
    monitor = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    assert [p["status"] for p in monitor["participants"]] == ["active"] * 2 + ["abandoned"] + [
        "active"
    ] * 3
    assert monitor["statuses"] == {"active": 5, "finished": 0, "abandoned": 1, "withdrawn": 0}
    newcomer = Player(client, study)
    monitor = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    assert monitor["participants"][-1]["block_order"] == monitor["participants"][2]["block_order"]
    text = client.get(f"/api/admin/studies/{study}/export/participants.csv", headers=ADMIN).text
    statuses = {r["participant_id"]: r["status"] for r in csv.DictReader(io.StringIO(text))}
    assert statuses[players[2].state["participant_id"]] == "abandoned"
    assert statuses[newcomer.state["participant_id"]] == "active"
    players[2].refresh()  # back after all: active again
    monitor = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    assert monitor["participants"][2]["status"] == "active"


def _one_step(player: Player, clock) -> bool:
    """The participant's next page (a whole block counts as one); True once finished."""
    stage = player.state["stage"]
    if stage == "demographics":
        player.state = player.post("/api/participant/demographics", {"age": 30, "gender": "Male"})
    elif stage == "instructions":
        player.state = player.post("/api/participant/instructions")
    elif stage == "play":
        player.play_block(clock)
    elif stage == "survey":
        player.survey()
    elif stage == "debrief":
        player.state = player.post("/api/participant/debrief")
    return player.state["stage"] == "complete"


def test_finished_participants_are_balanced_when_others_abandon(client, tmp_path, clock):
    """Arrivals, abandonments and completions interleaved, as a recruitment platform brings
    them: a new person arrives whenever fewer than the target are finished or active; about a
    third stop somewhere and never come back. The finishers' block orders and artefacts end
    balanced within 1."""
    quick = {
        "blocks": {"rounds": 1},
        "practice": {"rounds": 0},
        "timing": {"turn_seconds": 5.0, "grace_seconds": 0.3, "outcome_seconds": 0.0},
    }
    code = create_study(client, protocol_content(tmp_path / "p", **quick))
    rng = np.random.default_rng(11)
    target, people, quitters = 24, [], 0
    for _minute in range(400):
        monitor = client.get(f"/api/admin/studies/{code}/monitor", headers=ADMIN).json()
        statuses = monitor["statuses"]
        if statuses["finished"] >= target and statuses["active"] == 0:
            break
        if statuses["finished"] + statuses["active"] < target:
            player = Player(client, code)
            player.quits_after = int(rng.integers(0, 9)) if rng.random() < 0.35 else None
            quitters += player.quits_after is not None
            people.append(player)
        for player in people:
            steps = getattr(player, "steps", 0)
            if player.state["stage"] == "complete" or steps == player.quits_after:
                continue
            player.steps = steps + 1
            _one_step(player, clock)
        clock.advance(60)
    else:
        raise AssertionError("the study did not fill")
    finished = [p for p in monitor["participants"] if p["status"] == "finished"]
    assert len(finished) == target and quitters >= 6
    orders = Counter("|".join(p["block_order"]) for p in finished)
    assert len(orders) == 6 and max(orders.values()) - min(orders.values()) <= 1
    for opponent, used in monitor["balance"]["artefacts"].items():
        assert sum(used.values()) == target, opponent
        assert max(used.values()) - min(used.values()) <= 1, (opponent, used)
    assert monitor["balance"]["block_orders"] == dict(sorted(orders.items()))
