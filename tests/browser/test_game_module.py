"""static/js/game.js, the game logic without DOM, run in Chromium as the page runs it."""

from __future__ import annotations

import pytest
from playwright.sync_api import Page

pytestmark = pytest.mark.browser

VIEW = {
    "status": "turn",
    "block": 1,
    "practice": False,
    "rounds": 100,
    "participant_score": 3,
    "opponent_score": 2,
    "turn_seconds": 5,
    "grace_seconds": 0.3,
    "round": {
        "index": 7,
        "objective": "meet",
        "participant_path": [{"x": 2, "y": 10}, {"x": 1, "y": 9}],
        "opponent_path": [{"x": 4, "y": 0}, {"x": 4, "y": 1}],
    },
    "turn": 2,
    "seconds_left": 4.0,
    "opens_in": None,
    "last_turn": None,
    "last_round": None,
}


def run(page: Page, body: str, view=VIEW):
    return page.evaluate(
        f"""async (view) => {{
            const {{ Game }} = await import('/js/game.js');
            const game = new Game();
            {body}
        }}""",
        view,
    )


@pytest.fixture
def page_on_server(page: Page, short_server):
    page.goto(f"{short_server.base}/")
    return page


def test_a_move_names_the_open_turn_and_only_one_is_sent(page_on_server):
    move, again, waiting, retry = run(
        page_on_server,
        """game.load(view, 1000);
           const move = game.beginMove('right', 1500);
           const state = [move, game.beginMove('left', 1600), game.view(1600).waiting];
           game.moveFailed();  // refused or unanswered: the turn may be played again
           return [...state, game.beginMove('left', 1700)?.action];""",
    )
    assert move == {
        "block": 1,
        "round": 7,
        "turn": 2,
        "action": "right",
        "client_reaction_ms": 1500,  # 1 s had passed before the view arrived, 0.5 s since
    }
    assert again is None and waiting is True
    assert retry == "left"


def test_the_countdown_runs_from_the_time_the_server_gave(page_on_server):
    left, refresh, expired, bad, margin = run(
        page_on_server,
        """game.load(view, 1000);
           const { REFRESH_MARGIN_SECONDS } = await import('/js/game.js');
           return [game.secondsLeft(2500), game.refreshIn(2500),
                   game.beginMove('left', 5001), game.beginMove('up', 1200),
                   REFRESH_MARGIN_SECONDS];""",
    )
    # asked again once the server's grace is over, by a margin of at most a tenth of a second
    assert left == pytest.approx(2.5) and 0 < margin <= 0.1
    assert refresh == pytest.approx((2.5 + 0.3 + margin) * 1000)
    assert expired is None and bad is None


def test_the_page_waits_out_the_grace_the_server_gives(page_on_server):
    """The protocol's grace (up to 2 s) reaches the page in the game view."""
    refresh = run(
        page_on_server,
        "game.load(view, 1000); return game.refreshIn(2500);",
        {**VIEW, "grace_seconds": 2.0},
    )
    assert 2.5 + 2.0 < refresh / 1000 <= 2.5 + 2.0 + 0.1


def test_the_view_holds_what_the_renderer_draws(page_on_server):
    view = run(page_on_server, "game.load(view, 0); return game.view(1000);")
    assert view["participant"] == {"x": 1, "y": 9} and view["opponent"] == {"x": 4, "y": 1}
    assert view["participantTrail"] == [{"x": 2, "y": 10}]
    assert view["roundLabel"] == "Round 7 of 100" and view["objective"] == "meet"
    assert view["scores"] == {"participant": 3, "opponent": 2}
    assert view["fractionLeft"] == pytest.approx(3 / 5) and view["result"] is None


def test_before_the_first_round_the_label_counts_the_rounds(page_on_server):
    labels = [
        run(page_on_server, "game.load(view, 0); return game.view(0).roundLabel;", view)
        for view in ({**VIEW, "round": None, "rounds": 1}, {**VIEW, "round": None, "rounds": 3})
    ]
    assert labels == ["1 round", "3 rounds"]


def test_between_rounds_it_waits_for_the_next_round_to_open(page_on_server):
    outcome = {
        **VIEW,
        "status": "outcome",
        "turn": None,
        "seconds_left": None,
        "opens_in": 2.0,
        "last_round": {"index": 6, "success": True, "objective": "pass", "opponent_reaction": "ok"},
    }
    refresh, can, view = run(
        page_on_server,
        "game.load(view, 0); return [game.refreshIn(500), game.canMove(500), game.view(500)];",
        outcome,
    )
    assert refresh == pytest.approx(1500) and can is False
    assert view["result"]["success"] is True and view["reaction"] == "ok"


def test_in_the_lobby_no_timer_asks_the_held_request_does_and_the_wait_counts(page_on_server):
    """A hidden tab's timers are throttled: in the lobby the page asks from the held lobby
    request's answers (application.js), so the game schedules nothing."""
    lobby = {
        **VIEW,
        "status": "lobby",
        "round": None,
        "turn": None,
        "seconds_left": None,
        "lobby": {"waited_seconds": 4.0, "max_wait_seconds": 120.0, "told": True},
        "partner": None,
        "awaiting_partner": False,
    }
    refresh, can, view, hold = run(
        page_on_server,
        """game.load(view, 1000);
           const { LOBBY_HOLD_SECONDS: hold } = await import('/js/game.js');
           return [game.refreshIn(1500), game.canMove(1500), game.view(3500), hold];""",
        lobby,
    )
    assert refresh is None and can is False
    assert 5 <= hold <= 25  # the server holds a lobby request at most 25 s
    # the wait runs on between the server's answers
    assert view["lobby"] == {"waited": pytest.approx(6.5), "max": 120.0, "told": True}
    assert view["status"] == "lobby" and view["partner"] is None


def test_after_ones_move_it_asks_often_until_the_partners_move_comes(page_on_server):
    """awaiting_partner: no second move (even after a reload, with no move of its own sent),
    the page waits, and asks again soon rather than at the deadline."""
    awaiting = {**VIEW, "awaiting_partner": True, "partner": "human"}
    refresh, can, move, view, poll = run(
        page_on_server,
        """game.load(view, 1000);
           const { PARTNER_POLL_MS } = await import('/js/game.js');
           return [game.refreshIn(1500), game.canMove(1500), game.beginMove('left', 1500),
                   game.view(1500), PARTNER_POLL_MS];""",
        awaiting,
    )
    assert refresh == poll and poll < 1000 and can is False and move is None
    assert view["waiting"] is True and view["awaitingPartner"] is True
    assert view["partner"] == "human" and view["secondsLeft"] == pytest.approx(3.5)
    # with no grace, near the deadline it asks at the deadline, not later
    late = run(
        page_on_server,
        "game.load(view, 0); return game.refreshIn(3900);",
        {**awaiting, "grace_seconds": 0},
    )
    assert late == pytest.approx((0.1 + 0.05) * 1000)
    # the partner's move in, the turn resolved: the next turn may be played
    free = run(page_on_server, "game.load(view, 0); return game.canMove(100);", VIEW)
    assert free is True
