"""`corridor analyze` end to end: real files in, real files out, one-line errors for bad input."""

from __future__ import annotations

import hashlib
import json

import matplotlib.image
import pandas as pd
import pytest

from analysis.synthetic import synthetic_rounds
from corridor import main
from tests.analysis.reference import (
    ESTIMATE_TOL,
    FIXTURES,
    current,
    reference,
    survey_reference,
)
from tests.analysis.reference import written as written_reference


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
    # the contrasts carry R's names and every field the R fixture holds (intervals included)
    assert [(c["condition"], c["contrast"]) for c in written["contrasts"]] == [
        (c["condition"], c["contrast"]) for c in ref["contrasts"]
    ]
    assert all(
        set(c) == set(r) for c, r in zip(written["contrasts"], ref["contrasts"], strict=True)
    )
    assert [
        set(m) >= set(r)
        for m, r in zip(written["marginal_means"], ref["marginal_means"], strict=True)
    ] == [True] * 6
    assert written["warnings"] == [] and "χ²(2) = " in written["results"]
    assert "Type II Wald" in written["methods"] and "χ²(2) = " not in written["methods"]
    # the random effects as VarCorr, the fit's criteria, the nested models' table
    (participants,) = written["random_effects"]
    assert participants["group"] == "participant_id" and participants["terms"] == ["(Intercept)"]
    assert participants["sd"]["(Intercept)"] == pytest.approx(ref["sd_participant"], abs=1e-5)
    assert participants["variance"]["(Intercept)"] == pytest.approx(
        ref["sd_participant"] ** 2, abs=1e-5
    )
    assert len(written["model_comparison"]) == 2 * len(ref["lrt"])
    ref = current("paper")  # what only today's R script writes (profile, AIC, ICC)
    low, high = participants["profile_ci"]["low"], participants["profile_ci"]["high"]
    assert (low, high) == pytest.approx(
        (ref["profile"][0]["low"], ref["profile"][0]["high"]), abs=1e-5
    )
    assert written["aic"] == pytest.approx(ref["aic"], abs=1e-4) and written["singular"] is False
    assert written["icc"]["participant_id"] == pytest.approx(ref["icc"]["participant_id"], abs=1e-5)


