"""Rendering: the printed summary, and the report as a library call (frames in, text out), apart
from the command that writes it."""

from __future__ import annotations

import html
import re

import pandas as pd
import pytest

from analysis.data import DataError
from analysis.methods import apa_p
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
    assert list(table.columns) == [
        "term", "chisq", "df", "p", "converged", "n_participants", "n_rounds"
    ]  # fmt: skip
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
    # the dropouts left some items: the survey paragraph says so, and how many were left out
    assert "not everyone rated every opponent" in served.markdown
    assert "Each participant rated every opponent" not in served.markdown
    assert "the others left out of that item (intent clarity: 3" in served.markdown


def _section(markdown: str, heading: str) -> str:
    return markdown.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]


def test_methods_say_what_was_done_and_results_what_came_out(served):
    """The numbers are in the results; the methods say how main effects were tested (without
    their interaction); the agreement with lme4 is a footnote about the software."""
    methods, results = _section(served.markdown, "Methods"), _section(served.markdown, "Results")
    assert "χ²(" not in methods and "χ²(2) = " in results and "SD 0." in results
    assert "so opponent and condition without opponent × condition" in methods
    assert "lme4's to 2e-5" not in served.markdown
    assert "¹ The GLMM, its tests and contrasts are computed by Corridor's own code" in methods
    assert "not a check of this data set" in methods
    assert served.html.index('id="methods"') < served.html.index('id="results"')


def test_p_values_near_alpha_keep_three_significant_figures():
    assert apa_p(0.0496) == "p = .0496" and apa_p(0.0504) == "p = .0504"
    assert apa_p(0.0449) == "p = .045" and apa_p(0.012) == "p = .012"
    assert apa_p(0.0004) == "p < .001" and apa_p(0.9996) == "p > .999"


def test_every_table_says_how_many_participants_and_rounds(served, tmp_path):
    paths = write_report(served, tmp_path)
    for table in served.tables:
        assert "26 participants" in table.caption, table.stem
        assert ("rounds" in table.caption) != ("answers" in table.caption), table.stem
        written = pd.read_csv(paths[table.stem])
        assert "n_participants" in written.columns, table.stem
        assert {"n_rounds", "n_answers"} & set(written.columns), table.stem
        assert f"### {table.caption}" in served.markdown or not table.on_page
    tidy = pd.read_csv(paths["model_tidy"])
    assert set(tidy["effect"]) == {"fixed", "ran_pars"}
    assert list(tidy.loc[tidy["effect"] == "ran_pars", "term"]) == [
        "sd__(Intercept)", "var__(Intercept)"
    ]  # fmt: skip
    assert tidy["conf_low"].notna().all()  # Wald for fixed effects, profile for the SD


def test_a_boundary_fit_is_called_one_in_the_text():
    analysis = python_analysis("singular")
    report = build_report(analysis)
    results = _section(report.markdown, "Results")
    assert "converged on the boundary of the parameter space (a singular fit" in results
    assert "SD 0.00" in results and "estimated as 0: the boundary" in results
    assert report.markdown.count("Boundary (singular) fit") == 1  # the warning, once


def test_a_report_of_data_no_model_fits_is_descriptive_not_an_error():
    """A pilot of one participant (issue 26): success by opponent and condition, the survey's
    medians, and why the model is missing; no model section, no LaTeX contrast table."""
    rounds = pd.read_csv(FIXTURES / "small.csv.gz")
    surveys = pd.read_csv(FIXTURES / "small_surveys.csv.gz")
    one = rounds[rounds["participant_id"] == "P001"]
    report = render_report(one, surveys[surveys["participant_id"] == "P001"])
    assert report.analysis.results is None and "one participant_id only" in report.markdown
    assert "No model yet" in report.html and "## Model" not in report.markdown
    assert [t.stem for t in report.tables][:1] == ["success_rates"]
    assert "survey_summary" in [t.stem for t in report.tables] and report.latex == {}
    assert report.html.count("data:image/png;base64,") == 3
    # the methods do not describe survey tests the results cannot give
    methods = _section(report.markdown, "Methods")
    assert "repeated-measures ANOVA" not in methods and "only each item's answers" in methods
    assert "too few participants rated every opponent" in _section(report.markdown, "Results")


