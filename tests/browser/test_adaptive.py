"""Issue 32 in Chromium: an adaptive block played with the keyboard switches its opponent once
after the warm-up (the switch in the exports), and the monitor shows the participant's live
type."""

from __future__ import annotations

import csv
import io

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import enter_study, play_block, start_server
from tests.conftest import ADMIN_TOKEN

WARMUP, ROUNDS = 3, 6


@pytest.fixture
def adaptive_server(tmp_path):
    server = start_server(
        tmp_path / "adaptive",
        blocks={"rounds": ROUNDS, "opponents": ["adaptive"]},
        adaptive={"warmup_rounds": WARMUP, "start": "non_te"},
        practice={"rounds": 0},
        timing={"turn_seconds": 5.0, "outcome_seconds": 0.6},
        completion={"code": "CORRIDOR-OK"},
        opponents={t: {"artefacts": "shipped"} for t in ("non_te", "pos_te", "neg_te")},
    )
    yield server
    server.stop()


def _csv(server, kind) -> list[dict]:
    r = server.admin.get(f"/api/admin/studies/{server.study}/export/{kind}.csv")
    assert r.status_code == 200, r.text
    return list(csv.DictReader(io.StringIO(r.text)))


def test_an_adaptive_block_plays_in_chromium_and_its_switch_is_exported(
    page: Page, adaptive_server, shots
):
    s = adaptive_server
    enter_study(page, s.base, s.study, "31", "Female")
    play_block(page)
    expect(page.locator("h2")).to_have_text("About opponent 1 of 1", timeout=15000)

    (switch,) = _csv(s, "switches")
    assert switch["from_opponent"] == "non_te" and switch["round_index"] == str(WARMUP + 1)
    # The default rule maps every type to Pos-TE or Neg-TE: starting from Non-TE, it switches.
    assert switch["switched"] == "1" and switch["to_opponent"] in ("pos_te", "neg_te")
    closest = switch["closest"]
    assert float(switch[f"posterior_{closest}"]) == max(
        float(switch[f"posterior_{t}"]) for t in ("non_te", "pos_te", "neg_te", "random")
    )
    rounds = _csv(s, "rounds")
    assert [r["opponent"] for r in rounds] == ["adaptive"] * ROUNDS
    assert [r["opponent_played"] for r in rounds] == (
        ["non_te"] * WARMUP + [switch["to_opponent"]] * (ROUNDS - WARMUP)
    )
    assert {r["artefact_sha256"] for r in rounds[WARMUP:]} == {switch["to_sha256"]}

    types = s.admin.get(f"/api/admin/studies/{s.study}/types").json()
    (me,) = types["participants"]
    assert me["rounds"] == ROUNDS

    page.set_viewport_size({"width": 1400, "height": 1400})
    page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
    cell = page.locator(f"[data-types={me['participant_id']}]")
    labels = {"non_te": "Non-TE", "pos_te": "Pos-TE", "neg_te": "Neg-TE", "random": "Random"}
    expect(cell.locator("[data-test=closest]")).to_have_text(labels[me["closest"]])
    expect(cell).to_contain_text(f"{round(100 * me['posterior'][me['closest']])} %")
    expect(cell).to_contain_text(f"({ROUNDS} rounds")
    expect(cell).to_contain_text("B1 Adaptive:")
    expect(page.locator("[data-export=switches]")).to_be_visible()
    cell.scroll_into_view_if_needed()
    shots.take(page.locator("[data-monitor]"), "monitor-live-types")
