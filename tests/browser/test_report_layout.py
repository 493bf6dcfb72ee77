"""The analysis report on a phone-wide screen: the page itself never scrolls sideways; a table
wider than the screen scrolls inside its own box, and figures shrink to fit."""

from __future__ import annotations

import pandas as pd
import pytest
from playwright.sync_api import Page

from analysis.report import render_report, write_report
from tests.analysis.reference import FIXTURES

pytestmark = pytest.mark.browser


def test_wide_tables_scroll_in_their_box_not_the_page(page: Page, tmp_path):
    rounds = pd.read_csv(FIXTURES / "small.csv.gz")
    surveys = pd.read_csv(FIXTURES / "small_surveys.csv.gz")
    three = ["P001", "P002", "P003"]  # a pilot, as an experimenter checks it
    report = render_report(
        rounds[rounds["participant_id"].isin(three)], surveys[surveys["participant_id"].isin(three)]
    )
    paths = write_report(report, tmp_path)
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