def test_a_pilot_with_complete_separation_gets_the_descriptive_report():
    """Two participants left of three, one cell all failures (issue 26): no model (its estimates
    would run off to infinity), the note says which cell, the cell's Wilson interval stays in
    [0, 1] with its upper end above 0."""
    rounds = pd.read_csv(FIXTURES / "small.csv.gz")
    two = rounds[rounds["participant_id"].isin(["P001", "P002"])].copy()
    cell = (two["condition"] == "competition") & (two["opponent"] == "neg_te")
    two.loc[cell, "success"] = 0
    report = render_report(two)
    assert report.analysis.results is None
    assert "opponent neg_te, condition competition" in report.markdown
    assert "complete separation" in report.markdown and "## Model" not in report.markdown
    rates = next(t.data for t in report.tables if t.stem == "success_rates").set_index(
        ["condition", "opponent"]
    )
    empty = rates.loc[("competition", "neg_te")]
    assert empty["success_rate"] == 0 and empty["ci_low"] == 0 and 0 < empty["ci_high"] < 0.2


def test_a_report_fits_the_formula_it_is_given():
    rounds = pd.read_csv(FIXTURES / "pairs.csv.gz")
    formula = "success ~ condition + block_order + (1 | participant_id) + (1 | partner_id)"
    report = render_report(rounds, None, formula=formula)
    assert f"Formula: {formula}" in report.markdown
    assert "a random intercept per participant and a random intercept per partner" in (
        report.markdown
    )
    effects = next(t for t in report.tables if t.stem == "random_effects")
    assert list(effects.data["grp"]) == ["participant_id", "partner_id"]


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


def test_a_pilot_of_three_keeps_every_interval_and_axis_in_its_range(tmp_path):
    """Three participants (issue 26): every interval of a proportion stays in [0, 1] (Wilson, or
    the model's logit-scale interval back-transformed), every interval of a mean answer within
    the 1–5 scale, and the figures' axes are the quantity's whole range, whatever the data."""
    from analysis.figures import (
        success_figure,
        success_over_rounds,
        success_over_rounds_figure,
        success_rates,
        survey_figure,
    )

    rounds = pd.read_csv(FIXTURES / "small.csv.gz")
    surveys = pd.read_csv(FIXTURES / "small_surveys.csv.gz")
    three = ["P001", "P002", "P003"]
    report = render_report(
        rounds[rounds["participant_id"].isin(three)], surveys[surveys["participant_id"].isin(three)]
    )
    analysis = report.analysis
    assert analysis.results is not None and analysis.results.n_groups == 3
    tables = {t.stem: t.data for t in report.tables}
    proportions = [
        tables["marginal_means"][["prob_low", "prob_high"]],
        tables["success_rates"][["ci_low", "ci_high"]],
        success_over_rounds(analysis.rounds)[["ci_low", "ci_high"]],
    ]
    for frame in proportions:
        assert frame.notna().all().all() and ((frame >= 0) & (frame <= 1)).all().all()
    means = tables["survey_summary"]
    assert (means[["ci_low", "ci_high", "median", "q1", "q3"]] >= 1).all().all()
    assert (means[["ci_low", "ci_high", "median", "q1", "q3"]] <= 5).all().all()
    # the unclipped t interval of some cell of three answers would leave the scale
    assert (means["ci_high"] == 5).any() or (means["ci_low"] == 1).any()
    assert tables["random_effects"]["profile_low"].iloc[0] >= 0
    for figure in (
        success_figure(analysis.marginal_means, analysis.rounds),
        success_figure(success_rates(analysis.rounds), analysis.rounds),
        success_over_rounds_figure(success_over_rounds(analysis.rounds)),
    ):
        assert all(axis.get_ylim() == (0, 1) for axis in figure.axes)
    assert all(axis.get_xlim() == (-100, 100) for axis in survey_figure(analysis.surveys).axes)
    assert any("Only 3 levels of participant_id" in w for w in analysis.warnings)
