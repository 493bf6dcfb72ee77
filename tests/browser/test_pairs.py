"""Two people in one corridor (issue 30) through the real page in Chromium: two browser
contexts, each behind its own address (a proxy's X-Forwarded-For, as a deployment behind one
sees them), wait in the lobby, are paired, play a human block to the end, are paired anew for
the second, and one closes their page mid-block: the other finishes against the fallback agent.
The export has both."""

from __future__ import annotations

import csv
import io
import re
import time

import httpx
import pytest
from playwright.sync_api import Browser, Page, expect

from tests.browser.conftest import KEYS, assert_accessible, enter_study, start_server
from tests.conftest import ADMIN_TOKEN, new_person

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROUNDS = 3
TURN_SECONDS = 4.0


@pytest.fixture
def server(tmp_path):
    s = start_server(
        tmp_path / "pairs",
        env={"CORRIDOR_TRUSTED_PROXIES": "127.0.0.1"},
        practice={"rounds": 0},
        blocks={"rounds": ROUNDS, "opponents": ["human", "human"]},
        timing={
            "turn_seconds": TURN_SECONDS,
            "outcome_seconds": 0.5,
            "idle_rounds_before_pause": 1,
        },
        human={"max_wait_seconds": 90.0, "fallback": "non_te", "told": True},
        completion={"code": "CORRIDOR-PAIRS"},
    )
    yield s
    s.stop()


def person(browser: Browser, address: str) -> Page:
    context = browser.new_context(extra_http_headers={"X-Forwarded-For": address})
    page = context.new_page()
    page.set_viewport_size({"width": 1100, "height": 850})
    return page


def monitor(browser: Browser, base: str) -> Page:
    """The experimenter's console on the study's monitor, in a browser of its own."""
    console = browser.new_context().new_page()
    console.set_viewport_size({"width": 1200, "height": 900})
    console.goto(f"{base}/admin.html#token={ADMIN_TOKEN}")
    expect(console.locator("[data-lobby]")).to_be_visible()
    return console


def game(page: Page) -> dict:
    """What the game screen shows now: its state, and the cells of both tiles."""
    return page.evaluate(
        """() => {
            const g = document.querySelector('#game');
            const at = (who) => {
                const c = g.querySelector(`.tile.${who}`)?.closest('.cell');
                return c ? [Number(c.dataset.x), Number(c.dataset.y)] : null;
            };
            return {hidden: g.hidden, status: g.dataset.status, turn: g.dataset.turn,
                    waiting: g.dataset.waiting, awaiting: g.dataset.awaiting,
                    partner: g.dataset.partner, you: at('you'), them: at('opponent'),
                    overlay: !g.querySelector('[data-overlay]').hidden};
        }"""
    )


def wait_open_turn(page: Page, turn: str) -> None:
    page.wait_for_function(
        """t => { const g = document.querySelector('#game');
                  return g.dataset.turn === t && g.dataset.waiting === 'false'; }""",
        arg=turn,
        timeout=20000,
    )


def mirrored(position):
    x, y = position
    return [4 - x, 10 - y]


def play_together(pages: list[Page], stop, limit: float = 90) -> int:
    """Each page presses a key for each open turn of theirs until ``stop(page)`` holds for
    every page (a page that stops early stops pressing). Whenever both pages show one turn,
    each sees the other's tile where the other sees its own, turned half a turn. Returns how
    many times that was seen."""
    done = [set() for _ in pages]
    k = seen = 0
    deadline = time.monotonic() + limit
    while not all(stop(p) for p in pages):
        assert time.monotonic() < deadline, [game(p) for p in pages]
        shown = [game(p) for p in pages]
        if len(pages) == 2 and shown[0]["status"] == shown[1]["status"] == "turn":
            one, two = shown
            if one["turn"] == two["turn"] and None not in (one["you"], two["you"]):
                assert one["them"] == mirrored(two["you"]), shown
                assert two["them"] == mirrored(one["you"]), shown
                seen += 1
        for i, p in enumerate(pages):
            g = shown[i]
            if g["hidden"] or g["overlay"] or g["status"] != "turn" or g["waiting"] != "false":
                continue
            if g["turn"] in done[i] or stop(p):
                continue
            done[i].add(g["turn"])
            p.keyboard.press(KEYS[k % 3])
            k += 1
        pages[0].wait_for_timeout(60)
    return seen


