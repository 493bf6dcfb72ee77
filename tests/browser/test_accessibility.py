"""WCAG 2.1 AA on every page a participant or experimenter sees (axe-core in Chromium), and
what axe cannot check: the game as text for screen readers (the live region), errors tied to
their fields, shapes and labels beside colour, a visible focus; and a study in German."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import (
    assert_accessible,
    person_query,
    play_block,
    start_server,
)
from tests.conftest import ADMIN_TOKEN

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def tiny(tmp_path, name, **sections):
    """Two practice rounds (the first one's outcome is shown: a block's last goes straight on)
    and one round a block: every page in a few seconds of play."""
    return start_server(
        tmp_path / name,
        blocks={"rounds": 1},
        practice={"rounds": 2},
        timing={"turn_seconds": 5.0, "outcome_seconds": 1.0},
        completion={"code": "CORRIDOR-A11Y"},
        **sections,
    )


@pytest.fixture
def server(tmp_path):
    s = tiny(tmp_path, "en")
    yield s
    s.stop()


def live(page: Page):
    return page.locator("[data-test=live]")


def wait_turn(page: Page, turn: str) -> None:
    page.wait_for_function(
        """t => { const g = document.querySelector('#game');
                  return g.dataset.turn === t && g.dataset.waiting === 'false'; }""",
        arg=turn,
        timeout=15000,
    )


def focus_ring(page: Page) -> dict:
    return page.evaluate(
        """() => { const s = getComputedStyle(document.activeElement);
                   return {style: s.outlineStyle, width: parseFloat(s.outlineWidth),
                           tag: document.activeElement.tagName}; }"""
    )


def test_axe_fails_a_page_with_a_violation(page: Page, server):
    """The check can fail: a button without a name and an image without a text."""
    page.goto(f"{server.base}/?study={server.study}{person_query()}")
    expect(page.locator("[data-test=agree]")).to_be_visible()
    page.evaluate("""document.body.insertAdjacentHTML('beforeend',
        '<img src="x.png"><button type="button"></button>')""")
    with pytest.raises(AssertionError, match=r"(?s)button-name.*image-alt"):
        assert_accessible(page, "consent with a nameless button")


def test_the_participants_pages_pass_axe_and_the_game_is_told_as_text(page: Page, server, shots):
    s = server
    page.set_viewport_size({"width": 1100, "height": 900})
    page.goto(f"{s.base}/?study={s.study}{person_query()}")
    expect(page.locator("[data-test=agree]")).to_be_visible()
    assert page.evaluate("document.documentElement.lang") == "en"
    assert_accessible(page, "consent")
    # Focus visible: the keyboard's focus has a solid ring of at least 2 px.
    page.keyboard.press("Tab")
    ring = focus_ring(page)
    assert ring["tag"] == "BUTTON" and ring["style"] == "solid" and ring["width"] >= 2, ring
    page.click("[data-test=agree]")

    # Demographics: a bad age and no gender are marked at their fields, with the words tied.
    age, gender = page.locator("input[name=age]"), page.locator("select[name=gender]")
    page.fill("input[name=age]", "7")
    page.keyboard.press("Enter")
    expect(age).to_have_attribute("aria-invalid", "true")
    expect(gender).to_have_attribute("aria-invalid", "true")
    expect(age).to_be_focused()
    expect(page.locator("#age-error")).to_have_text(
        "Please enter your age in whole years, from 18 to 99."
    )
    assert age.get_attribute("aria-describedby") == "age-error"
    expect(page.locator("#gender-error")).to_have_text("Please choose one of the options.")
    assert_accessible(page, "demographics with errors")
    shots.take(page, "a11y-demographics-errors")
    page.fill("input[name=age]", "30")
    page.keyboard.press("Enter")
    expect(age).not_to_have_attribute("aria-invalid", "true")  # corrected: no longer marked
    expect(gender).to_have_attribute("aria-invalid", "true")
    page.select_option("select[name=gender]", "Female")
    page.click("button[type=submit]")

    expect(page.locator("h2")).to_have_text("How to play")
    expect(page.locator(".legend")).to_contain_text("blue square")  # not colour alone
    assert_accessible(page, "instructions")
    page.keyboard.press("Enter")

    # The practice's start: the prompt is the focused button's description.
    button = page.locator("[data-test=overlay-button]")
    expect(button).to_be_focused()
    described = page.evaluate(
        "id => document.getElementById(id).textContent",
        button.get_attribute("aria-describedby"),
    )
    assert described.strip()
    assert_accessible(page, "game, before the practice")
    page.keyboard.press("Enter")

    # Turn 1: the round, the objective, both positions and the seconds, as words.
    wait_turn(page, "0/1/1")
    expect(live(page)).to_contain_text("Round 1 of 2. Your objective:")
    said = live(page).text_content()
    assert re.search(
        r"Your move, step 1\. You: column [1-5], 5 rows from the finish line\. "
        r"Opponent: column [1-5], 5 rows from the finish line\. [45] seconds left\.",
        said,
    ), said
    assert re.search(
        r"You: column [1-5]", page.locator("[data-corridor]").get_attribute("aria-label")
    )
    # The tiles carry a shape and a label, not colour alone.
    expect(page.locator(".cell .tile.you small")).to_have_text("You")
    expect(page.locator(".cell .tile.opponent small")).to_have_text("Them")
    assert_accessible(page, "game, a turn")
    shots.take(page, "a11y-game-turn")

    # The seconds at a fixed point (2 s left), not every tick.
    texts = []
    page.expose_function("heard", texts.append)
    page.evaluate("""() => { const region = document.querySelector('[data-live]');
        new MutationObserver(() => window.heard(region.textContent)).observe(
            region, {childList: true, characterData: true, subtree: true}); }""")
    expect(live(page)).to_have_text("2 seconds left.", timeout=6000)
    assert texts == ["2 seconds left."], texts  # nothing between the turn's start and 2 s

    # A move: both moves, then the next turn.
    page.keyboard.press("ArrowLeft")
    wait_turn(page, "0/1/2")
    expect(live(page)).to_contain_text(
        re.compile(
            r"^You moved left; the opponent moved (left|straight|right)\. Your move, step 2\."
        )
    )
    # A turn left to time out says so.
    expect(live(page)).to_contain_text(
        re.compile(r"Time was up: you moved straight; the opponent moved"), timeout=10000
    )
    for turn in (4, 5):
        wait_turn(page, f"0/1/{turn}")
        page.keyboard.press("ArrowUp")
    # The round's outcome and the score.
    expect(live(page)).to_contain_text(
        re.compile(
            r"(✔ Success|✘ Failed) — you wanted to (meet|pass).*Score: you \d+, opponent \d+\."
        )
    )
    shots.take(page, "a11y-game-outcome")

    # The practice's second round, the blocks, a survey with an item left out, the debrief.
    for turn in range(1, 6):
        wait_turn(page, f"0/2/{turn}")
        page.keyboard.press("ArrowRight")
    play_block(page)
    expect(page.locator("h2")).to_have_text("About opponent 1 of 3")
    items = page.locator("fieldset.likert")
    for item in items.all()[1:]:
        item.locator("label").nth(2).click()
    page.keyboard.press("Enter")
    first = items.first.locator("input[type=radio]")
    for k in range(5):
        expect(first.nth(k)).to_have_attribute("aria-invalid", "true")
    error_id = first.first.get_attribute("aria-describedby")
    expect(page.locator(f"#{error_id}")).to_have_text("Please choose a number from 1 to 5.")
    expect(items.nth(1).locator("input").first).not_to_have_attribute("aria-invalid", "true")
    expect(first.first).to_be_focused()
    assert_accessible(page, "survey with an unanswered item")
    shots.take(page, "a11y-survey-error")
    items.first.locator("label").nth(2).click()
    page.keyboard.press("Enter")
    for block in (2, 3):
        play_block(page)
        expect(page.locator("h2")).to_have_text(f"About opponent {block} of 3")
        for item in items.all():
            item.locator("label").nth(3).click()
        page.keyboard.press("Enter")
    expect(page.locator("h2")).to_have_text("Debrief")
    assert_accessible(page, "debrief")
    page.keyboard.press("Enter")
    expect(page.locator("[data-test=completion-code]")).to_have_text("CORRIDOR-A11Y")
    assert_accessible(page, "done")


def test_the_refusal_and_ending_pages_pass_axe(page: Page, server):
    s = server
    link = f"{s.base}/?study={s.study}"
    page.goto(f"{link}{person_query()}")
    page.click("text=I do not agree")
    expect(page.locator("h2")).to_have_text("Thank you")
    assert_accessible(page, "declined")

    page.goto(link)  # no recruitment id: refused on the first page, before the consent
    expect(page.locator("[data-test=refused]")).to_be_visible()
    assert_accessible(page, "refused")

    page.goto(f"{s.base}/?study=NOSUCH")
    expect(page.locator("h2")).to_have_text("No such study")
    assert_accessible(page, "no such study")

    # Withdrawn while at the demographics: the next request ends the participation.
    enter = f"{link}{person_query()}"
    page.goto(enter)
    page.click("[data-test=agree]")
    expect(page.locator("input[name=age]")).to_be_visible()
    (p,) = s.admin.get(f"/api/admin/studies/{s.study}/monitor").json()["participants"]
    s.admin.request(
        "DELETE",
        f"/api/admin/studies/{s.study}/participants/{p['participant_id']}",
        json={"reason": "test"},
    ).raise_for_status()
    page.fill("input[name=age]", "40")
    page.select_option("select[name=gender]", "Male")
    page.keyboard.press("Enter")
    expect(page.locator("[data-test=ended]")).to_be_visible()
    assert_accessible(page, "ended")

    # No answer from the server, even after api.js's two minutes of retries: a page to try
    # again (the clock fast-forwarded past the retries).
    other = page.context.new_page()
    other.clock.install()
    other.route("**/api/studies/*", lambda route: route.abort("connectionrefused"))
    other.goto(f"{link}{person_query()}")
    expect(other.locator("[data-connection]")).to_be_visible()
    assert_accessible(other, "connection lost")
    other.clock.fast_forward("02:05")
    expect(other.locator("[data-test=unanswered]")).to_be_visible()
    assert_accessible(other, "unanswered")


def test_a_german_study_plays_through_in_german(page: Page, tmp_path, shots):
    s = tiny(tmp_path, "de", language="de", texts={"title": "Korridor-Studie"})
    try:
        assert s.admin.get(f"/api/studies/{s.study}").json()["language"] == "de"
        page.set_viewport_size({"width": 1100, "height": 900})
        page.goto(f"{s.base}/?study={s.study}{person_query()}")
        expect(page.locator("[data-test=agree]")).to_have_text("Ich stimme zu")
        assert page.evaluate("document.documentElement.lang") == "de"
        expect(page.locator("h2")).to_have_text("Information und Einwilligung")
        assert_accessible(page, "German consent")
        page.click("[data-test=agree]")
        expect(page.locator("h2")).to_have_text("Angaben zu Ihrer Person")
        page.keyboard.press("Enter")
        expect(page.locator("#age-error")).to_have_text(
            "Bitte geben Sie Ihr Alter in ganzen Jahren an, von 18 bis 99."
        )
        page.fill("input[name=age]", "33")
        page.select_option("select[name=gender]", "Female")
        page.click("button[type=submit]")
        expect(page.locator("h2")).to_have_text("So wird gespielt")
        expect(page.locator("button[type=submit]")).to_have_text("Übung beginnen")
        page.keyboard.press("Enter")
        expect(page.locator("[data-test=overlay-button]")).to_have_text("Übung beginnen")
        page.keyboard.press("Enter")
        wait_turn(page, "0/1/1")
        expect(page.locator("[data-field=block]")).to_have_text("Übung")
        expect(page.locator("[data-field=round]")).to_have_text("Runde 1 von 2")
        expect(page.locator("[data-test=objective]")).to_have_text(
            re.compile("^(TREFFEN|AUSWEICHEN) — ")
        )
        expect(page.locator("[data-action=left]")).to_have_text("← Links")
        expect(live(page)).to_contain_text(
            re.compile(r"Ihr Zug, Schritt 1\. Sie: Spalte [1-5], 5 Reihen vor der Ziellinie")
        )
        assert_accessible(page, "German game")
        shots.take(page, "a11y-german-game")
        page.keyboard.press("ArrowLeft")
        expect(live(page)).to_contain_text(re.compile(r"^Sie sind nach links gegangen, der Gegner"))
        for turn in range(2, 6):
            wait_turn(page, f"0/1/{turn}")
            page.keyboard.press("ArrowUp")
        expect(page.locator("[data-test=outcome]")).to_contain_text(
            re.compile("Erfolg|Nicht geschafft")
        )
        for turn in range(1, 6):
            wait_turn(page, f"0/2/{turn}")
            page.keyboard.press("ArrowUp")
        for block in (1, 2, 3):
            play_block(page)
            expect(page.locator("h2")).to_have_text(f"Zu Gegner {block} von 3")
            for item in page.locator("fieldset.likert").all():
                item.locator("label").nth(1).click()
            page.keyboard.press("Enter")
        expect(page.locator("h2")).to_have_text("Aufklärung")
        expect(page.locator("#page")).to_contain_text("Ihr Teilnahmecode lautet")
        page.keyboard.press("Enter")
        expect(page.locator("h2")).to_have_text("Geschafft — vielen Dank!")
        expect(page.locator("#page")).to_contain_text("Ihr Abschlusscode: CORRIDOR-A11Y")
        assert_accessible(page, "German done")
        shots.take(page, "a11y-german-done")
    finally:
        s.stop()


def test_the_console_passes_axe_and_ties_problems_to_fields(page: Page, server, shots):
    s = server
    page.set_viewport_size({"width": 1200, "height": 900})
    page.goto(f"{s.base}/admin.html")
    expect(page.locator("#login")).to_be_visible()
    assert_accessible(page, "console login")
    token = page.locator("input[name=token]")
    token.fill("not-the-token-at-all")
    page.keyboard.press("Enter")
    expect(token).to_have_attribute("aria-invalid", "true")
    expect(page.locator("#token-error")).to_contain_text("That token was not accepted")
    assert token.get_attribute("aria-describedby") == "token-error"
    assert_accessible(page, "console login refused")

    enrolled = page.request.post(
        f"{s.base}/api/studies/{s.study}/participants",
        data={"consent": True, "url_params": {"PROLIFIC_PID": "a11y-1", "SESSION_ID": "se-1"}},
    )
    assert enrolled.ok, enrolled.text()
    page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
    page.reload()
    expect(page.locator("[data-monitor] tbody tr")).to_have_count(1)
    assert_accessible(page, "console studies and monitor")
    # The chart's opponents differ by their dashes, not colour alone.
    dashes = page.evaluate("""() => ['non_te', 'pos_te', 'neg_te'].map(o => {
        const line = document.querySelector(`.chart-legend line.series-${o}`);
        return line ? getComputedStyle(line).strokeDasharray : null; })""")
    assert None not in dashes and len(set(dashes)) == 3, dashes
    # The upload button is reached by the keyboard (the file input is not display: none).
    page.click("[data-new-study]")
    rounds = page.locator("[data-path='blocks.rounds']")
    expect(rounds).to_be_visible()
    assert (
        page.locator("[data-upload]").is_visible()
        or page.evaluate("getComputedStyle(document.querySelector('[data-upload]')).display")
        != "none"
    )
    rounds.fill("0")
    slot = page.locator("[data-problem='blocks.rounds']")
    expect(slot).not_to_be_empty()
    expect(rounds).to_have_attribute("aria-invalid", "true")
    assert rounds.get_attribute("aria-describedby") == slot.get_attribute("id")
    assert_accessible(page, "console study form with a problem")
    shots.take(page, "a11y-console-form-problem")
    rounds.fill("20")
    expect(rounds).not_to_have_attribute("aria-invalid", "true")
