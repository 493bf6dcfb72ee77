"""The turn state machine: deadlines in the database, timeouts, idempotency, pauses."""

from __future__ import annotations

from sqlalchemy import select

from agents import rules
from server.models import Turn
from tests.server.conftest import Player, create_study, protocol_content


def test_a_move_is_committed_with_everything_spec_4_lists(client, study, clock, rows):
    player = Player(client, study)
    player.to_play()
    game = player.start()
    assert game["status"] == "turn" and game["turn"] == 1 and game["seconds_left"] == 5.0
    clock.advance(1.5)
    result = player.move("right")
    turn = result["turn"]
    assert turn["participant_action"] == "right" and not turn["timed_out"]
    start = game["round"]["participant_path"][0]
    assert turn["participant_after"] == {
        "x": rules.next_column(start["x"], rules.RIGHT),
        "y": start["y"] - 1,
    }
    (row,) = rows(
        select(
            Turn.participant_action,
            Turn.opponent_action,
            Turn.timed_out,
            Turn.client_reaction_ms,
            Turn.opponent_p_left + Turn.opponent_p_straight + Turn.opponent_p_right,
            Turn.opponent_te,
            Turn.opened_at,
            Turn.action_received_at,
            Turn.deadline,
        ).where(Turn.resolved_at.is_not(None))
    )
    assert row[0] == "right" and row[1] == turn["opponent_action"] and row[2] is False
    assert row[3] == 420.0 and abs(row[4] - 1) < 1e-9 and row[5] == 0.0  # practice: random
    assert row[6] < row[7] < row[8]


def test_no_input_moves_straight_and_marks_the_turn_timed_out(client, study, clock):
    player = Player(client, study)
    player.to_play()
    game = player.start()
    x = game["round"]["participant_path"][0]["x"]
    clock.advance(5.2)  # past the deadline but within the grace allowance: still open
    assert player.refresh()["game"]["turn"] == 1
    clock.advance(0.2)
    game = player.refresh()["game"]
    assert game["turn"] == 2 and game["last_turn"]["timed_out"]
    assert game["last_turn"]["participant_action"] == "straight"
    assert game["round"]["participant_path"][-1] == {"x": x, "y": 9}
    # The next turn opened when the timeout was decided, not when we looked.
    assert abs(game["seconds_left"] - (5.0 - 0.1)) < 1e-6


def test_a_late_move_for_a_timed_out_turn_is_refused(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()
    stale = player.state
    clock.advance(6)
    player.state = stale
    r = player.move("left", expect=409)
    assert "timed out" in r["detail"]


def test_refresh_resumes_the_same_turn_with_the_time_left(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()
    clock.advance(3.25)
    again = Player.__new__(Player)  # a new tab with the same token
    again.client, again.headers = client, player.headers
    game = again.refresh()["game"]
    assert game["turn"] == 1 and abs(game["seconds_left"] - 1.75) < 1e-6


def test_a_closed_tab_does_not_stop_the_clock(client, study, clock, rows):
    player = Player(client, study)
    player.to_play()
    player.start()
    clock.advance(2 * 5.3 + 1.0)  # two turns expire while nobody asks
    game = player.refresh()["game"]
    assert game["turn"] == 3
    assert rows("select count(*) from turns where timed_out") == [(2,)]


def test_a_repeated_move_is_idempotent_and_a_different_one_refused(client, study, clock, rows):
    player = Player(client, study)
    player.to_play()
    player.start()
    stale = player.state
    first = player.move("left")
    player.state = stale
    second = player.move("left")
    assert second["turn"] == first["turn"]
    player.state = stale
    assert "already played" in player.move("right", expect=409)["detail"]
    assert rows("select count(*) from turns where resolved_at is not null") == [(1,)]


def test_a_move_for_a_turn_that_is_not_open_is_refused(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()
    assert "not open" in player.move(expect=409, turn=3)["detail"]
    assert "not open" in player.move(expect=409, round=2)["detail"]
    assert "not open" in player.move(expect=409, block=2)["detail"]


def test_the_next_round_opens_after_the_outcome_display(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()
    for _ in range(rules.TURNS):
        result = player.move("straight")
    assert result["round_result"]["index"] == 1
    game = player.state["game"]
    assert game["status"] == "outcome" and game["opens_in"] == 1.0
    early = {"block": 0, "round": 2, "turn": 1, "action": "left"}
    r = client.post("/api/game/moves", json=early, headers=player.headers)
    assert r.status_code == 409 and "opens in" in r.json()["detail"]
    clock.advance(1.0)
    game = player.refresh()["game"]
    assert game["status"] == "turn" and game["round"]["index"] == 2 and game["seconds_left"] == 5


def test_an_absent_participant_plays_out_practice_and_waits_at_the_next_block(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()
    player.move("left")
    clock.advance(3600)  # two practice rounds are fewer than the three idle rounds of a pause
    state = player.refresh()
    assert state["stage"] == "play" and state["block"] == 1
    assert state["game"]["status"] == "ready"


def test_three_idle_rounds_pause_the_game_and_are_flagged(client, tmp_path, clock, rows):
    from tests.server.conftest import create_study, protocol_content

    code = create_study(
        client, protocol_content(tmp_path / "p", blocks={"rounds": 6}, practice={"rounds": 0})
    )
    player = Player(client, code)
    player.to_play()
    player.start()
    player.move("left")
    clock.advance(3600)
    game = player.refresh()["game"]
    assert game["status"] == "paused"
    flagged = rows('select "index", timed_out_turns from rounds where inactive order by 1')
    assert flagged == [(2, 5), (3, 5), (4, 5)]
    assert rows("select count(*) from rounds") == [(4,)]  # nothing played while paused
    assert player.move(expect=409, round=5, turn=1)["detail"]
    state = player.post("/api/game/resume")
    assert state["game"]["status"] == "turn" and state["game"]["round"]["index"] == 5
    assert state["game"]["seconds_left"] == 5.0


def test_the_game_view_gives_the_protocols_grace(client, tmp_path, clock):
    """The page asks for the decided turn once the grace is over (static/js/game.js)."""
    code = create_study(
        client,
        protocol_content(tmp_path, timing={"turn_seconds": 5.0, "grace_seconds": 1.7}),
    )
    player = Player(client, code)
    player.to_play()
    assert player.start()["grace_seconds"] == 1.7
    clock.advance(6.6)  # 1.6 s past the deadline: still within the grace
    assert player.refresh()["game"]["turn"] == 1
    player.move("left")  # accepted, and the answer's view gives the grace too
    assert player.state["game"]["turn"] == 2 and player.state["game"]["grace_seconds"] == 1.7
