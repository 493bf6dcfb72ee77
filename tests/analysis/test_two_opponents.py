"""A design of two opponents, as the paper's in-person study (Pos-TE and Neg-TE robots, 21
participants, 80 trials each; issue 28): the synthetic study in the server's export columns, the
contrast table in the layout of tab:human-robot-glmm with the paper's numbers beside ours, the
success figure, and the survey as paired tests (no ANOVA of two levels), each against R."""

from __future__ import annotations

import json
import math
import re

import matplotlib.pyplot as plt
import pandas as pd
import pytest
from matplotlib.collections import PathCollection

from analysis.data import DataError, load_rounds, load_surveys, validate_rounds, validate_surveys
from analysis.figures import success_figure
from analysis.paper import HUMAN_ROBOT, paper_design
from analysis.pipeline import analyse
from analysis.report import build_report, render_report, survey_text, write_report
from analysis.survey import is_paired, paired_comparison, survey_tests
from analysis.synthetic import robot_rounds, robot_surveys, synthetic_rounds
from corridor import main
from tests.analysis.reference import (
    ESTIMATE_TOL,
    FIXTURES,
    SE_RTOL,
    SURVEY_RTOL,
    close_p,
    survey_reference,
)
from tests.analysis.reference import reference as glmm_reference


@pytest.fixture(scope="module")
def robot():
    """The committed two-opponent fixture, analysed with its survey."""
    return analyse(
        load_rounds(FIXTURES / "robot.csv.gz"), load_surveys(FIXTURES / "robot_surveys.csv.gz")
    )


def test_the_synthetic_in_person_study_has_the_papers_design_in_the_export_columns():
    from server.services.export import ROUND_COLUMNS, SURVEY_COLUMNS

    rounds = robot_rounds(21, 80, seed=4)
    assert tuple(rounds.columns) == ROUND_COLUMNS  # what the robot server will export
    assert len(rounds) == 21 * 2 * 80 and set(rounds["opponent"]) == {"pos_te", "neg_te"}
    blocks = rounds.groupby("participant_id")[["opponent", "block_order"]].apply(
        lambda f: tuple(f.drop_duplicates().sort_values("block_order")["opponent"])
    )
    assert len(blocks) == 21 and blocks.value_counts().to_dict() == {
        ("neg_te", "pos_te"): 11,
        ("pos_te", "neg_te"): 10,
    }  # counterbalanced by arrival
    # the outcome is what both objectives are judged against; the scores add up per block
    assert (rounds["success"] == (rounds["outcome"] == rounds["own_objective"])).all()
    assert (rounds["opponent_success"] == (rounds["outcome"] == rounds["opponent_objective"])).all()
    collaboration = rounds["own_objective"] == rounds["opponent_objective"]
    assert (collaboration == (rounds["condition"] == "collaboration")).all()
    by_block = rounds.groupby(["participant_id", "block_order"])
    assert (rounds["participant_score"] == by_block["success"].cumsum()).all()
    assert (rounds["opponent_score"] == by_block["opponent_success"].cumsum()).all()
    assert (pd.to_datetime(rounds["ended_at"]) > pd.to_datetime(rounds["started_at"])).all()
    validate_rounds(rounds)
    surveys = robot_surveys(rounds, seed=4)
    assert tuple(surveys.columns) == SURVEY_COLUMNS and len(surveys) == 21 * 2 * 5
    validate_surveys(surveys)
    pd.testing.assert_frame_equal(rounds, robot_rounds(21, 80, seed=4))


def test_the_two_row_contrast_table_is_rs_emmeans(robot):
    theirs = glmm_reference("robot")["contrasts"]
    ours = robot.contrasts
    assert list(ours["condition"]) == ["collaboration", "competition"]
    assert list(ours["contrast"]) == ["neg_te - pos_te"] * 2
    for row, ref in zip(ours.itertuples(), theirs, strict=True):
        assert row.estimate == pytest.approx(ref["estimate"], abs=ESTIMATE_TOL)
        assert row.se == pytest.approx(ref["se"], rel=SE_RTOL)
        assert close_p(row.p_tukey, ref["p_tukey"])
        # with two means Tukey's adjustment is none: the two-sided z-test
        assert row.p_tukey == pytest.approx(math.erfc(abs(row.z) / math.sqrt(2)), rel=1e-12)