def listen(page: Page) -> None:
    """From now on ``window.said`` holds everything the live region said."""
    page.evaluate(
        """() => {
            const live = document.querySelector('[data-live]');
            window.said = [];
            new MutationObserver(() => window.said.push(live.textContent))
                .observe(live, {childList: true, characterData: true, subtree: true});
        }"""
    )


def said(page: Page, words: str) -> None:
    page.wait_for_function("w => window.said.some((s) => s.includes(w))", arg=words, timeout=10000)


def answer_survey(page: Page, block: int) -> None:
    expect(page.locator("h2")).to_have_text(f"About opponent {block} of 2")
    for item in page.locator("fieldset.likert").all():
        item.locator("label").nth(2).click()
    page.keyboard.press("Enter")


def test_two_people_play_a_block_then_one_leaves_and_the_agent_takes_the_seat(
    browser: Browser, server, shots
):
    s = server
    a, b = person(browser, "198.51.100.7"), person(browser, "203.0.113.9")
    errors = []
    for p in (a, b):
        p.on("pageerror", errors.append)
    lobby, leave = a.locator("[data-test=lobby]"), a.locator("[data-test=leave]")

    # A waits alone: the lobby says so, counts the time, and lets A stop waiting.
    enter_study(a, s.base, s.study, "31", "Female")
    expect(a.locator("[data-test=overlay-button]")).to_be_visible()
    a.keyboard.press("Enter")
    expect(lobby.locator("h2")).to_have_text("Waiting for another participant")
    expect(lobby).to_contain_text("If nobody comes within 1:30, the study goes on without them.")
    expect(leave).to_be_focused()
    expect(a.locator("[data-test=lobby-waited]")).not_to_have_text("0:00", timeout=5000)
    assert_accessible(a, "the lobby")
    shots.take(a, "pairs-lobby")
    # The experimenter's monitor has A in the lobby of block 1 (its rows: blocks 1 and 2).
    console = monitor(browser, s.base)
    lobby_row = console.locator("[data-lobby-blocks] tbody tr").first
    waiting_a = s.admin.get(f"/api/admin/studies/{s.study}/monitor").json()["lobby"]
    (code_a,) = [w["participant_id"] for w in waiting_a["blocks"][0]["waiting"]]
    expect(lobby_row.locator("[data-test=lobby-waiting]")).to_contain_text(code_a)
    leave.click()
    expect(lobby).to_be_hidden()
    # ... and, live, nobody waiting any more: a wait that ended in Leave.
    expect(lobby_row.locator("[data-test=lobby-left]")).to_have_text("1 left, 0 silent")
    expect(lobby_row.locator("[data-test=lobby-waiting]")).to_have_text("nobody")
    console.context.close()  # its polls stay out of the timed turns
    expect(a.locator("[data-test=overlay-button]")).to_be_visible()  # Start again
    a.keyboard.press("Enter")
    expect(a.locator("[data-test=lobby-waited]")).to_have_text("0:00")  # a new wait

    # B arrives: paired, both at the bottom, the other at the top.
    enter_study(b, s.base, s.study, "45", "Male")
    expect(b.locator("[data-test=overlay-button]")).to_be_visible()
    for p in (a, b):
        listen(p)
    b.keyboard.press("Enter")
    for p in (a, b):
        wait_open_turn(p, "1/1/1")
    for p in (a, b):
        expect(p.locator("[data-test=partner]")).to_have_text("Opponent: another participant")
        said(p, "You now play against another participant.")
        g = game(p)
        assert g["you"][1] == 10 and g["them"][1] == 0 and g["partner"] == "human"
    assert game(a)["them"] == mirrored(game(b)["you"])

    # A moves first: A waits for B's move, the timer runs on for B.
    a.keyboard.press("ArrowLeft")
    expect(a.locator("[data-test=awaiting]")).to_have_text("Waiting for the other player's move…")
    expect(a.locator("#game")).to_have_attribute("data-awaiting", "true")
    expect(a.locator("[data-test=countdown]")).to_have_text(re.compile(r"^\d s$"))  # not "…"
    said(a, "Waiting for the other player's move")
    shots.take(a, "pairs-turn")
    a.keyboard.press("ArrowRight")  # a second move of the turn is not sent
    if game(b)["turn"] == "1/1/1":  # else the turn timed out for B while A's page was looked at
        b.keyboard.press("ArrowRight")
    wait_open_turn(a, "1/1/2")
    expect(a.locator("[data-test=awaiting]")).to_have_text("")
    assert game(a)["you"][1] == 9
    a.keyboard.press("ArrowUp")  # and again first: the page as it waits passes axe
    expect(a.locator("#game")).to_have_attribute("data-awaiting", "true")
    assert_accessible(a, "waiting for the other player's move")

    # The rest of the block, both pressing keys, to the survey.
    assert play_together([a, b], lambda p: game(p)["hidden"]) >= 5
    for p in (a, b):
        answer_survey(p, 1)

    # The second human block: paired anew; B closes the page at round 2.
    for p in (a, b):
        expect(p.locator("[data-test=overlay-button]")).to_be_visible()
        p.keyboard.press("Enter")
    for p in (a, b):
        wait_open_turn(p, "2/1/1")
    play_together([a, b], lambda p: game(p)["turn"].startswith("2/2/"))
    b.context.close()
    # A plays on; B's turns time out; after that round of B's (the idle rule), the agent.
    play_together([a], lambda p: game(p)["partner"] == "agent" or game(p)["hidden"], limit=60)
    partner = a.locator("[data-test=partner]")
    expect(partner).to_have_text("Opponent: a computer agent, in place of another participant")
    said(a, "A computer agent now plays in place of the other participant.")
    play_together([a], lambda p: game(p)["hidden"])
    answer_survey(a, 2)
    expect(a.locator("h2")).to_have_text("Debrief")
    mine = a.locator("[data-test=debrief-code]").inner_text()
    a.keyboard.press("Enter")
    expect(a.locator("[data-test=completion-code]")).to_have_text("CORRIDOR-PAIRS")
    assert not errors

    # Each round from each side: who sat across, and how the pair ended.
    export = s.admin.get(f"/api/admin/studies/{s.study}/export/rounds.csv")
    rows = list(csv.DictReader(io.StringIO(export.text)))
    (theirs,) = {r["participant_id"] for r in rows} - {mine}
    seen = {
        who: [
            (r["block_order"], r["round_index"], r["partner_id"], r["partner_kind"],
             r["partner_inactive"], r["inactive"])
            for r in rows if r["participant_id"] == who
        ]
        for who in (mine, theirs)
    }  # fmt: skip
    human = [(b, str(i), theirs, "human", "0", "0") for b in "12" for i in range(1, 4)]
    assert seen[mine] == [
        *human[:4],
        ("2", "2", theirs, "human", "1", "0"),  # B's idle round: the pair ended after it
        ("2", "3", "", "agent_fallback", "0", "0"),
    ]
    assert seen[theirs] == [
        *[(b, i, mine, kind, *flags) for b, i, _, kind, *flags in human[:4]],
        ("2", "2", mine, "human", "0", "1"),  # B's own row of it: inactive
    ]
    finished = {r["participant_id"]: r["participant_status"] for r in rows}
    assert finished == {mine: "finished", theirs: "active"}
    # The report takes the human blocks (their surveys were refused as an unknown opponent).
    report = s.admin.get(
        f"/api/admin/studies/{s.study}/report.html", params={"include_unfinished": "true"}
    )
    assert report.status_code == 200, report.text[:300]

    # A third person waits at block 1 (by the API): the lobby as the experimenter sees it.
    with httpx.Client(base_url=s.base, headers={"X-Forwarded-For": "192.0.2.44"}) as c:
        r = c.post(f"/api/studies/{s.study}/participants",
                   json={"consent": True, "url_params": new_person()})  # fmt: skip
        c.headers["Authorization"] = f"Bearer {r.json()['token']}"
        c.post("/api/participant/demographics", json={"age": 40, "gender": "Female"})
        c.post("/api/participant/instructions")
        assert c.post("/api/game/start").json()["game"]["status"] == "lobby"
    console = monitor(browser, s.base)
    section = console.locator("[data-lobby]")
    rows_shown = section.locator("[data-lobby-blocks] tbody tr")
    expect(rows_shown.first.locator("[data-test=lobby-waiting] code")).to_have_count(1)
    expect(rows_shown.first.locator("[data-test=lobby-pairs]")).to_have_text("1")
    expect(rows_shown.nth(1).locator("[data-test=lobby-pairs]")).to_have_text("1")
    # both seats of the pair that ended (B idle) were handed to the agent
    expect(rows_shown.nth(1).locator("[data-test=lobby-fallbacks]")).to_contain_text(
        "0 agent seated, 0 skipped; 2 handed over mid-block"
    )
    states = section.locator("[data-lobby-pairs] [data-test=pair-state]")
    expect(states).to_have_text(["left", "finished"])  # the latest first
    assert_accessible(console, "the monitor's lobby")
    shots.take(section, "monitor-lobby")
    console.context.close()


