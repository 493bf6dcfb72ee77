"""Rendering: the printed summary and the report files, apart from the command that calls them."""

from __future__ import annotations

import pandas as pd

from analysis.report import glmm_text, write_report
from tests.analysis.reference import python_analysis


def test_printed_summary_holds_the_model_the_tests_and_the_contrasts():
    text = glmm_text(python_analysis("paper"))
    assert text.startswith("Generalized linear mixed model fit by maximum likelihood (Laplace")
    assert "success ~ opponent * condition + block_order + (1 | participant_id)" in text
    for section in ("Type II Wald", "likelihood-ratio", "Pairwise contrasts"):
        assert section in text
    assert text.count("neg_te - pos_te") == 2  # once per condition


def test_report_without_surveys_leaves_out_their_sections(tmp_path):
    analysis = python_analysis("null_effect")
    paths = write_report(analysis, tmp_path)
    assert "fig_survey" not in paths and "survey_oneway" not in paths
    markdown = paths["markdown"].read_text()
    assert "Survey" not in markdown and "![" in markdown
    table = pd.read_csv(paths["likelihood_ratio"])
    pd.testing.assert_frame_equal(table, analysis.lrt, check_dtype=False)
    assert paths["html"].read_text().count("data:image/png;base64,") == 1
