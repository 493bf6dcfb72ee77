"""Rendering: the printed summary, and the report as a library call (frames in, text out), apart
from the command that writes it."""

from __future__ import annotations

import html
import re

import pandas as pd
import pytest

from analysis.data import DataError
from analysis.report import (
    ReportMeta,
    build_report,
    contrast_latex,
    glmm_text,
    render_report,
    stylesheet,
    write_report,
)
from tests.analysis.reference import FIXTURES, python_analysis


def test_printed_summary_holds_the_model_the_tests_and_the_contrasts():
    text = glmm_text(python_analysis("paper"))
    assert text.startswith("Generalized linear mixed model fit by maximum likelihood (Laplace")
    assert "success ~ opponent * condition + block_order + (1 | participant_id)" in text
    for section in ("Type II Wald", "likelihood-ratio", "emmeans", "marginal means"):
        assert section in text
    assert text.count("neg_te - pos_te") == 2  # once per condition


def test_report_without_surveys_leaves_out_their_sections(tmp_path):
    analysis = python_analysis("null_effect")
    paths = write_report(build_report(analysis), tmp_path)
    assert "fig_survey" not in paths and "survey_repeated" not in paths
    markdown = paths["markdown"].read_text()
    assert "Survey" not in markdown and "![" in markdown
    table = pd.read_csv(paths["likelihood_ratio"])
    assert list(table.columns) == ["term", "chisq", "df", "p", "converged"]
    assert paths["html"].read_text().count("data:image/png;base64,") == 2


@pytest.fixture(scope="module")
def served():
    """What the study server renders: raw export frames in, the stylesheet linked."""
    rounds = pd.read_csv(FIXTURES / "dropouts.csv.gz")
    surveys = pd.read_csv(FIXTURES / "dropouts_surveys.csv.gz")
    meta = ReportMeta(
        title="Study ABC",
        stylesheet_url="/api/admin/report.css",
        inputs={"rounds": "f00d"},
        generated_at="2026-01-02T03:04:05+00:00",
    )
    return render_report(rounds, surveys, meta)


def test_a_served_report_obeys_a_content_security_policy_without_unsafe_inline(served):
    """CSP `style-src 'self'` blocks <style> blocks and style attributes; scripts are blocked too.
    Images may only be data: URLs."""
    page = served.html
    assert '<link rel="stylesheet" href="/api/admin/report.css">' in page
    assert "<style" not in page and " style=" not in page and "<script" not in page
    sources = re.findall(r'<img [^>]*src="([^"]*)"', page)
    assert len(sources) == 3 and all(s.startswith("data:image/png;base64,") for s in sources)
    assert "table" in stylesheet() and ".warnings" in stylesheet()


def test_a_served_report_says_where_it_came_from(served):
    for text in (served.html, served.markdown):
        assert "Study ABC" in text and "f00d" in text and "2026-01-02T03:04:05+00:00" in text
        assert "numpy" in text and "scipy" in text  # software versions
    assert served.html.index("Methods") < served.html.index("Reproducibility")


def test_the_methods_paragraph_words_the_tests_as_the_paper_does(served):
    analysis = served.analysis
    wald = analysis.wald.set_index("term")
    expected = f"opponent χ²(2) = {wald.loc['opponent', 'chisq']:.2f}, p < .001"
    assert expected in served.markdown and html.escape(expected) in served.html
    block = wald.loc["block_order"]
    assert f"block order χ²(1) = {block.chisq:.2f}, p = .{round(block.p * 1000):03d}" in (
        served.markdown
    )
    assert f"{analysis.results.n_obs:,} rounds from 26 participants" in served.markdown
    # the dropouts left some items: the survey paragraph says how many were left out
    assert "left out of that item (intent clarity: 3" in served.markdown


def test_the_contrast_table_is_the_papers_in_latex():
    contrasts = python_analysis("paper").contrasts
    tex = contrast_latex(contrasts, label="tab:sim-glmm")
    assert r"\label{tab:sim-glmm}" in tex and r"\toprule" in tex and r"\bottomrule" in tex
    rows = [
        line for line in tex.splitlines() if line.endswith((r"\\", r"\midrule", r"\bottomrule"))
    ]
    assert len(rows) == 7  # the header and six contrasts
    assert rows[1].startswith(r"\multirow{3}{*}{Collaboration} & Neg-TE $-$ Non-TE & ")
    assert rows[3].endswith(r"\\ \midrule") and rows[4].startswith(r"\multirow{3}{*}{Competition}")
    # p < .05 is in bold, with its odds ratio, as in the paper
    significant = contrasts["p_tukey"] < 0.05
    assert sum(r"\textbf{" in row for row in rows[1:]) == significant.sum()


def test_bad_frames_raise_a_data_error_naming_the_problem():
    rounds = pd.read_csv(FIXTURES / "small.csv.gz")
    with pytest.raises(DataError, match="lacks the column"):
        render_report(rounds.drop(columns=["success"]))
    with pytest.raises(DataError, match="holds no rows"):
        render_report(rounds.iloc[:0])
    # a study with no survey answers yet: the report leaves the survey out
    empty = pd.DataFrame(columns=["participant_id", "opponent", "block_order", "item", "response"])
    assert "Survey" not in render_report(rounds, empty).markdown
