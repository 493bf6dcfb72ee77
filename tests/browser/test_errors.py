"""Every failed request ends where the participant can act: Playwright answers the page's
requests with injected statuses (429, 400, 409, 500, 503, a lost answer), and a real withdrawal
gives the 401; each time the screen must recover: the right message, a next move accepted, the
round going on."""

from __future__ import annotations

import csv
import io
import json
import re
import sqlite3

import httpx
import pytest
from playwright.sync_api import Page, Route, expect

from tests.browser.conftest import person_query, start_server

pytestmark = pytest.mark.browser

BUSY = "The server is busy"
RECONNECTING = "Reconnecting"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """Turns of 30 s, so that only the injected failures, not the clock, end a turn."""
    server = start_server(
        tmp_path_factory.mktemp("errors"),
        practice={"rounds": 2},
        blocks={"rounds": 1, "opponents": ["non_te"]},
        timing={"turn_seconds": 30.0, "outcome_seconds": 0.3},
    )
    yield server
    server.stop()


@pytest.fixture(autouse=True)
def patient_expect():
    """At load 14 on two cores, 2 runs in 20 timed out at Playwright's default 5 s (most likely
    a route handler answering late): wait up to 20 s."""
    expect.set_options(timeout=20_000)
    yield
    expect.set_options(timeout=5_000)  # Playwright's default, for the other test files


class Inject:
    """Answers the page's requests to ``url`` with ``status`` (once, or until released), and
    lets the others through; ``bodies`` keeps what the page sent."""

    def __init__(self, page: Page, url: str, status: int, detail: str, *, once: bool = False):
        self.page, self.url, self.status, self.detail, self.once = page, url, status, detail, once
        self.holding, self.answered, self.bodies = True, 0, []
        page.route(url, self.handle)

    def handle(self, route: Route) -> None:
        self.bodies.append(route.request.post_data)
        if not self.holding:
            return route.continue_()
        self.answered += 1
        self.holding = not self.once
        route.fulfill(status=self.status, json={"detail": self.detail})

    def release(self) -> None:
        self.holding = False

    def remove(self) -> None:
        self.page.unroute(self.url, self.handle)


def press_in_turn(page: Page, key: str) -> None:
    """Press ``key`` once the page takes moves: a turn open and no move in flight (a key
    pressed before that is ignored, as the participant would see)."""
    game = page.locator("#game")
    expect(game).to_have_attribute("data-status", "turn")
    expect(game).to_have_attribute("data-waiting", "false")
    page.keyboard.press(key)


def enter_study_until_demographics(page: Page, s) -> None:
    page.goto(f"{s.base}/?study={s.study}{person_query()}")
    page.click("[data-test=agree]")
    expect(page.locator("h2")).to_have_text("About you")


def token(page: Page, study: str) -> str | None:
    return page.evaluate(f"localStorage.getItem('corridor:token:{study}')")


