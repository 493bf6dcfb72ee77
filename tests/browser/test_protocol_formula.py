"""The report's model in the console's form: the protocol's analysis.formula, checked by the
schema (lme4's syntax, read by analysis.formula) beside the field."""

from __future__ import annotations

import json

import pytest
from playwright.sync_api import Page, expect

from analysis.formula import DEFAULT_FORMULA
from tests.browser.conftest import start_server
from tests.conftest import ADMIN_TOKEN

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("formula"), blocks={"rounds": 2})
    yield server
    server.stop()


def test_the_form_edits_the_reports_formula_and_shows_what_is_wrong_with_it(page: Page, server):
    page.goto(f"{server.base}/admin.html#token={ADMIN_TOKEN}")
    page.click("[data-new-study]")
    formula = page.locator("[data-path='analysis.formula']")
    expect(formula).to_have_value(DEFAULT_FORMULA)
    formula.fill("success ~ opponent + (1 + | participant_id)")
    expect(page.locator("[data-problem='analysis.formula']")).to_contain_text("unexpected '|'")
    expect(page.locator("[data-check]")).to_contain_text("1 problem to fix")
    slopes = "success ~ opponent * condition + (1 + opponent | participant_id)"
    formula.fill(slopes)
    expect(page.locator("[data-problem='analysis.formula']")).to_have_text("")
    expect(page.locator("[data-check]")).to_contain_text("Ready: a valid protocol")
    page.locator(".advanced summary").click()
    assert json.loads(page.locator("[data-json]").input_value())["analysis"]["formula"] == slopes
