"""A participant plays a short study through the real UI in Chromium, with the keyboard,
from consent to completion, leaving one turn to time out; then the data are checked."""

from __future__ import annotations

import csv
import io
import json
import sqlite3

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import enter_study, play_block
from tests.conftest import ADMIN_TOKEN, consent

pytestmark = pytest.mark.browser


def test_a_participant_plays_the_whole_study(page: Page, short_server, shots):
    s = short_server
    errors = []
    page.on("pageerror", errors.append)
    enter_study(
        page,
        s.base,
        s.study,
        "29",
        "Non-binary",
        query="&PROLIFIC_PID=pp-42&STUDY_ID=st-1&SESSION_ID=se-9",
    )

    play_block(page, shots)  # practice
    expect(page.locator("[data-overlay]")).to_contain_text("That was the practice")
    play_block(page, shots, time_out="1/2/2", shot="game", outcome_shot="game-outcome")
    for block in (1, 2, 3):
        expect(page.locator("h2")).to_have_text(f"About opponent {block} of 3")
        for item in page.locator("fieldset.likert").all():
            item.locator("label").nth(block).click()
        if block == 1:
            shots.take(page, "survey")
        page.keyboard.press("Enter")
        if block < 3:
            play_block(page, shots)
    expect(page.locator("h2")).to_have_text("Debrief")
    page.keyboard.press("Enter")
    expect(page.locator("[data-test=completion-code]")).to_have_text("CORRIDOR-OK")

    with sqlite3.connect(s.db) as c:
        ((pid, stage, params),) = c.execute("select public_id, stage, url_params from participants")
        assert stage == "complete" and "pp-42" in params and "se-9" in params
        assert c.execute("select count(*) from rounds where ended_at is not null").fetchone() == (
            14,
        )
        timed_out = c.execute(
            "select b.position, r.`index`, t.`index`, t.participant_action from turns t"
            " join rounds r on t.round_id = r.id join blocks b on r.block_id = b.id"
            " where t.timed_out = 1"
        ).fetchall()
        assert timed_out == [(1, 2, 2, "straight")]
        reaction_times = [
            r[0] for r in c.execute("select client_reaction_ms from turns where timed_out = 0")
        ]
        assert len(reaction_times) == 69 and all(0 <= ms < 5000 for ms in reaction_times)
        surveys = c.execute("select response, count(*) from survey_responses group by 1").fetchall()
        assert surveys == [(2, 5), (3, 5), (4, 5)]

    rounds = list(
        csv.DictReader(
            io.StringIO(s.admin.get(f"/api/admin/studies/{s.study}/export/rounds.csv").text)
        )
    )
    assert len(rounds) == 12 and {r["participant_id"] for r in rounds} == {pid}
    assert [r["timed_out_turns"] for r in rounds if r["block_order"] == "1"] == ["0", "1", "0", "0"]

    page.set_viewport_size({"width": 1200, "height": 800})
    page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
    expect(page.locator("[data-monitor] tbody tr")).to_have_count(1)
    expect(page.locator("[data-monitor] tbody")).to_contain_text("complete")
    shots.take(page, "admin-monitor")
    assert not errors


def test_a_refresh_resumes_the_turn_and_a_phone_can_play(page: Page, short_server, shots):
    s = short_server
    page.set_viewport_size({"width": 390, "height": 844})
    enter_study(page, s.base, s.study, "40", "Female")
    expect(page.locator("[data-test=overlay-button]")).to_be_visible()
    page.keyboard.press("Enter")  # start the practice
    game = page.locator("#game")
    expect(game).to_have_attribute("data-turn", "0/1/1")
    page.locator("[data-action=left]").click()  # touch buttons work as the keys do
    expect(game).to_have_attribute("data-turn", "0/1/2")
    page.wait_for_timeout(1500)
    page.reload()
    expect(game).to_have_attribute("data-turn", "0/1/2")
    left = float(page.locator("[data-test=countdown]").inner_text().split()[0])
    assert left <= 4, "a refresh must not restart the 5 s"
    for name in ("left", "straight", "right"):
        expect(page.locator(f"[data-action={name}]")).to_be_in_viewport()
    shots.take(page, "game-phone")


def test_an_idle_participant_is_asked_whether_they_are_still_there(page: Page, tmp_path):
    from tests.browser.conftest import start_server

    s = start_server(
        tmp_path / "idle",
        practice={"rounds": 0},
        blocks={"rounds": 3},
        timing={"turn_seconds": 1.0, "outcome_seconds": 0.2, "idle_rounds_before_pause": 1},
    )
    try:
        enter_study(page, s.base, s.study, "33", "Male")
        expect(page.locator("[data-test=overlay-button]")).to_be_visible()
        page.keyboard.press("Enter")  # start block 1, then touch nothing for a whole round
        overlay = page.locator("[data-overlay]")
        expect(overlay).to_contain_text("Are you still there?", timeout=15000)
        page.keyboard.press("Enter")
        game = page.locator("#game")
        expect(game).to_have_attribute("data-turn", "1/2/1")
        page.keyboard.press("ArrowUp")
        expect(game).to_have_attribute("data-turn", "1/2/2")
    finally:
        s.stop()
    with sqlite3.connect(s.db) as c:
        assert c.execute("select `index`, inactive from rounds order by 1").fetchall()[:1] == [
            (1, 1)
        ]


def test_the_experimenter_creates_a_study_and_withdraws_a_participant(page: Page, short_server):
    s = short_server
    enrolled = s.admin.post(f"/api/studies/{s.study}/participants", json=consent()).json()
    pid = enrolled["state"]["participant_id"]
    page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
    monitor = page.locator("[data-monitor] tbody")
    expect(monitor).to_contain_text(pid)

    # A study made from JSON (the form's advanced view) instead of the form.
    page.click("[data-new-study]")
    page.locator(".advanced summary").click()
    protocol = {"name": "second study", "blocks": {"rounds": 10}}
    page.fill("[data-json]", json.dumps(protocol))
    expect(page.locator("[data-path='blocks.rounds']")).to_have_value("10")
    page.fill("[data-json]", '{"name": "bad", "blocks": {"rounds": -1}}')
    expect(page.locator("[data-problem='blocks.rounds']")).to_contain_text("greater than")
    page.fill("[data-json]", '{"name": "second study", "blocks": {"rounds": 10')
    expect(page.locator("[data-json-error]")).to_contain_text("Not JSON yet")
    page.fill("[data-json]", json.dumps(protocol))
    expect(page.locator("[data-check]")).to_contain_text("Ready")
    page.click("[data-create]")
    expect(page.locator("[data-studies] tbody tr")).to_have_count(2)
    expect(page.locator("[data-studies]")).to_contain_text("second study")

    page.locator(f"[data-open='{s.study}']").click()
    page.once("dialog", lambda dialog: dialog.accept("asked by email"))
    page.locator(f"[data-withdraw='{pid}']").click()
    expect(monitor.locator("tr")).to_have_count(0)
    expect(page.locator("[data-withdrawals]")).to_contain_text(f"{pid}")
    expect(page.locator("[data-withdrawals]")).to_contain_text("asked by email")
    with sqlite3.connect(s.db) as c:
        assert c.execute("select count(*) from participants").fetchone() == (0,)
