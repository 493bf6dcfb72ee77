"""The robot study kind in the console's form: the kind chosen, the robot section's fields
edited and checked by the schema beside them, the protocol's JSON following."""

from __future__ import annotations

import json

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import start_server
from tests.conftest import ADMIN_TOKEN

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("robot-form"), blocks={"rounds": 2})
    yield server
    server.stop()


def test_the_form_makes_an_in_person_robot_protocol(page: Page, server):
    page.goto(f"{server.base}/admin.html#token={ADMIN_TOKEN}")
    page.click("[data-new-study]")
    kind = page.locator("[data-path='kind']")
    expect(kind).to_have_value("web")
    kind.select_option("in_person_robot")
    width = page.locator("[data-path='robot.region.width_m']")
    width.fill("0.2")
    expect(page.locator("[data-problem='robot.region.width_m']")).to_contain_text(
        "greater than 0.5"
    )
    width.fill("3")
    page.locator("[data-path='robot.meet.rule']").select_option("lateral_distance")
    page.locator("[data-path='robot.meet.lateral_threshold_m']").fill("0.4")
    expect(page.locator("[data-problem='robot.region.width_m']")).to_have_text("")
    expect(page.locator("[data-check]")).to_contain_text("Ready: a valid protocol")
    page.locator(".advanced summary").click()
    protocol = json.loads(page.locator("[data-json]").input_value())
    assert protocol["kind"] == "in_person_robot"
    assert protocol["robot"]["region"]["width_m"] == 3
    assert protocol["robot"]["meet"] == {"rule": "lateral_distance", "lateral_threshold_m": 0.4}