def test_the_report_shows_the_papers_table_with_its_numbers_beside_ours(robot, tmp_path):
    report = build_report(robot)
    tables = {t.stem: t for t in report.tables}
    assert list(tables) == [
        "contrast_table", "paper_contrasts", "paper_tests", "marginal_means", "random_effects",
        "wald_type2", "likelihood_ratio", "model_comparison", "fixed_effects", "contrasts",
        "model_tidy", "model_glance", "success_rates", "survey_paired", "survey_summary",
    ]  # fmt: skip
    contrast = tables["contrast_table"]
    assert [row[:2] for row in contrast.cells] == [
        ["Collaboration", "Neg-TE − Pos-TE"],
        ["Competition", "Neg-TE − Pos-TE"],
    ]
    assert "Tukey's adjustment leaves p as the two-sided z-test's" in contrast.note
    beside = tables["paper_contrasts"]
    r = glmm_reference("robot")["contrasts"]
    # per contrast a row of ours (R's, to the table's digits) and under it the paper's, as printed
    lead = [["Collaboration", "Neg-TE − Pos-TE"], ["Competition", "Neg-TE − Pos-TE"]]
    ours = [
        [
            "these data",
            f"{c['estimate']:.2f}",
            f"{c['se']:.3f}",
            f"{c['z']:.2f}",
            p,
            f"{c['odds_ratio']:.2f}",
        ]
        for c, p in zip(r, ("0.0077", "0.2222"), strict=True)
    ]
    paper = [
        ["the paper", "-0.21", "(0.111)", "-1.90", "0.057", "0.81"],
        ["the paper", "-0.07", "(0.106)", "-0.66", "0.51", "0.93"],
    ]
    assert beside.cells == [[*lead[i], *row] for i in range(2) for row in (ours[i], paper[i])]
    anova = {a["term"]: a for a in glmm_reference("robot")["anova"]}
    tests = tables["paper_tests"].data.set_index("term")
    assert tests.loc["opponent", "chisq"] == pytest.approx(anova["opponent"]["chisq"], rel=3e-4)
    assert tests.loc["opponent", "paper_chisq"] == 3.293
    assert tests.loc["block_order", "paper_p"] == 0.176
    latex = report.latex["contrast_table"]
    assert r"\label{tab:human-robot-glmm}" in latex and r"\multirow" not in latex.split("\n", 1)[1]
    assert "\nCollaboration & Neg-TE $-$ Pos-TE & " in latex
    paths = write_report(report, tmp_path)
    assert "fig_cc_human_robot_exp" in paths and "fig_cc_us" not in paths
    page = paths["html"].read_text()
    assert page.index('id="contrast_table"') < page.index('id="paper_contrasts"')
    assert "(fig:cc_human_robot_exp)" in page and "(fig:survey_human-robot)" in page
    saved = json.loads(paths["json"].read_text())
    assert saved["opponents"] == ["neg_te", "pos_te"]
    assert saved["paper"]["label"] == "tab:human-robot-glmm"
    assert saved["paper"]["contrasts"][0]["paper_z"] == -1.9


