"""The real `corridor` entry point on tiny budgets, and its errors for bad input."""

import json
import math
import subprocess
import sys

import pytest

from agents.metrics import METRICS
from agents.qtable import load_artefact


def corridor(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())", *args],
        capture_output=True, text=True, cwd=cwd,
    )  # fmt: skip


def test_train_writes_agents_and_a_summary(tmp_path):
    out = tmp_path / "run"
    result = corridor("train", "--p1", "non_te", "--p2", "pos_te", "--episodes", "400",
                      "--seeds", "2", "--out", str(out), "--eval-episodes", "300")  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pair"] == "non_te-pos_te"
    assert summary["config"]["te_marginal"] == "reachable"  # SPEC's P− unless asked
    assert [row["seed"] for row in summary["seeds"]] == [0, 1]
    for stats in (summary["mean"], summary["std"]):
        assert set(METRICS) <= set(stats)
    assert sorted(p.name for p in out.glob("*.npz")) == [
        "seed0_p1_non_te.npz", "seed0_p2_pos_te.npz", "seed1_p1_non_te.npz", "seed1_p2_pos_te.npz",
    ]  # fmt: skip


def test_train_against_a_baseline_writes_only_the_learner_and_null_te(tmp_path):
    result = corridor("train", "--p1", "pos_te", "--p2", "pure_sf", "--episodes", "200",
                      "--seeds", "1", "--out", str(tmp_path), "--phi1", "4",
                      "--te-marginal", "flat")  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["p1"]["phi"] == 4.0
    assert summary["mean"]["te_p2"] is None and summary["mean"]["te_p1"] is not None
    assert [p.name for p in tmp_path.glob("*.npz")] == ["seed0_p1_pos_te.npz"]
    # the flat reading reached the kernel: P− uniform, TE = log2 3 − H(P+); and it is recorded
    mean = summary["mean"]
    assert mean["h_minus_p1"] == pytest.approx(math.log2(3), abs=1e-6)
    assert mean["te_p1"] == pytest.approx(math.log2(3) - mean["h_plus_p1"], abs=1e-6)
    assert summary["config"]["te_marginal"] == "flat"
    assert load_artefact(tmp_path / "seed0_p1_pos_te.npz")[1]["te_marginal"] == "flat"


def test_train_with_the_literal_marginal_records_it_and_holds_h_minus_at_log2_3(tmp_path):
    """3000 episodes, so Q is sharp enough that SPEC's reachable P− would lie about 0.01 and
    0.05 bits below log2 3 (after 300 it is within 1e-4: the check could not tell them apart)."""
    result = corridor("train", "--p1", "neg_te", "--p2", "pos_te", "--episodes", "3000",
                      "--seeds", "1", "--out", str(tmp_path), "--te-marginal", "all")  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["config"]["te_marginal"] == "all"
    for seat in ("p1", "p2"):
        assert summary["mean"][f"h_minus_{seat}"] == pytest.approx(math.log2(3), abs=1e-4)
    assert load_artefact(tmp_path / "seed0_p2_pos_te.npz")[1]["te_marginal"] == "all"


def test_train_against_a_baseline_predicting_through_the_walls_records_it_and_plays_it(tmp_path):
    """The same seed against Pure-SF, clamped and literal: the reading reaches the kernel (the
    rounds differ) and the summary records it."""
    means = {}
    for predict in ("clamped", "literal"):
        out = tmp_path / predict
        result = corridor("train", "--p1", "non_te", "--p2", "pure_sf", "--episodes", "300",
                          "--eval-episodes", "400", "--seeds", "1", "--out", str(out),
                          "--sf-predict", predict)  # fmt: skip
        assert result.returncode == 0, result.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["config"]["sf_walls"] is (predict == "clamped")
        means[predict] = summary["mean"]
    assert means["clamped"] != means["literal"]


def test_reproduce_table1_writes_json_and_markdown(tmp_path):
    result = corridor("reproduce", "table1", "--seeds", "2", "--episodes", "300",
                      "--out", str(tmp_path))  # fmt: skip
    assert result.returncode == 0, result.stderr
    written = json.loads((tmp_path / "table1.json").read_text())
    # The flat form other tools read: {"rows": [{"pair", "srcp_p1", "srcp_p1_std", ...}]}
    assert [row["pair"] for row in written["rows"]] == [
        "non_te-non_te", "non_te-pos_te", "non_te-neg_te",
        "pos_te-pos_te", "pos_te-neg_te", "neg_te-neg_te",
    ]  # fmt: skip
    for row in written["rows"]:
        for column in ("srcp_p1", "srcp_p2", "srcl"):
            assert 0 <= row[column] <= 100 and row[column + "_std"] >= 0
    (table,) = written["tables"]
    assert table["label"] == "tab:cc"
    assert [row["pair"] for row in table["rows"]] == [
        "random-random", "non_te-non_te", "non_te-pos_te", "non_te-neg_te",
        "pos_te-pos_te", "pos_te-neg_te", "neg_te-neg_te",
    ]  # fmt: skip
    for row in table["rows"]:
        assert {"srcp_p1", "srcp_p2", "srcl"} <= set(row["mean"]) & set(row["std"])
    markdown = (tmp_path / "table1.md").read_text()
    assert "63.50" in markdown  # the paper's Non-TE vs Non-TE SRCL beside ours


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--p1", "super_te", "--p2", "non_te", "--out", "x"], "invalid choice"),
        (["train", "--p1", "non_te", "--p2", "non_te", "--out", "x", "--episodes", "0"],
         "must be a positive"),
        (["train", "--p1", "non_te", "--p2", "non_te", "--out", "x", "--history", "9"],
         "invalid choice"),
        (["train", "--p1", "non_te", "--p2", "non_te"], "--out"),
        (["reproduce", "table9", "--out", "x"], "invalid choice"),
        (["opponents", "verify", "--dir", "/nonexistent"], "no manifest.json"),
        (["train", "--p1", "non_te", "--p2", "non_te", "--out", "x", "--te-marginal", "mean"],
         "invalid choice"),
        (["reproduce", "sim-study", "--out", "x", "--te-marginal", "flat"], "does not apply"),
        (["reproduce", "table1", "--out", "x", "--te-marginal", "all", "flat"],
         "only in `reproduce all`"),
        (["train", "--p1", "non_te", "--p2", "pos_te", "--out", "x", "--sf-predict", "literal"],
         "applies to a social-force seat"),
        (["train", "--p1", "non_te", "--p2", "pk_sf", "--out", "x", "--sf-predict", "walls"],
         "invalid choice"),
    ],
)  # fmt: skip
def test_bad_input_is_a_one_line_error(args, message):
    result = corridor(*args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr
