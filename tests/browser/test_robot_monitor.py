"""The experimenter's monitor of a robot study in Chromium: the robot sessions' section (the
participant, block and policy, trials ended and interrupted, the trial now, the robot link, the
last decision) beside the funnel, which counts the robot participants, and the success plot per
trial; axe finds nothing."""

from __future__ import annotations

import re

import httpx
import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import Server, Shots, assert_accessible
from tests.browser.test_robot_runner import ADMIN, Robot
from tests.conftest import ADMIN_TOKEN, write_protocol

pytestmark = pytest.mark.browser


@pytest.fixture
def server(tmp_path):
    protocol = write_protocol(
        tmp_path,
        "robot",
        kind="in_person_robot",
        blocks={"rounds": 2, "opponents": ["pos_te", "neg_te"]},
        robot={"pause_between_blocks_minutes": 10},
    )
    server = Server(tmp_path, protocol)
    yield server
    server.stop()


def _runner(server: Server, method: str, path: str, body=None) -> dict:
    r = httpx.request(method, f"{server.base}/api/admin/robot{path}", json=body, headers=ADMIN)
    return r.raise_for_status().json()


def _enrol(server: Server) -> tuple[dict, Robot]:
    state = _runner(
        server, "POST", f"/studies/{server.study}/sessions",
        {"consent": True, "age": 30, "gender": "Female"},
    )  # fmt: skip
    return state, Robot(server.base, state["session"], state["robot_token"])


def test_the_monitor_shows_robot_sessions_live(page: Page, server: Server, shots: Shots):
    running, robot = _enrol(server)
    # one trial ended, one interrupted, its repeat running three decisions in
    for steps in (5, 2, 3):
        trial = _runner(server, "POST", f"/sessions/{running['session']}/trials")
        _runner(server, "POST", f"/trials/{trial['id']}/start")
        robot.walk(steps)
        if steps == 5:
            _runner(server, "POST", f"/trials/{trial['id']}/end")
        elif steps == 2:
            _runner(server, "POST", f"/trials/{trial['id']}/interrupt", {"reason": "stopped"})
    waiting, _ = _enrol(server)

    page.set_viewport_size({"width": 1280, "height": 1500})
    page.goto(f"{server.base}/admin.html#token={ADMIN_TOKEN}")
    section = page.locator("[data-robot-monitor]")
    expect(section).to_be_visible()
    rows = section.locator("tbody tr")
    expect(rows).to_have_count(2)
    first = section.locator(f"[data-robot-session='{running['session']}']")
    policy = {"pos_te": "Pos-TE", "neg_te": "Neg-TE"}[running["blocks"][0]["opponent"]]
    expect(first).to_contain_text(running["participant_id"])
    expect(first).to_contain_text(f"block 1: {policy}")
    expect(first).to_contain_text("1/2, 1 interrupted")
    expect(first).to_contain_text("trial 2 (repeat, attempt 2): running")
    expect(first.locator(".link-state")).to_have_text("connected")
    expect(first).to_contain_text("s ago")
    second = section.locator(f"[data-robot-session='{waiting['session']}']")
    expect(second.locator(".link-state")).to_have_text("never connected")
    summary = section.locator("[data-robot-summary]")
    expect(summary).to_contain_text("2 sessions; trials running now: 1.")
    funnel = page.locator("[data-funnel]")
    expect(funnel.locator("[data-step=enrolled] [data-test=reached]")).to_have_text("2")
    expect(funnel.locator("[data-step=block1] [data-test=reached]")).to_have_text("2")
    # the success plot per trial: the one ended trial (trial 1 of block 1's policy) is a point
    plot = page.locator("[data-plot] svg.success-chart")
    expect(plot).to_have_attribute("data-unit", "trial")
    expect(plot).to_contain_text("Trial within block")
    opponent = running["blocks"][0]["opponent"]
    expect(plot.locator(f"circle.series-{opponent}")).to_have_count(1)
    # its outcome is the walk's against the policy: a success or not, of the one ended trial
    expect(plot.locator(f"circle.series-{opponent} title")).to_contain_text(
        re.compile(r": [01] of 1\s")
    )
    assert_accessible(page, "the monitor of a robot study")
    shots.take(page, "console-robot-monitor")
    section.scroll_into_view_if_needed()
    shots.take(section, "console-robot-sessions")