def test_an_experimenter_plays_both_sides_of_a_preview_in_two_tabs(browser: Browser, server):
    """Two tabs of one browser (one storage, one address) on a preview's link are two
    participants, paired with each other."""
    protocol = {
        "name": "two tabs",
        "practice": {"rounds": 0},
        "blocks": {"rounds": 1, "opponents": ["human"]},
        "human": {"max_wait_seconds": 60.0},
    }
    r = server.admin.post("/api/admin/previews", json={"protocol": protocol})
    assert r.status_code == 201, r.text
    code = r.json()["code"]
    context = browser.new_context()
    tabs = [context.new_page(), context.new_page()]
    for tab in tabs:
        enter_study(tab, server.base, code, "50", "Female", query="")
        expect(tab.locator("[data-preview]")).to_be_visible()
        expect(tab.locator("[data-test=overlay-button]")).to_be_visible()
        tab.keyboard.press("Enter")
    for tab in tabs:
        wait_open_turn(tab, "1/1/1")
        expect(tab.locator("[data-test=partner]")).to_have_text("Opponent: another participant")
    assert game(tabs[0])["them"] == mirrored(game(tabs[1])["you"])
    tabs[1].reload()  # a refresh keeps the tab's own participant
    wait_open_turn(tabs[1], "1/1/1")
    assert game(tabs[0])["them"] == mirrored(game(tabs[1])["you"])
    context.close()


