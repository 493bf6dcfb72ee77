"""The experimenter's tablet runs an in-person session in Chromium: enrols the participant
(consent, demographics), reads out each trial's start position and objective, starts and ends
trials while a scripted robot drives the robot API, sees both positions on the grid and the
robot link's state, overrides a judged outcome with one tap, repeats an interrupted trial,
answers the survey after each policy, ends the pause and finishes the session."""

from __future__ import annotations

import httpx
import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import Server, Shots
from tests.conftest import ADMIN_TOKEN, write_protocol

pytestmark = pytest.mark.browser

ROW_M, COLUMN_M = 6.5 / 11, 2.5 / 5
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robot-runner")
    protocol = write_protocol(
        folder,
        "robot",
        kind="in_person_robot",
        blocks={"rounds": 2, "opponents": ["pos_te", "neg_te"]},
        robot={"pause_between_blocks_minutes": 10},
    )
    server = Server(folder, protocol)
    yield server
    server.stop()


def centre(column: int, row: int) -> dict:
    return {"x": (column + 0.5) * COLUMN_M, "y": (row + 0.5) * ROW_M}


class Robot:
    """The robot's side over HTTP: a decision per grid row, positions streamed."""

    def __init__(self, base: str, session: int, token: str):
        self.base, self.session = base, session
        self.headers = {"Authorization": f"Bearer {token}"}
        self.t = 0.0

    def state(self) -> dict:
        r = httpx.get(f"{self.base}/api/admin/robot/sessions/{self.session}", headers=ADMIN)
        return r.raise_for_status().json()

    def walk(self, steps: int = 5) -> None:
        trial = self.state()["trial"]
        column, human = trial["robot_start"]["column"], trial["start_position"]
        for step in range(steps):
            self.t += 1.2
            body = {
                "trial": trial["id"], "step": step, "t": self.t, "frame": "corridor",
                "robot": centre(column, step), "human": centre(human, 10 - step),
            }  # fmt: skip
            r = httpx.post(
                f"{self.base}/api/robot/sessions/{self.session}/decisions",
                json=body,
                headers=self.headers,
            )
            column = r.raise_for_status().json()["waypoint_cell"]["column"]
        if steps == 5:
            self.t += 1.2
            sample = {"t": self.t, "robot": centre(column, 5), "human": centre(human, 5)}
            r = httpx.post(
                f"{self.base}/api/robot/sessions/{self.session}/track",
                json={"trial": trial["id"], "frame": "corridor", "samples": [sample]},
                headers=self.headers,
            )
            r.raise_for_status()


def test_the_tablet_runs_a_whole_session(page: Page, server: Server, shots: Shots):
    page.set_viewport_size({"width": 1024, "height": 1366})  # a tablet, upright
    page.goto(f"{server.base}/robot.html#token={ADMIN_TOKEN}")
    expect(page.locator("#choose")).to_be_visible()
    page.click("[data-new]")
    expect(page.locator("[data-consent]")).to_contain_text("research study")
    shots.take(page, "robot-enrol")
    page.click("button[type=submit]:has-text('Enrol')")
    expect(page.locator("#enrol")).to_be_visible()  # no enrolment without the consent ticked
    assert page.locator("[data-enrol] [name=consent]").evaluate("box => !box.validity.valid")
    page.check("[data-enrol] [name=consent]")
    page.fill("[data-enrol] [name=age]", "29")
    page.select_option("[data-enrol] [name=gender]", "Female")
    page.click("button[type=submit]:has-text('Enrol')")
    expect(page.locator("#session")).to_be_visible()
    note = page.locator("[data-token-note]").inner_text()
    token = note.rsplit(": ", 1)[1].strip()
    session = int(page.locator("[data-session-id]").inner_text())
    robot = Robot(server.base, session, token)
    link = page.locator("[data-link]")
    expect(link).to_contain_text("not connected")

    # trial 1: set up (read out), started, driven, ended; the outcome overridden with one tap
    page.click("[data-next]")
    state = robot.state()
    trial = state["trial"]
    expect(page.locator("[data-start]")).to_have_text(str(trial["start_position"]))
    expect(page.locator("[data-objective]")).to_have_text(trial["objective"].upper())
    expect(page.locator("[data-trial-number]")).to_have_text("Trial 1 of 2")
    page.click("[data-start-trial]")
    robot.walk(steps=3)
    expect(link).to_contain_text("connected")
    expect(page.locator("[data-trial-status]")).to_contain_text("3 of 5 decisions")
    expect(page.locator("[data-grid] [data-dot=human]")).to_have_count(1)
    expect(page.locator("[data-grid] [data-dot=robot]")).to_have_count(1)
    shots.take(page, "robot-running")
    # the robot stumbles: interrupted, and the next trial repeats it
    page.click("[data-interrupt]")
    expect(page.locator("[data-next]")).to_have_text("Repeat trial 1")
    expect(page.locator("[data-last-text]")).to_contain_text("interrupted")
    page.click("[data-next]")
    expect(page.locator("[data-trial-number]")).to_contain_text("attempt 2")
    page.click("[data-start-trial]")
    robot.walk()
    page.click("[data-end-trial]")
    expect(page.locator("[data-last-outcome]")).not_to_be_empty()
    judged = robot.state()["last_trial"]["judged_outcome"]
    other = "pass" if judged == "meet" else "meet"
    page.fill("[data-by]", "HJ")
    shots.take(page, "robot-judged")
    page.click("[data-override]")
    expect(page.locator("[data-last-text]")).to_contain_text("changed by HJ")
    last = robot.state()["last_trial"]
    assert (last["judged_outcome"], last["final_outcome"], last["overridden_by"]) == (
        judged, other, "HJ",
    )  # fmt: skip

    # trial 2, then the survey about this policy
    page.click("[data-next]")
    page.click("[data-start-trial]")
    robot.walk()
    page.click("[data-end-trial]")
    expect(page.locator("[data-survey]")).to_be_visible()
    for fieldset in page.locator("[data-items] fieldset").all():
        fieldset.locator("input[value='4']").check()
    shots.take(page, "robot-survey")
    page.click("[data-survey] button[type=submit]")
    expect(page.locator("[data-pause]")).to_be_visible()
    page.click("[data-end-pause]")

    # the second policy's two trials, its survey, and the end
    for _ in range(2):
        page.click("[data-next]")
        page.click("[data-start-trial]")
        robot.walk()
        page.click("[data-end-trial]")
    expect(page.locator("[data-survey]")).to_be_visible()
    for fieldset in page.locator("[data-items] fieldset").all():
        fieldset.locator("input[value='2']").check()
    page.click("[data-survey] button[type=submit]")
    expect(page.locator("[data-complete]")).to_be_visible()
    state = robot.state()
    assert state["stage"] == "complete"
    assert [b["ended"] for b in state["blocks"]] == [2, 2]
    assert [b["interrupted"] for b in state["blocks"]] == [1, 0]

    # a reload (or a restarted tablet) finds the session again
    page.reload()
    expect(page.locator("[data-sessions] tbody")).to_contain_text("complete")