def test_the_survey_compares_the_two_policies_by_paired_tests_as_r(robot, tmp_path):
    assert is_paired(robot.survey) and robot.survey_oneway is None
    for name in ("robot_surveys", "pair_surveys"):
        tests = survey_tests(load_surveys(FIXTURES / f"{name}.csv.gz"))
        table = paired_comparison(tests).set_index("item")
        items = survey_reference(name)["items"]
        assert list(table.index) == [i["item"] for i in items]
        for item in items:
            row, (t,), (w,) = table.loc[item["item"]], item["paired_t"], item["pairwise"]
            for ours, theirs in (
                ("mean_difference", t["mean_difference"]),
                ("ci_low", t["ci_low"]),
                ("ci_high", t["ci_high"]),
                ("t", t["t"]),
                ("p_t", t["p"]),
                ("d_z", t["d_z"]),
                ("v", w["statistic"]),
                ("p_wilcoxon", w["p"]),
                ("r", w["r"]),
                ("p_t_holm_items", item["paired_holm_items"]["paired_t"]),
                ("p_wilcoxon_holm_items", item["paired_holm_items"]["wilcoxon"]),
            ):
                assert row[ours] == pytest.approx(theirs, rel=SURVEY_RTOL, abs=1e-14), ours
            assert row["df"] == t["df"] and bool(row["exact"]) == w["exact"]
    report = build_report(robot)
    stems = [t.stem for t in report.tables]
    assert "survey_paired" in stems and "survey_summary" in stems
    for anova in ("survey_repeated", "survey_friedman", "survey_oneway", "survey_pairwise"):
        assert anova not in stems
    assert "paired t-test" in report.markdown and "repeated-measures ANOVA" not in report.markdown
    survey = robot.to_json()["survey"]
    assert survey["design"] == "paired" and len(survey["paired"]) == 5
    assert all("rm_anova" not in item and "friedman" not in item for item in survey["items"])


def test_three_opponents_keep_the_human_agent_layout():
    """The paper's web study: tab:human-agent-glmm, Tukey over three means, the RM-ANOVA."""
    rounds = pd.read_csv(FIXTURES / "small.csv.gz")
    report = render_report(rounds, pd.read_csv(FIXTURES / "small_surveys.csv.gz"))
    stems = [t.stem for t in report.tables]
    assert "paper_contrasts" not in stems and "survey_repeated" in stems
    assert "survey_paired" not in stems and "survey_oneway" in stems
    assert r"\label{tab:human-agent-glmm}" in report.latex["contrast_table"]
    assert report.figures[0].stem == "fig_cc_us"
    assert "paper" not in report.analysis.to_json()


def test_the_papers_numbers_only_beside_data_of_its_design():
    rounds = validate_rounds(pd.read_csv(FIXTURES / "robot.csv.gz"))
    other = "success ~ opponent * condition + factor(block_order) + (1 | participant_id)"
    assert paper_design(analyse(rounds, formula=other)) is None  # another model
    assert paper_design(analyse(rounds)) is HUMAN_ROBOT
    # two opponents, but not the paper's two: the two-opponent layout, no paper beside it
    web = synthetic_rounds(12, 40, seed=5)
    web = web[web["opponent"] != "neg_te"].copy()
    web["block_order"] = web.groupby("participant_id")["block_order"].rank(method="dense")
    report = render_report(web)
    assert "paper_contrasts" not in [t.stem for t in report.tables]
    assert r"\label{tab:human-robot-glmm}" in report.latex["contrast_table"]
    assert report.analysis.contrasts["contrast"].tolist() == ["non_te - pos_te"] * 2


def test_the_success_figure_has_a_point_and_interval_per_policy_and_condition(robot):
    figure = success_figure(robot.marginal_means, robot.rounds)
    axes = figure.axes
    assert [a.get_title() for a in axes] == ["Collaboration", "Competition"]
    for axis, condition in zip(axes, ("collaboration", "competition"), strict=True):
        assert [t.get_text() for t in axis.get_xticklabels()] == ["Neg-TE", "Pos-TE"]
        means = robot.marginal_means.loc[robot.marginal_means["condition"] == condition, "prob"]
        points = [line.get_ydata()[0] for line in axis.get_lines() if line.get_marker() == "o"]
        assert points == pytest.approx(means.to_list())
        # the 21 participants' own rates behind them, per policy
        dots = [c for c in axis.collections if isinstance(c, PathCollection)]
        assert sum(len(c.get_offsets()) for c in dots) == 42
    plt.close(figure)