def test_untold_nobody_comes_and_the_block_is_skipped(page: Page, tmp_path):
    """`told: false`: the lobby says only that the opponent is getting ready and never names a
    person; after the longest wait, with `skip`, the page says the part is skipped, then goes
    on (here to the debrief: a skipped block has no survey)."""
    s = start_server(
        tmp_path / "skip",
        practice={"rounds": 0},
        blocks={"rounds": 2, "opponents": ["human"]},
        human={"max_wait_seconds": 3.0, "fallback": "skip", "told": False},
    )
    try:
        enter_study(page, s.base, s.study, "38", "Male")
        expect(page.locator("[data-test=overlay-button]")).to_be_visible()
        page.keyboard.press("Enter")
        lobby = page.locator("[data-test=lobby]")
        expect(lobby.locator("h2")).to_have_text("Your opponent is getting ready")
        expect(lobby).to_contain_text("This takes at most 0:03.")
        expect(lobby).not_to_contain_text("participant")
        overlay = page.locator("[data-overlay]")
        expect(overlay).to_contain_text(
            "Your opponent could not get ready in time, so this part of the study is skipped.",
            timeout=10000,
        )
        expect(page.locator("[data-test=overlay-button]")).to_be_focused()
        page.keyboard.press("Enter")
        expect(page.locator("h2")).to_have_text("Debrief")
    finally:
        s.stop()
