"""Two people in one corridor (SPEC §7): the lobby, the paired turn, the partner who leaves.

On SQLite and PostgreSQL, one request at a time (two at once: tests/e2e/test_pair_faults.py)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update

from agents import rules
from server.models import Block, LobbyEntry, Pair, Participant, Round, Turn
from tests.server.conftest import ADMIN, Player, create_study, protocol_content
from tests.server.test_export import table

pytestmark = pytest.mark.parametrize("db_url", ["sqlite", "postgresql"], indirect=True)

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


def sound(app) -> None:
    """``corridor check`` finds nothing wrong in the database (positions chain, scores add up,
    every finished block has its rounds)."""
    from sqlalchemy.orm import Session

    from server.services.integrity import check

    with Session(app.state.engine) as session:
        report = check(session)
    assert report.errors == [], report.errors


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


def test_nobody_comes_the_fallback_agent_takes_the_seat(client, tmp_path, clock, rows):
    code = pair_study(client, tmp_path)
    (a,) = waiting(client, code, "10.0.0.1")
    a.start()
    clock.advance(29)
    assert a.refresh()["game"]["status"] == "lobby"
    clock.advance(1)
    game = a.refresh()["game"]
    assert game["status"] == "turn" and game["partner"] == "agent"
    a.move("left")  # an agent answers at once
    assert a.state["game"]["turn"] == 2
    assert rows(select(Round.partner_kind, Round.partner_public_id)) == [("agent_fallback", None)]
    assert rows(select(LobbyEntry.outcome)) == [("fallback",)]


def test_nobody_comes_and_skip_skips_the_block(client, tmp_path, clock, rows, app):
    code = pair_study(client, tmp_path, max_wait_seconds=5, fallback="skip")
    (a,) = waiting(client, code, "10.0.0.1")
    a.start()
    clock.advance(5)
    assert a.refresh()["stage"] == "debrief"  # the only block: no rounds, no survey
    assert rows(select(Round.id)) == [] and rows(select(LobbyEntry.outcome)) == [("skip",)]
    assert a.post("/api/participant/debrief")["stage"] == "complete"
    sound(app)


def test_one_address_is_never_paired(client, tmp_path, clock):
    """(One recruitment id is one participant of a study: the unique index sees to it.)"""
    code = pair_study(client, tmp_path)
    a = Person(client, code, "10.0.0.1")
    same_address = Person(client, code, "10.0.0.1")
    for p in (a, same_address):
        p.to_play()
        assert p.start()["status"] == "lobby"
    other = Person(client, code, "10.0.0.9")
    other.to_play()
    assert other.start()["status"] == "outcome"  # paired with the first
    assert a.refresh()["game"]["status"] == "outcome"
    assert same_address.refresh()["game"]["status"] == "lobby"


def test_who_stops_asking_or_leaves_frees_the_seat(client, tmp_path, clock, rows):
    code = pair_study(client, tmp_path)
    gone, left, c = waiting(client, code, "10.0.0.1", "10.0.0.2", "10.0.0.3")
    gone.start()
    clock.advance(11)  # no request for longer than lobby_idle_seconds
    left.start()
    assert left.post("/api/game/leave")["game"]["status"] == "ready"
    left.post("/api/game/leave", expect=409)
    assert c.start()["status"] == "lobby"  # neither of them
    assert sorted(rows(select(LobbyEntry.outcome)), key=str) == [("idle",), ("left",), (None,)]
    left.start()
    assert left.state["game"]["status"] == "outcome"  # back, and paired with c


@pytest.mark.parametrize("fallback", ["non_te", "skip"])
def test_a_partner_who_drops_out_is_replaced_by_the_agent_after_the_idle_rule(
    client, tmp_path, clock, rows, app, fallback
):
    """... or, with ``skip``, the block ends with the round that paused them."""
    sections = {**PAIRS, "blocks": {"rounds": 6, "opponents": ["human"]},
                "human": {**PAIRS["human"], "fallback": fallback},
                "timing": {"idle_rounds_before_pause": 2, "outcome_seconds": 1.0}}  # fmt: skip
    code = create_study(client, protocol_content(tmp_path / "p2", **sections))
    a, b = waiting(client, code, "10.0.0.1", "10.0.0.2")
    a.start()
    b.start()
    clock.advance(1)
    # round 1 together; then b closes the tab: a plays on alone, b's turns time out
    for _ in range(5):
        a.refresh()
        b.refresh()
        a.move("left")
        b.move("left")
    clock.advance(1)
    a.refresh()
    rounds_seen = []
    while a.state["stage"] == "play":
        game = a.state["game"]
        if game["status"] == "outcome":
            clock.advance(game["opens_in"])
            a.refresh()
            continue
        rounds_seen.append((game["round"]["index"], game["partner"]))
        a.move("straight")
        if not a.state["game"] or not a.state["game"]["awaiting_partner"]:
            continue
        clock.advance(5.4)  # b never moves
        a.refresh()
    assert a.state["stage"] == "survey"
    kinds = rows(
        select(Round.index, Round.partner_kind, Round.partner_inactive)
        .join(Block).join(Participant)
        .where(Participant.public_id == a.state["participant_id"]).order_by(Round.index)
    )  # fmt: skip
    together = [(1, "human", False), (2, "human", True), (3, "human", True)]
    after = [(i, "agent_fallback", False) for i in (4, 5, 6)] if fallback == "non_te" else []
    assert kinds == together + after
    assert b.refresh()["game"]["status"] == "paused"
    assert rows(select(Pair.end_reason)) == [("left",)]
    b.state = b.post("/api/game/resume")  # b comes back: the agent plays them (skip: over)
    if fallback == "non_te":
        assert b.state["game"]["partner"] == "agent" and b.state["game"]["round"]["index"] == 4
    else:
        assert b.state["stage"] == "survey"
    sound(app)


def test_one_sides_token_never_reaches_another_pair(client, tmp_path, clock, rows, app):
    """A block pointing at a pair it is not a seat of is refused: without the seat check, a's
    move would resolve c's and d's turn."""
    _, a, _ = started_pair(client, tmp_path, clock)
    code2 = pair_study(client, tmp_path / "other")
    c, d = waiting(client, code2, "10.0.1.1", "10.0.1.2")
    c.start()
    d.start()
    clock.advance(1)
    c.refresh()
    d.refresh()
    d.move("left")
    (theirs,) = rows(select(Pair.id).where(Pair.first_id != rows(select(Pair.first_id))[0][0]))
    ids = dict(rows(select(Participant.public_id, Participant.id)))
    with app.state.engine.begin() as connection:
        connection.execute(
            update(Block).where(Block.participant_id == ids[a.state["participant_id"]])
            .values(pair_id=theirs[0])
        )  # fmt: skip
    before = rows(select(Turn.id, Turn.resolved_at, Turn.participant_action).order_by(Turn.id))
    a.move("left", expect=409)
    after = rows(select(Turn.id, Turn.resolved_at, Turn.participant_action).order_by(Turn.id))
    assert [t for t in after if t[0] != before[0][0]] == [t for t in before if t[0] != before[0][0]]
    assert c.refresh()["game"]["turn"] == 1 and not c.state["game"]["awaiting_partner"]


def play_together(clock, a, b, action_a="left", action_b="right"):
    """Both play every turn of the block to its end."""
    while a.state["stage"] == "play":
        a.refresh()
        b.refresh()
        if a.state["stage"] != "play":
            break
        game = a.state["game"]
        if game["status"] == "outcome":
            clock.advance(game["opens_in"])
            continue
        a.move(action_a, client_reaction_ms=300.0)
        b.move(action_b, client_reaction_ms=700.0)


def test_the_export_holds_each_persons_rows_from_their_own_side(client, tmp_path, clock):
    code, a, b = started_pair(client, tmp_path, clock)
    play_together(clock, a, b)
    assert a.state["stage"] == b.state["stage"] == "survey"
    rounds = table(client, code, "rounds")
    ids = a.state["participant_id"], b.state["participant_id"]
    assert {(r["participant_id"], r["partner_id"]) for r in rounds} == {ids, ids[::-1]}
    assert {r["partner_kind"] for r in rounds} == {"human"} and len(rounds) == 8
    assert {r["opponent"] for r in rounds} == {"human"} and {
        r["artefact_sha256"] for r in rounds
    } == {""}
    by = {(r["participant_id"], r["round_index"]): r for r in rounds}
    for index in "1234":
        mine, theirs = by[ids[0], index], by[ids[1], index]
        assert mine["own_objective"] == theirs["opponent_objective"]
        assert (
            mine["success"] == theirs["opponent_success"] and mine["outcome"] == theirs["outcome"]
        )
    turns = table(client, code, "turns")
    assert len(turns) == 40
    for t in turns:
        own, partner = ("300.0", "700.0") if t["participant_id"] == ids[0] else ("700.0", "300.0")
        assert (t["client_reaction_ms"], t["partner_reaction_ms"]) == (own, partner)
        assert t["partner_timed_out"] == "0"
        assert t["opponent_action"] == ("left" if t["participant_id"] == ids[0] else "right")
    sound(client.app)


def test_the_monitor_and_report_of_a_study_with_a_human_block_answer(client, tmp_path, clock):
    """The shipped example (a human block among agent blocks): the console's monitor reads it
    with participants waiting and paired (its lobby view is still to come)."""
    import json

    from study_protocol.loader import STUDY_PROTOCOLS

    sections = json.loads((STUDY_PROTOCOLS / "pairs.json").read_text())
    sections = {k: v for k, v in sections.items() if k in ("blocks", "human", "texts")}
    sections["blocks"] = {**sections["blocks"], "rounds": 2}
    sections["practice"] = {"rounds": 0}
    code = create_study(client, protocol_content(tmp_path / "protocol", **sections))
    people = waiting(client, code, "10.0.0.1", "10.0.0.2", "10.0.0.3")
    for person in people:
        person.start()
    r = client.get(f"/api/admin/studies/{code}/monitor", headers=ADMIN)
    assert r.status_code == 200, r.text
    assert r.json()["opponents"] == ["non_te", "human", "pos_te"]


def withdraw(client, code, person_id: str) -> None:
    """The experimenter withdraws the participant (their rows erased, their seat emptied)."""
    r = client.request(
        "DELETE", f"/api/admin/studies/{code}/participants/{person_id}",
        json={"reason": "asked"}, headers=ADMIN,
    )  # fmt: skip
    assert r.status_code == 200, r.text


@pytest.mark.parametrize("fallback", ["non_te", "skip"])
def test_a_partner_withdrawn_mid_round_leaves_the_other_to_finish(
    client, tmp_path, clock, rows, fallback, app
):
    """Withdrawn (their rows erased, their seat emptied): the other's next move finds no
    partner; the agent plays on, or with ``skip`` the partner goes straight to the round's end
    and the block ends there."""
    code, a, b = started_pair(client, tmp_path, clock, fallback=fallback)
    a.move("left")
    withdraw(client, code, b.state["participant_id"])
    assert rows(select(Pair.first_id, Pair.second_id))[0][1] is None
    clock.advance(5.4)
    game = a.refresh()["game"]
    assert game["turn"] == 2 and game["last_turn"]["opponent_action"] in (
        "left",
        "straight",
        "right",
    )
    while a.state["stage"] == "play":
        if a.state["game"]["status"] == "outcome":
            clock.advance(a.state["game"]["opens_in"])
            a.refresh()
            continue
        a.move("straight")
    assert a.state["stage"] == "survey"
    kinds = [k for (k,) in rows(select(Round.partner_kind).order_by(Round.index))]
    assert kinds == (["agent_fallback"] * 4 if fallback == "non_te" else ["agent_fallback"])
    sound(app)


def test_the_database_view_has_the_partner_for_analysis(client, tmp_path, clock, rows):
    """round_export (``corridor analyze --db``) holds partner_id and partner_kind as the CSV."""
    code, a, b = started_pair(client, tmp_path, clock)
    play_together(clock, a, b)
    csv_rows = {(r["participant_id"], r["partner_id"], r["partner_kind"])
                for r in table(client, code, "rounds")}  # fmt: skip
    view = set(rows("select participant_id, partner_id, partner_kind from round_export"))
    assert view == csv_rows and len(view) == 2


def test_a_withdrawn_partner_is_no_longer_named_in_the_others_rounds(client, tmp_path, clock, rows):
    """Erasure: the partner's rounds stop naming the withdrawn person's code (the one the debrief
    tells them to quote) and name one new pseudonym, so they still share one partner."""
    code, a, b = started_pair(client, tmp_path, clock)
    play_together(clock, a, b)
    gone = b.state["participant_id"]
    withdraw(client, code, gone)
    named = {p for (p,) in rows(select(Round.partner_public_id))}
    assert len(named) == 1 and gone not in named and None not in named
    assert {row["partner_id"] for row in table(client, code, "rounds")} == named


def lobby_of(client, code, **params):
    r = client.get(f"/api/admin/studies/{code}/monitor", headers=ADMIN, params=params)
    assert r.status_code == 200, r.text
    return r.json()["lobby"]


def test_the_monitor_shows_the_lobby_waits_pairs_and_fallbacks(client, tmp_path, clock):
    """One seated by the agent after the longest wait (30 s), a pair (waits 2 and 0 s), one
    who left, one silent for the idle time (closed by the next arrival), one waiting now."""
    code = pair_study(client, tmp_path)
    f, a, b, g, i, w = waiting(client, code, *(f"10.0.0.{n}" for n in range(1, 7)))
    ids = {n: p.state["participant_id"] for n, p in zip("fabgiw", (f, a, b, g, i, w), strict=True)}
    assert lobby_of(client, code)["blocks"][0]["waiting"] == []
    f.start()
    for _ in range(3):
        clock.advance(10)
        f.refresh()  # polled within the idle time: still waiting, until the longest wait
    assert f.state["game"]["partner"] == "agent"
    clock.advance(1)
    a.start()
    clock.advance(2)
    b.start()
    clock.advance(1)
    g.start()
    clock.advance(6)
    g.post("/api/game/leave")
    clock.advance(1)
    i.start()
    clock.advance(11)  # i is silent for longer than lobby_idle_seconds
    assert w.start()["status"] == "lobby"
    clock.advance(4)
    lobby = lobby_of(client, code)
    assert (lobby["max_wait_seconds"], lobby["lobby_idle_seconds"], lobby["fallback"]) == (
        30.0, 10.0, "non_te",
    )  # fmt: skip
    (block,) = lobby["blocks"]
    assert block["waiting"] == [
        {"participant_id": ids["w"], "block": block["block"], "waited_seconds": 4.0,
         "seen_seconds_ago": 4.0, "silent": False},
    ]  # fmt: skip
    assert block["pairs_made"] == 1
    (pair,) = block["pairs"]
    assert pair["participant_ids"] == [ids["a"], ids["b"]] and pair["state"] == "playing"
    assert block["fallbacks"] == {"agent": 1, "skipped": 0, "partner_lost": 0, "left": 1, "idle": 1}
    assert block["waits"] == 3  # f (30 s), a (2 s), b (0 s)
    assert (block["mean_wait_seconds"], block["max_wait_seconds"]) == (round(32 / 3, 1), 30.0)
    clock.advance(7)  # w silent too: still listed, their seat marked free
    (silent,) = lobby_of(client, code)["blocks"][0]["waiting"]
    assert silent["silent"] and silent["waited_seconds"] == 11.0


def test_the_monitors_lobby_counts_a_skip_and_a_partner_lost(client, tmp_path, clock):
    """With ``skip``: a wait that skips the block, and a pair whose second seat is withdrawn."""
    code, a, b = started_pair(client, tmp_path, clock, fallback="skip", max_wait_seconds=5)
    (c,) = waiting(client, code, "10.0.0.3")
    c.start()
    clock.advance(5)
    assert c.refresh()["stage"] == "debrief"
    a.move("left")
    withdraw(client, code, b.state["participant_id"])
    clock.advance(5.4)
    a.refresh()  # a's turn finds no partner: the block ends with this round
    (block,) = lobby_of(client, code)["blocks"]
    assert block["fallbacks"] == {"agent": 0, "skipped": 1, "partner_lost": 1, "left": 0, "idle": 0}
    (pair,) = block["pairs"]
    assert pair["participant_ids"] == [a.state["participant_id"], None]
    assert pair["state"] == "withdrawn" and block["waits"] == 2  # a's and c's (b's erased)


def test_a_study_without_human_blocks_has_no_lobby(client, study):
    assert lobby_of(client, study) is None


def alone_to_the_end(person, clock):
    """Play the study through with nobody else there: each lobby waits out the longest wait."""
    while person.state["stage"] != "complete":
        stage, game = person.state["stage"], person.state["game"]
        if stage == "survey":
            person.survey(3)
        elif stage != "play":
            person.state = person.post("/api/participant/debrief")
        elif game["status"] == "ready":
            person.start()
        elif game["status"] == "lobby":
            clock.advance(game["lobby"]["max_wait_seconds"])
            person.refresh()
        elif game["status"] == "outcome":
            clock.advance(game["opens_in"])
            person.refresh()
        else:
            person.move("left")


@pytest.mark.parametrize("fallback", ["non_te", "skip"])
def test_the_funnel_and_balance_count_human_blocks(client, tmp_path, clock, fallback):
    """A finisher whose human block nobody came to: with ``skip`` the funnel says they skipped
    it and the balance lists no artefact for it (it had the placeholder ``human``); with the
    agent, the fallback's artefact; both say who sat across at the block's end."""
    human = {**PAIRS["human"], "fallback": fallback, "max_wait_seconds": 5}
    sections = {**PAIRS, "blocks": {"rounds": 2, "opponents": ["human", "non_te"]}, "human": human}
    code = create_study(client, protocol_content(tmp_path / "p", **sections))
    (a,) = waiting(client, code, "10.0.0.1")
    alone_to_the_end(a, clock)
    waiting(client, code, "10.0.0.2")  # b: at block 1, not yet started
    m = client.get(f"/api/admin/studies/{code}/monitor", headers=ADMIN).json()
    (person,) = [p for p in m["participants"] if p["participant_id"] == a.state["participant_id"]]
    (human,) = [blk for blk in person["blocks"] if blk["opponent"] == "human"]
    skipped = {s["step"]: s["skipped"] for s in m["funnel"]}
    assert skipped == {
        "enrolled": 0, "block1": 0, "block2": 0, "finished": 0,
        **({f"block{human['position']}": 1} if fallback == "skip" else {}),
    }  # fmt: skip
    assert [s["reached"] for s in m["funnel"]] == [2, 2, 1, 1]
    artefacts = m["balance"]["artefacts"]
    if fallback == "skip":
        assert "human" not in artefacts and m["balance"]["partners"] == {"skipped": 1}
    else:
        assert artefacts["human"] == {human["artefact_sha256"]: 1}
        assert m["balance"]["partners"] == {"agent_fallback": 1}
    assert sorted(artefacts) == (["human", "non_te"] if fallback != "skip" else ["non_te"])


def test_the_fallback_agents_artefacts_are_balanced_over_the_human_blocks(client, tmp_path, rows):
    """Each human block holds its fallback agent's artefact, the least used among the human
    blocks (they were counted among the agent's own blocks: every human block had one)."""
    from collections import Counter

    sections = {**PAIRS, "blocks": {"rounds": 2, "opponents": ["human", "non_te"]}}
    code = create_study(client, protocol_content(tmp_path / "p", **sections))
    for k in range(8):
        Person(client, code, f"10.0.0.{k}")
    found = rows(select(Block.opponent, Block.artefact_sha256))
    for kind in ("human", "non_te"):
        counts = Counter(sha for opponent, sha in found if opponent == kind)
        assert sorted(counts.values()) == [4, 4], (kind, counts)
