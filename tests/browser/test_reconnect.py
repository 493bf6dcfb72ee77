"""A lost connection in the browser: the move is sent again unchanged, the page says it is
reconnecting, and the server counts the move once, whether the request or only its answer
was lost."""

from __future__ import annotations

import csv
import io

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import enter_study, start_server

pytestmark = pytest.mark.browser


@pytest.fixture
def patient_server(tmp_path):
    """Turns of 30 s: the retries, not the turn timer, are under test (5 s timed out once on a
    busy machine before the first press counted)."""
    server = start_server(
        tmp_path / "server", practice={"rounds": 2}, timing={"turn_seconds": 30.0}
    )
    yield server
    server.stop()


def _to_first_turn(page: Page, s) -> None:
    enter_study(page, s.base, s.study, "40", "Female")
    expect(page.locator("[data-test=overlay-button]")).to_be_visible()
    page.keyboard.press("Enter")  # start the practice
    expect(page.locator("#game")).to_have_attribute("data-turn", "0/1/1")


def test_a_lost_connection_is_retried_shown_and_counted_once(page: Page, patient_server):
    s = patient_server
    _to_first_turn(page, s)
    banner = page.locator("[data-connection]")
    expect(banner).to_be_hidden()
    lost = []

    def flaky(route):
        if len(lost) == 0:  # the move reaches the server, its answer is lost
            route.fetch()
            lost.append("answer")
            route.abort("connectionreset")
        elif len(lost) < 4:  # the next tries do not get through at all
            lost.append("request")
            route.abort("internetdisconnected")
        else:
            route.continue_()

    page.route("**/api/game/moves", flaky)
    # Every change of the banner, as the page saw it: a poll of the page could miss a banner
    # shown for a few seconds on a busy machine.
    page.evaluate("""() => {
      const banner = document.querySelector("[data-connection]");
      window.bannerSeen = [];
      new MutationObserver(() => window.bannerSeen.push(banner.hidden ? null : banner.textContent))
        .observe(banner, { attributes: true, childList: true, characterData: true, subtree: true });
    }""")
    page.keyboard.press("ArrowLeft")
    expect(page.locator("#game")).to_have_attribute("data-turn", "0/1/2", timeout=30000)
    expect(banner).to_be_hidden()
    assert lost == ["answer", "request", "request", "request"]
    seen = page.evaluate("window.bannerSeen")
    shown = [text for text in seen if text is not None]
    assert shown and all("Reconnecting" in text for text in shown), seen  # after the answer lost
    assert seen[-1] is None  # and hidden once the server answered
    page.unroute("**/api/game/moves")

    turns = list(csv.DictReader(io.StringIO(
        s.admin.get(f"/api/admin/studies/{s.study}/export/turns.csv").text
    )))  # fmt: skip
    first = [
        t for t in turns if (t["block_order"], t["round_index"], t["turn_index"]) == ("0", "1", "1")
    ]
    assert len(first) == 1
    assert first[0]["participant_action"] == "left" and first[0]["timed_out"] == "0"