@pytest.mark.parametrize("case", ["slopes", "crossed", "uncorrelated", "block_factor"])
def test_glmm_fits_any_lme4_formula_and_writes_its_random_effects(tmp_path, capsys, case):
    """The issue's interface: --formula in lme4's syntax (random slopes, ||, factor(), crossed
    random intercepts), OUT with lme4's coefficient names and every random effect's SD."""
    from tests.analysis.reference import MANIFEST

    ref = written_reference(case)
    spec = MANIFEST["cases"][case]
    out = tmp_path / "glmm.json"
    rounds = FIXTURES / f"{spec['dataset']}.csv.gz"
    argv = ["analyze", "glmm", "--rounds", str(rounds), "--formula", spec["formula"]]
    assert main([*argv, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"Formula: {spec['formula']}" in printed and "Random effects:" in printed
    written = json.loads(out.read_text())
    assert list(written["fixef"]) == list(ref["fixef"])
    for term, expected in ref["fixef"].items():
        assert written["fixef"][term]["estimate"] == pytest.approx(
            expected["estimate"], abs=ESTIMATE_TOL
        )
    assert written["loglik"] == pytest.approx(ref["loglik"], abs=ESTIMATE_TOL)
    sds = {(r["grp"], r["var1"]): r["sdcor"] for r in ref["var_corr"] if r.get("var2") is None}
    ours = {
        (t["group"], name): sd for t in written["random_effects"] for name, sd in t["sd"].items()
    }
    assert ours == pytest.approx(sds, abs=2 * ESTIMATE_TOL)


def test_an_unreadable_formula_is_a_one_line_error(tmp_path, capsys):
    path = str(FIXTURES / "small.csv.gz")
    error = _fails(["analyze", "glmm", "--rounds", path, "--formula", "success ~ opponent"], capsys)
    assert "no random-effect term" in error
    error = _fails(
        ["analyze", "glmm", "--rounds", path, "--formula", "success ~ (1 | partner_id)"], capsys
    )
    assert "partner_id, which the rounds lack" in error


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
    rounds, surveys = FIXTURES / "small.csv.gz", FIXTURES / "small_surveys.csv.gz"
    argv = ["analyze", "report", "--rounds", str(rounds), "--surveys", str(surveys)]
    assert main([*argv, "--out", str(out), "--title", "Pilot <1>"]) == 0
    html = (out / "report.html").read_text()
    markdown = (out / "report.md").read_text()
    # Self-contained: the figures are inside the page, not beside it; the CSS too.
    assert html.count("data:image/png;base64,") == 3 and 'src="fig_' not in html
    assert "<style>" in html and "<title>Pilot &lt;1&gt;</title>" in html
    for figure in ("fig_cc_us", "fig_survey", "fig_success_over_rounds"):
        assert f"({figure}.png)" in markdown
        height, width, _ = matplotlib.image.imread(out / f"{figure}.png").shape
        assert height > 200 and width > 200
    # The numbers in the files are R's (emmeans' contrasts with their Tukey intervals).
    contrasts = pd.read_csv(out / "contrast_table.csv")
    expected = reference("small")["contrasts"]
    for key in ("estimate", "ci_low", "ci_high", "or_low", "or_high"):
        ours = contrasts[key].to_numpy()
        assert ours == pytest.approx([row[key] for row in expected], abs=ESTIMATE_TOL)
    assert list(contrasts["contrast"][:3]) == [
        "Neg-TE − Non-TE",
        "Neg-TE − Pos-TE",
        "Non-TE − Pos-TE",
    ]
    assert (out / "contrast_table.tex").read_text().count(r"\multirow{3}{*}") == 2
    assert "| Collaboration | Neg-TE − Non-TE |" in (out / "contrast_table.md").read_text()
    survey = pd.read_csv(out / "survey_repeated.csv")
    assert set(survey["item"]) == {
        row["item"] for row in survey_reference("small_surveys")["items"]
    }
    for table in (
        "survey_friedman",
        "survey_pairwise",
        "survey_oneway",
        "success_rates",
        "fixed_effects",
        "marginal_means",
        "wald_type2",
        "likelihood_ratio",
    ):
        assert (out / f"{table}.csv").stat().st_size > 0
    written = json.loads((out / "analysis.json").read_text())
    assert len(written["survey"]["items"]) == 5
    for heading in (
        "Methods",
        "Pairwise contrasts",
        "marginal means",
        "Greenhouse",
        "Friedman",
        "Wilcoxon",
        "Reproducibility",
    ):
        assert heading.lower() in html.lower() and heading.lower() in markdown.lower()
    # The footer names the inputs by hash and the command that reproduces the report.
    digest = hashlib.sha256(rounds.read_bytes()).hexdigest()
    assert digest in html and digest in markdown
    assert "corridor analyze report --rounds" in markdown and "'Pilot <1>'" in markdown


def _separated_by_block(tmp_path) -> str:
    """Rounds where block 3 always succeeds and blocks 1-2 never do: every opponent x condition
    cell is mixed (so the data pass the separation check), but the block order slope runs off to
    infinity and the fit cannot converge."""
    rounds = synthetic_rounds(6, 12, seed=9)
    rounds["success"] = (rounds["block_order"] == 3).astype(int)
    return _write(rounds, tmp_path)


def test_a_report_of_data_no_model_fits_yet_is_descriptive_and_says_why(tmp_path, capsys):
    """One participant: no random intercept can be estimated; the report still shows success
    by opponent and condition, and the survey, with the reason at its top (--strict refuses)."""
    one = _write(synthetic_rounds(1, 20, seed=3), tmp_path)
    out = tmp_path / "r"
    assert main(["analyze", "report", "--rounds", one, "--out", str(out)]) == 0
    assert "WARNING: no model, the report is descriptive only" in capsys.readouterr().out
    markdown = (out / "report.md").read_text()
    assert "No model yet" in markdown and "one participant_id only" in markdown
    assert (out / "success_rates.csv").exists() and not (out / "fixed_effects.csv").exists()
    assert "Fixed effects" not in markdown and "## Model" not in markdown
    strict = ["analyze", "report", "--rounds", one, "--out", str(tmp_path / "s"), "--strict"]
    assert "one participant_id only" in _fails(strict, capsys)


def test_a_fit_that_did_not_converge_is_reported_with_warnings(tmp_path, capsys):
    path = _separated_by_block(tmp_path)
    out = tmp_path / "glmm.json"
    assert main(["analyze", "glmm", "--rounds", path, "--json", str(out)]) == 0
    assert capsys.readouterr().out.startswith("WARNING: The GLMM did not converge")
    written = json.loads(out.read_text(), parse_constant=pytest.fail)  # strict JSON
    assert written["converged"] is False and "did not converge" in written["warnings"][0]
    assert {row["converged"] for row in written["lrt"]} == {False}
    assert main(["analyze", "report", "--rounds", path, "--out", str(tmp_path / "r")]) == 0
    html = (tmp_path / "r" / "report.html").read_text()
    banner = html.index('class="warnings"')
    assert banner < html.index('id="methods"') and "did not converge" in html[banner:]
    assert "> **Warning:** The GLMM did not converge" in (tmp_path / "r" / "report.md").read_text()


@pytest.mark.parametrize("analysis", ["glmm", "report"])
def test_strict_refuses_a_fit_that_did_not_converge(tmp_path, capsys, analysis):
    argv = ["analyze", analysis, "--rounds", _separated_by_block(tmp_path), "--strict"]
    argv += ["--out", str(tmp_path / "r")] if analysis == "report" else []
    assert "the GLMM did not converge" in _fails(argv, capsys)
    assert not (tmp_path / "r").exists()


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
    assert "rounds (database)" in (tmp_path / "r" / "report.md").read_text()
    assert contrasts["estimate"].to_numpy() == pytest.approx(expected, abs=ESTIMATE_TOL)
    assert not (tmp_path / "r" / "fig_survey.png").exists()  # no survey table, no survey figure


def test_glmm_leaves_out_the_rounds_without_a_partner_and_says_so(tmp_path, capsys):
    """A raw export of pairs with fallback-agent rounds: the crossed model leaves them out (as
    lme4's na.omit) and says how many, on stderr and in the JSON."""
    from analysis.reference.make_datasets import with_fallbacks
    from analysis.synthetic import paired_rounds

    raw = with_fallbacks(paired_rounds(12, 16, seed=5), seed=5, pairs=3)
    blank = int(raw["partner_id"].isna().sum())
    path, out = tmp_path / "rounds.csv", tmp_path / "glmm.json"
    raw.to_csv(path, index=False)
    formula = "success ~ condition + block_order + (1 | participant_id) + (1 | partner_id)"
    argv = ["analyze", "glmm", "--rounds", str(path), "--formula", formula, "--json", str(out)]
    assert main(argv) == 0
    said = capsys.readouterr()
    assert f"{blank} of the {len(raw)} rounds have a blank partner_id" in said.err
    assert "na.omit" in said.err and "Traceback" not in said.err
    written = json.loads(out.read_text())
    assert (written["n_obs"], written["n_dropped"]) == (len(raw) - blank, blank)
    assert written["dropped"] == {"partner_id": blank}
    assert any("left out of the GLMM" in w for w in written["warnings"])
