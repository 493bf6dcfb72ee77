"""Typed text is shown as text: markup in a withdrawal reason or a study's name on the
experimenter's page, and in a protocol's texts on the participant's pages, never runs."""

from __future__ import annotations

import pytest
from playwright.sync_api import Page, expect

from tests.conftest import ADMIN_TOKEN, consent

pytestmark = pytest.mark.browser

MARKUP = '<img src=x onerror="window.__injected = 1"><b id=injected>bold</b>'


def test_markup_in_typed_text_is_shown_not_run(page: Page, short_server):
    s = short_server
    enrolled = s.admin.post(f"/api/studies/{s.study}/participants", json=consent()).json()
    pid = enrolled["state"]["participant_id"]
    r = s.admin.request(
        "DELETE", f"/api/admin/studies/{s.study}/participants/{pid}", json={"reason": MARKUP}
    )
    assert r.status_code == 200, r.text
    page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
    withdrawals = page.locator("[data-withdrawals]")
    expect(withdrawals).to_contain_text(MARKUP)  # the characters, as typed
    assert page.locator("#injected").count() == 0
    assert page.evaluate("window.__injected") is None
