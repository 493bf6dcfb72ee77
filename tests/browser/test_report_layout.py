"""The analysis report on a phone-wide screen: the page itself never scrolls sideways; a table
wider than the screen scrolls inside its own box, and figures shrink to fit."""

from __future__ import annotations

import pandas as pd
import pytest
from playwright.sync_api import Page

from analysis.report import render_report, write_report
from tests.analysis.reference import FIXTURES

pytestmark = pytest.mark.browser


def _pilot(participants: list[str]):
    rounds = pd.read_csv(FIXTURES / "small.csv.gz")
    surveys = pd.read_csv(FIXTURES / "small_surveys.csv.gz")
    return render_report(
        rounds[rounds["participant_id"].isin(participants)],
        surveys[surveys["participant_id"].isin(participants)],
    )


def test_wide_tables_scroll_in_their_box_not_the_page(page: Page, tmp_path, shots):
    paths = write_report(_pilot(["P001", "P002", "P003"]), tmp_path)  # as an experimenter checks
    page.set_viewport_size({"width": 400, "height": 800})
    page.goto(paths["html"].as_uri())
    width = page.evaluate("window.innerWidth")
    assert page.evaluate("document.documentElement.scrollWidth") <= width
    boxes = page.evaluate(
        """() => [...document.querySelectorAll('table')].map(t => ({
            box: t.parentElement.className,
            overflow: getComputedStyle(t.parentElement).overflowX,
            wider: t.parentElement.scrollWidth > t.parentElement.clientWidth,
            id: t.closest('section').id,
        }))"""
    )
    assert len(boxes) >= 10
    assert all(b["box"] == "scroll" and b["overflow"] == "auto" for b in boxes), boxes
    # the nested models' formulas make that table wider than a phone: it scrolls, in its box
    assert {b["id"]: b["wider"] for b in boxes}["model_comparison"]
    images = page.evaluate(
        "[...document.images].map(i => i.getBoundingClientRect().right <= window.innerWidth)"
    )
    assert images and all(images)
    page.locator("#model_comparison").scroll_into_view_if_needed()
    shots.take(page, "report-pilot-phone", full_page=False)
    page.set_viewport_size({"width": 1100, "height": 1400})
    page.goto(paths["html"].as_uri())
    shots.take(page, "report-pilot", full_page=False)


def test_a_report_without_a_model_says_why_at_its_top(page: Page, tmp_path, shots):
    """One participant (issue 26): the note is the first thing on the page, then the methods and
    the descriptive figures and tables; no model section."""
    paths = write_report(_pilot(["P001"]), tmp_path)
    page.set_viewport_size({"width": 1100, "height": 1400})
    page.goto(paths["html"].as_uri())
    note = page.locator(".warnings[role=alert]")
    assert "No model yet" in note.inner_text() and "one participant_id only" in note.inner_text()
    assert note.bounding_box()["y"] < page.locator("#methods").bounding_box()["y"]
    assert page.locator("#model").count() == 0 and page.locator("img").count() == 3
    shots.take(page, "report-descriptive", full_page=False)


def test_a_two_policy_report_puts_the_papers_table_beside_ours(page: Page, tmp_path, shots):
    """The paper's in-person design (issue 28): the two-row table, the paper's numbers beside in
    their own box (wider than a phone: it scrolls there, not the page), then the figure."""
    report = render_report(
        pd.read_csv(FIXTURES / "robot.csv.gz"), pd.read_csv(FIXTURES / "robot_surveys.csv.gz")
    )
    paths = write_report(report, tmp_path)
    page.set_viewport_size({"width": 400, "height": 800})
    page.goto(paths["html"].as_uri())
    assert page.evaluate("document.documentElement.scrollWidth") <= page.evaluate(
        "window.innerWidth"
    )
    for stem in ("paper_contrasts", "survey_paired"):
        box = page.locator(f"#{stem} .scroll")
        assert box.evaluate("b => b.scrollWidth > b.clientWidth"), stem
    page.set_viewport_size({"width": 1100, "height": 1400})
    page.goto(paths["html"].as_uri())
    ours, paper = (
        page.locator("#contrast_table tbody tr"),
        page.locator("#paper_contrasts tbody tr"),
    )
    assert ours.count() == 2 and paper.count() == 4  # ours, then the paper's, per contrast
    assert paper.nth(1).locator("td").nth(2).inner_text() == "the paper"
    assert paper.nth(1).locator("td").nth(3).inner_text() == "-0.21"
    figure = page.locator("#fig_cc_human_robot_exp img")
    assert figure.evaluate("i => i.complete && i.naturalWidth > 0")
    assert page.locator("#paper_contrasts").bounding_box()["y"] < figure.bounding_box()["y"]
    page.locator("#contrast_table").scroll_into_view_if_needed()
    shots.take(page, "report-two-policies", full_page=False)