def test_a_refused_enrolment_says_why_and_a_lost_answer_enrols_once(page: Page, server, shots):
    s = server
    link = f"{s.base}/?study={s.study}"
    enrolments = []
    page.on("request", lambda r: enrolments.append(r) if r.url.endswith("/participants") else None)
    refused = page.locator("[data-test=refused]")

    # This recruitment id was withdrawn: the server refuses (409) and says why.
    gone = {"consent": True, "url_params": {"PROLIFIC_PID": "withdrawn-1"}}
    enrolled = s.admin.post(f"/api/studies/{s.study}/participants", json=gone).json()
    pid = enrolled["state"]["participant_id"]
    withdrawal = s.admin.request(
        "DELETE", f"/api/admin/studies/{s.study}/participants/{pid}", json={"reason": "asked"}
    )
    assert withdrawal.status_code == 200, withdrawal.text
    with page.expect_response("**/arrivals") as answer:  # refused before the consent
        page.goto(f"{link}&PROLIFIC_PID=withdrawn-1")
    assert answer.value.status == 409
    expect(refused).to_have_text("You cannot take part")
    expect(page.locator("[data-test=agree]")).to_have_count(0)
    expect(page.locator("#page")).to_contain_text(answer.value.json()["detail"])
    shots.take(page, "enrolment-refused")

    # Too many enrolments from one address (injected: the limit is 60 a minute).
    detail = "Too many sign-ups from your network. Please wait a minute and reload the page."
    too_many = Inject(page, "**/participants", 429, detail)
    page.goto(f"{link}{person_query()}")
    page.click("[data-test=agree]")
    expect(refused).to_have_text("Please try again later")
    expect(page.locator("#page")).to_contain_text(detail)
    too_many.remove()
    assert len(enrolments) == 1, "a refused enrolment is not sent again"
    assert token(page, s.study) is None

    sent = []

    def answer_lost(route: Route) -> None:
        sent.append(json.loads(route.request.post_data))
        if len(sent) == 1:  # the server enrols; the answer never arrives
            route.fetch()
            route.abort("connectionreset")
        else:
            route.continue_()

    page.route("**/participants", answer_lost)
    # The browser sends the same request id with the retry: the server's answer to it is the
    # participant the first one made.
    page.goto(f"{link}{person_query()}&SOURCE=lost-answer")
    page.click("[data-test=agree]")
    expect(page.locator("h2")).to_have_text("About you")
    page.unroute("**/participants", answer_lost)
    assert len(sent) == 2 and sent[0] == sent[1]
    assert re.fullmatch(r"[A-Za-z0-9_-]{1,64}", sent[0]["request_id"])
    with sqlite3.connect(s.db) as c:
        rows = c.execute("select count(*) from participants where url_params like '%lost-answer%'")
        assert rows.fetchone() == (1,), "a retried enrolment must not enrol twice"


