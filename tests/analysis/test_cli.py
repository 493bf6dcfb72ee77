"""`corridor analyze` end to end: real files in, real files out, one-line errors for bad input."""

from __future__ import annotations

import json

import matplotlib.image
import pandas as pd
import pytest

from analysis.synthetic import synthetic_rounds
from corridor import main
from tests.analysis.reference import ESTIMATE_TOL, FIXTURES, python_analysis, reference


def _fails(argv, capsys) -> str:
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    error = capsys.readouterr().err
    assert "Traceback" not in error
    assert error.count("\n") == 1
    return error


def test_glmm_prints_an_r_like_summary_and_writes_json(tmp_path, capsys):
    out = tmp_path / "glmm.json"
    assert (
        main(["analyze", "glmm", "--rounds", str(FIXTURES / "paper.csv.gz"), "--json", str(out)])
        == 0
    )
    printed = capsys.readouterr().out
    assert "Fixed effects:" in printed and "Type II Wald" in printed
    written = json.loads(out.read_text())
    ref = reference("paper")
    assert written["n_obs"] == ref["n_obs"] and written["converged"] is True
    assert [row["term"] for row in written["anova"]] == [row["term"] for row in ref["anova"]]
    assert [row["term"] for row in written["lrt"]] == [row["term"] for row in ref["lrt"]]
    for term, expected in ref["fixef"].items():
        assert set(written["fixef"][term]) == {"estimate", "se", "z", "p"}
        assert written["fixef"][term]["estimate"] == pytest.approx(
            expected["estimate"], abs=ESTIMATE_TOL
        )
    assert [(c["condition"], c["contrast"], set(c)) for c in written["contrasts"]] == [
        (
            c["condition"],
            c["contrast"],
            {"condition", "contrast", "estimate", "se", "z", "p_tukey", "odds_ratio"},
        )
        for c in ref["contrasts"]
    ]


def _write(frame: pd.DataFrame, tmp_path) -> str:
    path = tmp_path / "rounds.csv"
    frame.to_csv(path, index=False)
    return str(path)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f: f.drop(columns=["block_order"]), "lacks the column(s) block_order"),
        (
            lambda f: f.replace({"opponent": {"pos_te": "pos-te"}}),
            "unknown opponent level(s) 'pos-te'",
        ),
        (lambda f: f[f["opponent"] == "non_te"], "one opponent level only (non_te)"),
        (lambda f: f.assign(success=1), "complete separation"),
    ],
)
def test_glmm_names_the_problem_with_bad_input(tmp_path, capsys, change, message):
    path = _write(change(synthetic_rounds(6, 12, seed=9)), tmp_path)
    assert message in _fails(["analyze", "glmm", "--rounds", path], capsys)


def test_missing_file_and_bad_nagq_are_named(tmp_path, capsys):
    assert "not found" in _fails(["analyze", "glmm", "--rounds", str(tmp_path / "x.csv")], capsys)
    path = str(FIXTURES / "small.csv.gz")
    assert "--nagq must be at least 1" in _fails(
        ["analyze", "glmm", "--rounds", path, "--nagq", "0"], capsys
    )


def test_report_from_a_database_without_exports_is_a_clear_error(tmp_path, capsys):
    error = _fails(
        ["analyze", "report", "--db", f"sqlite:///{tmp_path / 'a.sqlite'}", "--out", str(tmp_path)],
        capsys,
    )
    assert "not supported until the study database exists" in error


def test_report_writes_html_markdown_figures_and_tables(tmp_path, capsys):
    out = tmp_path / "report"
    argv = ["analyze", "report", "--rounds", str(FIXTURES / "small.csv.gz")]
    argv += ["--surveys", str(FIXTURES / "small_surveys.csv.gz"), "--out", str(out)]
    assert main(argv) == 0
    html = (out / "report.html").read_text()
    markdown = (out / "report.md").read_text()
    # Self-contained: the figures are inside the page, not beside it.
    assert html.count("data:image/png;base64,") == 2 and 'src="fig_' not in html
    for figure in ("fig_cc_us", "fig_survey"):
        assert f"({figure}.png)" in markdown
        height, width, _ = matplotlib.image.imread(out / f"{figure}.png").shape
        assert height > 200 and width > 200
    analysis = python_analysis("small")
    contrasts = pd.read_csv(out / "contrasts.csv")
    pd.testing.assert_series_equal(contrasts["estimate"], analysis.contrasts["estimate"])
    wald = pd.read_csv(out / "wald_type2.csv")
    assert list(wald["term"]) == list(analysis.wald["term"])
    for table in ("survey_oneway", "survey_repeated", "success_rates", "fixed_effects"):
        assert (out / f"{table}.csv").stat().st_size > 0
        assert table.replace("_", " ") in markdown.lower() or table in markdown
    for heading in ("Type II Wald", "Pairwise contrasts", "one-way ANOVA", "repeated-measures"):
        assert heading in html and heading in markdown


def test_glmm_with_adaptive_quadrature_matches_lme4_nagq5(tmp_path, capsys):
    out = tmp_path / "glmm.json"
    argv = ["analyze", "glmm", "--rounds", str(FIXTURES / "small.csv.gz"), "--nagq", "5"]
    assert main([*argv, "--json", str(out)]) == 0
    assert "Adaptive Gauss-Hermite Quadrature, nAGQ = 5" in capsys.readouterr().out
    written = json.loads(out.read_text())
    assert written["nagq"] == 5
    assert written["loglik"] == pytest.approx(
        reference("small")["nagq5"]["loglik"], abs=ESTIMATE_TOL
    )


def test_report_reads_the_study_database_export_tables(tmp_path, capsys):
    import sqlalchemy

    url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    engine = sqlalchemy.create_engine(url)
    pd.read_csv(FIXTURES / "small.csv.gz").to_sql("round_export", engine, index=False)
    engine.dispose()
    assert main(["analyze", "report", "--db", url, "--out", str(tmp_path / "r")]) == 0
    contrasts = pd.read_csv(tmp_path / "r" / "contrasts.csv")
    expected = [row["estimate"] for row in reference("small")["contrasts"]]
    assert contrasts["estimate"].to_numpy() == pytest.approx(expected, abs=ESTIMATE_TOL)
    assert not (tmp_path / "r" / "fig_survey.png").exists()  # no survey table, no survey figure