def test_glmm_and_survey_commands_print_the_two_policy_tables(tmp_path, capsys):
    out = tmp_path / "glmm.json"
    rounds = str(FIXTURES / "robot.csv.gz")
    assert main(["analyze", "glmm", "--rounds", rounds, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    table = printed[printed.index("Pairwise contrasts of opponent within condition (") :]
    rows = [" ".join(line.split()[:4]) for line in table.splitlines()[2:4]]
    assert rows == ["Collaboration Neg-TE − Pos-TE", "Competition Neg-TE − Pos-TE"]
    assert "beside the paper's tab:human-robot-glmm" in printed and "0.057" in printed
    assert json.loads(out.read_text())["paper"]["tests"][0]["paper_chisq"] == 3.293
    surveys = str(FIXTURES / "robot_surveys.csv.gz")
    assert main(["analyze", "survey", "--surveys", surveys, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "paired t-test and Wilcoxon" in printed and "repeated-measures" not in printed
    assert printed.count("Neg-TE − Pos-TE") == 5
    assert survey_text(robot_tests := survey_tests(load_surveys(surveys))) in printed
    assert json.loads(out.read_text())["paired"][0]["item"] == robot_tests[0].item


def test_outcomes_judged_from_the_track_beside_the_final_ones_and_a_refit_on_them():
    """The robot server's export keeps the outcome judged from the track beside the final one
    (the experimenter may change it); the report counts the changes and refits on the judged."""
    exported = robot_rounds(21, 80, seed=28, changed=0.08, gaps=0.01)
    base = robot_rounds(21, 80, seed=28)
    pd.testing.assert_frame_equal(exported[base.columns], base)  # the same trials
    rounds = validate_rounds(exported)
    assert list(rounds.columns[-2:]) == ["judged_outcome", "gap_too_long"]
    analysis = analyse(rounds)
    judged = analysis.judged
    changed = exported["judged_outcome"] != exported["outcome"]
    assert judged.n_changed == int(changed.sum()) > 50
    assert judged.n_gaps == int(exported["gap_too_long"].sum())
    assert judged.table["n_changed"].sum() == judged.n_changed
    # the refit is the model of the rounds with the judged outcome as the outcome
    as_judged = exported.assign(
        success=(exported["judged_outcome"] == exported["own_objective"]).astype(int)
    )
    direct = analyse(validate_rounds(as_judged[base.columns])).contrasts
    pd.testing.assert_frame_equal(judged.contrasts, direct)
    assert (judged.contrasts["estimate"] - analysis.contrasts["estimate"]).abs().max() > 0.01
    report = build_report(analysis)
    tables = {t.stem: t for t in report.tables}
    assert [row[2] for row in tables["contrasts_judged"].cells] == ["final", "as judged"] * 2
    assert f"changed the outcome of {judged.n_changed} trials" in report.markdown
    assert report.analysis.to_json()["judged_outcomes"]["n_changed"] == judged.n_changed
    # nothing changed: counted, no refit; a web study's rounds: no such section
    unchanged = analyse(validate_rounds(base.assign(judged_outcome=base["outcome"])))
    assert unchanged.judged.n_changed == 0 and unchanged.judged.contrasts is None
    assert (
        "No outcome judged from the tracked positions was changed"
        in build_report(unchanged).markdown
    )
    assert analyse(validate_rounds(base)).judged is None


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("judged_outcome", "met", "unknown judged_outcome level(s) 'met'; expected meet, pass"),
        ("gap_too_long", 2, "column gap_too_long must hold 0..1; found 2"),
    ],
)
def test_bad_track_columns_are_named(column, value, message):
    rounds = robot_rounds(2, 4, seed=1, changed=0.5, gaps=0.5)
    rounds.loc[3, column] = value
    with pytest.raises(DataError, match=re.escape(message)):
        validate_rounds(rounds)
    rounds.loc[3, column] = None  # blank: no judgement (the final outcome counts), no gap
    validate_rounds(rounds)


def test_power_refuses_a_two_opponent_pilot_rather_than_simulate_three(capsys):
    """`analyze power` simulates the web study's three opponents: a robot pilot would be
    read as three opponents of 100 rounds (its numbers meaningless), so it is a named refusal."""
    with pytest.raises(SystemExit) as stop:
        main(["analyze", "power", "--pilot", str(FIXTURES / "robot.csv.gz"), "--sims", "2"])
    assert stop.value.code == 2
    error = capsys.readouterr().err
    assert "has the opponents neg_te, pos_te: power simulates the web study's design" in error
    assert "Traceback" not in error and error.count("\n") == 1