def test_the_page_recovers_from_every_failed_request(page: Page, server, shots):
    s = server
    page.clock.install()  # flows as usual; fast-forwarded once to use up api.js's retries
    game = page.locator("#game")
    banner = page.locator("[data-connection]")
    note = page.locator("[data-field=note]")
    countdown = page.locator("[data-test=countdown]")

    # Demographics: a refusal (400) shows the form again with the server's reason.
    refused = Inject(
        page, "**/api/participant/demographics", 400, "age must be between 18 and 99", once=True
    )
    enter_study_until_demographics(page, s)
    page.fill("input[name=age]", "40")
    page.select_option("select[name=gender]", "Female")
    page.keyboard.press("Enter")
    expect(page.locator("[data-test=note]")).to_contain_text("Age must be between 18 and 99.")
    expect(page.locator("h2")).to_have_text("About you")
    refused.remove()

    # ... and no answer at all, even after api.js's two minutes of retries: a page to try again,
    # which sends the same answers again.
    down = Inject(page, "**/api/participant/demographics", 503, "upstream down")
    page.fill("input[name=age]", "41")
    page.select_option("select[name=gender]", "Female")
    page.keyboard.press("Enter")
    expect(banner).to_contain_text(RECONNECTING)
    page.clock.fast_forward("02:05")
    expect(page.locator("[data-test=unanswered]")).to_be_visible()
    expect(banner).to_be_hidden()
    shots.take(page, "unanswered")
    down.release()
    page.click("[data-test=try-again]")
    expect(page.locator("h2")).to_have_text("How to play")
    down.remove()
    assert json.loads(down.bodies[-1]) == {"age": 41, "gender": "Female"}

    # Instructions: another tab went on already, so the server answers 409; the page reads the
    # state and carries on where the server says the participant is.
    participant = httpx.Client(
        base_url=s.base, headers={"Authorization": f"Bearer {token(page, s.study)}"}
    )
    assert participant.post("/api/participant/instructions").status_code == 200
    page.keyboard.press("Enter")
    expect(page.locator("[data-test=overlay-button]")).to_have_text("Start practice")
    page.keyboard.press("Enter")
    expect(game).to_have_attribute("data-turn", "0/1/1")

    # Moves: 429, 500 and 503 are retried with a message until they get through.
    for turn, (status, message, key) in enumerate(
        ((429, BUSY, "ArrowLeft"), (500, BUSY, "ArrowUp"), (503, RECONNECTING, "ArrowRight")),
        start=1,
    ):
        failing = Inject(page, "**/api/game/moves", status, f"injected {status}")
        press_in_turn(page, key)
        expect(banner).to_contain_text(message)
        if status == 429:
            shots.take(page, "game-busy")
        failing.release()
        expect(game).to_have_attribute("data-turn", f"0/1/{turn + 1}")
        expect(banner).to_be_hidden()
        failing.remove()

    # A refused move (400) says why; the turn stays open, its timer runs, and keys work.
    refused = Inject(page, "**/api/game/moves", 400, "Content-Length is not a number", once=True)
    press_in_turn(page, "ArrowLeft")
    expect(note).to_contain_text("The server did not accept this: Content-Length is not a number.")
    expect(countdown).to_have_text(re.compile(r"^\d+ s$"))
    shots.take(page, "game-refused")
    press_in_turn(page, "ArrowRight")
    expect(game).to_have_attribute("data-turn", "0/1/5")
    expect(note).to_be_empty()
    refused.remove()

    # A 409 means the state moved on: read again, silently; here the turn is still open.
    moved_on = Inject(page, "**/api/game/moves", 409, "turn 5 of round 1 is not open", once=True)
    with page.expect_response("**/api/participant"):
        press_in_turn(page, "ArrowLeft")
    expect(game).to_have_attribute("data-waiting", "false")
    expect(game).to_have_attribute("data-turn", "0/1/5")
    expect(note).to_be_empty()
    moved_on.remove()

    # The state read between rounds gets no answer for a while: the next round opens after it.
    polling = Inject(page, "**/api/participant", 503, "restarting")
    press_in_turn(page, "ArrowUp")  # ends round 1
    expect(banner).to_contain_text(RECONNECTING)
    expect(game).to_have_attribute("data-status", "outcome")
    polling.release()
    expect(game).to_have_attribute("data-turn", "0/2/1")
    expect(banner).to_be_hidden()
    polling.remove()

    turns = list(csv.DictReader(io.StringIO(
        s.admin.get(f"/api/admin/studies/{s.study}/export/turns.csv").text
    )))  # fmt: skip
    played = [
        (t["turn_index"], t["participant_action"], t["timed_out"])
        for t in turns
        if (t["block_order"], t["round_index"]) == ("0", "1")
    ]
    assert played == [
        ("1", "left", "0"),
        ("2", "straight", "0"),
        ("3", "right", "0"),
        ("4", "right", "0"),
        ("5", "straight", "0"),
    ]

    # Starting a block: a refusal shows the prompt again with the reason.
    for turn in range(1, 6):
        expect(game).to_have_attribute("data-turn", f"0/2/{turn}")
        press_in_turn(page, "ArrowUp")
    refused = Inject(page, "**/api/game/start", 400, "injected refusal", once=True)
    expect(page.locator("[data-overlay]")).to_contain_text("That was the practice")
    page.keyboard.press("Enter")
    expect(page.locator("[data-overlay] .note")).to_contain_text("Injected refusal.")
    page.keyboard.press("Enter")
    expect(game).to_have_attribute("data-turn", "1/1/1")
    refused.remove()

    # Withdrawn meanwhile: the next move gets a 401, the page says the participation has
    # ended, forgets the token and sends nothing more.
    pid = participant.get("/api/participant").json()["participant_id"]
    withdrawal = s.admin.request(
        "DELETE", f"/api/admin/studies/{s.study}/participants/{pid}", json={"reason": "test"}
    )
    assert withdrawal.status_code == 200, withdrawal.text
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    press_in_turn(page, "ArrowLeft")
    expect(page.locator("[data-test=ended]")).to_have_text("Your participation has ended")
    expect(game).to_be_hidden()
    shots.take(page, "ended")
    assert token(page, s.study) is None
    page.wait_for_timeout(2500)  # longer than any retry's pause: nothing is sent again
    assert [r for r in requests if "/api/" in r] == [f"{s.base}/api/game/moves"]

    # A token the server no longer knows, at page load: the same page, not consent.
    page.evaluate(f"localStorage.setItem('corridor:token:{s.study}', 'stale')")
    page.reload()
    expect(page.locator("[data-test=ended]")).to_be_visible()
    participant.close()
