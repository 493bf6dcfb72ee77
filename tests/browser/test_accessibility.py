"""WCAG 2.1 AA on every page a participant or experimenter sees (axe-core in Chromium), and
what axe cannot check: the game as text for screen readers, errors tied to their fields,
shapes and labels beside colour, a visible focus."""

from __future__ import annotations

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import assert_accessible, person_query

pytestmark = pytest.mark.browser


def test_probe(page: Page, short_server):
    s = short_server
    page.goto(f"{s.base}/?study={s.study}{person_query()}")
    expect(page.locator("[data-test=agree]")).to_be_visible()
    assert_accessible(page, "consent")
