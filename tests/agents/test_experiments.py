"""The reproduced experiments on a tiny budget: shapes, invariants, chance levels, outputs.

The numbers themselves are checked against the paper by `corridor reproduce all` (docs/); here
we check what must hold whatever the budget.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.experiments import EXPERIMENTS, baselines, entropy_heatmap, sweeps
from agents.experiments.baselines import catch_needed, passing_floor, success_when, transposed
from agents.experiments.common import (
    SELFPLAY_PAIRS,
    SRCL,
    SRCP,
    PairRow,
    Table,
    random_row,
    seats_of,
    selfplay,
)
from agents.experiments.paper import paper_values
from agents.experiments.suite import index_markdown, run_all
from agents.qtable import layout
from agents.rules import MEET, PASS
from agents.selfplay import Logs, TrainConfig, evaluate
from tests.agents import reference

TINY = TrainConfig(episodes=400, eval_episodes=300)
SEEDS = 2
PAPER_TABLES = (
    "tab:cc", "tab:cc_baseline", "tab:additional", "tab:mixed_result",
    "tab:entropy_albation_cc", "tab:entropy_ablation",
)  # fmt: skip


@pytest.fixture(scope="module")
def results():
    return {name: run(seeds=SEEDS, config=TINY) for name, run in EXPERIMENTS.items()}


# --- the paper's numbers, as transcribed -------------------------------------------------------


@pytest.mark.parametrize("label", PAPER_TABLES)
def test_transcribed_srcp_of_a_pair_sums_to_100(label):
    """A typo in paper_values.json shows: the paper's SRCP P1 + P2 is 100 in every row it prints.

    This checks our transcription, not the agents (our SRCP P2 is 100 − P1 by construction)."""
    for pair, row in paper_values(label)["rows"].items():
        if "srcp_p1" in row:
            assert row["srcp_p1"] + row["srcp_p2"] == pytest.approx(100, abs=0.011), pair
            assert row.get("srcp_p1_std") == row.get("srcp_p2_std"), pair


@pytest.mark.parametrize("label", ["tab:additional", "tab:mixed_result", "tab:entropy_ablation"])
def test_transcribed_cps_follows_from_transcribed_srp_and_srm(label):
    """CPS (eq. CPS) recomputed from the transcribed SRP/SRM matches its printed 2 decimals."""
    for pair, row in paper_values(label)["rows"].items():
        cps = sum(0.5 * (0.2 * row[f"srp_{s}"] + 0.8 * row[f"srm_{s}"]) / 100 for s in ("p1", "p2"))
        assert cps == pytest.approx(row["cps"], abs=0.0051), pair


# --- chance level --------------------------------------------------------------------------------


def test_random_play_sits_at_the_chance_levels_of_the_paper():
    row = random_row(seeds=2, config=TrainConfig(eval_episodes=40_000))
    assert row.mean["cps"] == pytest.approx(0.32, abs=0.005)
    assert row.mean["srcl"] == pytest.approx(50, abs=1)
    assert row.mean["srcp_p1"] == pytest.approx(50, abs=1)
    for seat in ("p1", "p2"):
        assert row.mean[f"srm_{seat}"] == pytest.approx(20, abs=1)
        assert row.mean[f"srp_{seat}"] == pytest.approx(80, abs=1)
        assert np.isnan(row.mean[f"te_{seat}"])  # random players have no policy to measure


# --- each experiment -----------------------------------------------------------------------------

TABLE_ROWS = {
    "table1": ["random-random", "non_te-non_te", "non_te-pos_te", "non_te-neg_te",
               "pos_te-pos_te", "pos_te-neg_te", "neg_te-neg_te"],
    "baselines": [f"{a}-{b}" for a in ("non_te", "pos_te", "neg_te")
                  for b in ("pure_sf", "ipk_sf", "pk_sf")],
    "additional": ["random-random", "non_te-non_te", "non_te-pos_te", "non_te-neg_te",
                   "pos_te-pos_te", "pos_te-neg_te", "neg_te-neg_te"],
    "mixed": ["random-random", "mixed_te-non_te", "mixed_te-pos_te", "mixed_te-neg_te"],
    "entropy-ablation": ["random-random", "non_te-non_te", "non_te-pos_h", "non_te-neg_h",
                         "pos_h-pos_h", "pos_h-neg_h", "neg_h-neg_h"],
}  # fmt: skip


@pytest.mark.parametrize("name", TABLE_ROWS)
def test_table_experiments_have_every_pair_and_seed(results, name):
    result = results[name]
    assert result.tables
    for table in result.tables:
        assert [row.pair for row in table.rows] == TABLE_ROWS[name]
        paper_rows = paper_values(table.label)["rows"]
        for row in table.rows:
            assert len(row.per_seed) == SEEDS
            assert row.pair in paper_rows  # every row we print has the paper's beside it
            for seed in row.per_seed:  # rates in %, once (a units slip gives 0.x or 10⁴)
                assert all(0 <= seed[k] <= 100 for k in seed if k.startswith("sr"))
                assert any(seed[k] > 1 for k in seed if k.startswith("sr"))
        cells = table.comparisons()
        assert cells and all(c["delta"] == pytest.approx(c["ours"] - c["paper"]) for c in cells)


def test_baselines_measure_te_of_the_trained_agent_only(results):
    for row in (row for table in results["baselines"].tables for row in table.rows):
        assert not np.isnan(row.mean["te_p1"])
        assert np.isnan(row.mean["te_p2"])  # a social-force player has no Q-table
        assert row.agents[1] in ("Pure-SF", "IPK-SF", "PK-SF")


def test_entropy_ablation_calls_the_non_te_agent_non_h(results):
    rows = results["entropy-ablation"].tables[0].rows
    assert rows[1].label == "Non-H vs. Non-H" and rows[2].label == "Non-H vs. Pos-H"


@pytest.mark.parametrize(
    ("name", "xs"), [("sweep-phi", sweeps.PHIS), ("sweep-history", (1, 2, 3, 4, 5))]
)
def test_sweeps_cover_the_papers_range(results, name, xs):
    points = results[name].data["points"]
    assert [p["x"] for p in points] == list(xs)
    assert xs[0] == (2 if name == "sweep-phi" else 1) and xs[-1] == (
        20 if name == "sweep-phi" else 5
    )
    assert len(results[name].claims) == 2


def test_history_trends_count_n_4_and_n_5_once(results):
    """n = 4 already sees whole paths, so n = 5 is the same agent: fitting both counts it twice."""
    points = results["sweep-history"].data["points"]
    assert points[3]["mean"] == points[4]["mean"]
    assert sweeps.DISTINCT_HISTORIES == (1, 2, 3, 4)
    for claim in results["sweep-history"].claims:
        assert f"{4 * SEEDS} runs)" in claim.evidence


def test_learning_curves_bin_the_training_episodes(results):
    data = results["learning-curves"].data
    assert len(data["episodes"]) == 30
    assert data["episodes"][0] == pytest.approx(TINY.episodes / 60)
    for curve in data["curves"].values():
        for series in curve.values():
            assert len(series["mean"]) == 30
            assert all(0 <= v <= 100 for v in series["mean"])


# --- the machinery -------------------------------------------------------------------------------


def test_pairs_shared_between_experiments_are_trained_once():
    pair = [seats_of("non_te", "pos_te")]
    first = selfplay(pair, SEEDS, TINY, "once")
    again = selfplay(pair, SEEDS, TINY, "again")
    assert all(a is b for a, b in zip(first[0], again[0], strict=True))


def _row_with(srcl: float) -> PairRow:
    return PairRow("non_te-non_te", "Non-TE vs. Non-TE", ("Non-TE", "Non-TE"),
                   [{"srcl": srcl}, {"srcl": srcl}])  # fmt: skip


def test_a_cell_is_within_reach_only_inside_the_papers_spread():
    paper = paper_values("tab:cc")["rows"]["non_te-non_te"]  # SRCL 63.50 ± 10.76
    near = Table("tab:cc", "t", (SRCL,), [_row_with(paper["srcl"] + 10)]).comparisons()
    far = Table("tab:cc", "t", (SRCL,), [_row_with(paper["srcl"] + 11)]).comparisons()
    assert near[0]["within"] and not far[0]["within"]
    assert "✗" in Table("tab:cc", "t", (SRCL,), [_row_with(0.0)]).to_markdown()


def test_only_independent_cells_get_a_verdict():
    """SRCP P2 is 100 − SRCP P1 and the random row is chance: shown, but neither is counted."""
    rows = [PairRow(pair, pair, ("a", "b"), [{"srcp_p1": 50.0, "srcp_p2": 50.0, "srcl": 40.0}])
            for pair in ("random-random", "non_te-non_te")]  # fmt: skip
    table = Table("tab:cc", "t", (SRCP, SRCL), rows)
    assert [(c["pair"], c["metric"]) for c in table.comparisons()] == [
        ("non_te-non_te", "srcp_p1"), ("non_te-non_te", "srcl"),
    ]  # fmt: skip
    markdown = table.to_markdown()
    # SRCP P1 50 vs. 48.31 ± 7.42 within, SRCL 40 vs. 63.50 ± 10.76 not
    assert "1 of 2 independent cells" in markdown
    cells = "".join(line for line in markdown.splitlines() if line.startswith("| "))
    assert (cells.count("✓"), cells.count("✗")) == (1, 1)
    assert "largest |Δ| 23.50 (non_te-non_te, srcl; the paper's std there: 10.76)" in markdown


def test_a_sweep_claim_fails_on_a_flat_or_reversed_trend():
    def rows(values):
        return [
            PairRow("p", "p", ("a", "b"), [{"srcl": v + d} for d in (-0.1, 0.1)]) for v in values
        ]

    rising = rows([50, 60, 70, 80])
    assert sweeps._trend("c", (1, 2, 3, 4), rising, "SRCL", lambda m: m["srcl"], +1).holds
    assert not sweeps._trend("c", (1, 2, 3, 4), rising, "SRCL", lambda m: m["srcl"], -1).holds
    flat = rows([50, 50, 50, 50])
    assert not sweeps._trend("c", (1, 2, 3, 4), flat, "SRCL", lambda m: m["srcl"], +1).holds


def test_reproduce_all_writes_every_output_and_its_wall_time(tmp_path):
    """Two readings: the first into the folder, the other into a subfolder named after it;
    every index counts both side by side."""
    configs = [TrainConfig(episodes=60, eval_episodes=60, te_marginal=m) for m in ("flat", "all")]
    first, second = run_all(SEEDS, configs, tmp_path)
    assert first["readings"]["all"]["index"] == "all/all.md"
    assert second["readings"]["flat"]["index"] == "../all.md"
    for folder, summary in ((tmp_path, first), (tmp_path / "all", second)):
        assert json.loads((folder / "all.json").read_text()) == summary
        assert list(summary["experiments"]) == list(EXPERIMENTS)
        assert summary["wall_seconds"] > 0
        for name in EXPERIMENTS:
            data = json.loads((folder / f"{name}.json").read_text())
            assert data["experiment"] == name
            assert data["config"]["te_marginal"] == summary["config"]["te_marginal"]
            assert (folder / f"{name}.md").read_text().startswith("# ")
            for plot in data["plots"]:
                assert (folder / plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        plotted = {
            p
            for name in EXPERIMENTS
            for p in json.loads((folder / f"{name}.json").read_text())["plots"]
        }
        assert plotted == {
            "sweep-phi.png",
            "sweep-history.png",
            "entropy-heatmap.png",
            "learning-curves.png",
        }
        index = (folder / "all.md").read_text()
        assert "reproduce all" in index
        assert "[`flat`](" in index and "[`all`](" in index
        e = second["experiments"]["additional"]
        row = next(line for line in index.splitlines() if line.startswith(f"| {e['title']} |"))
        assert row.endswith(f"| {e['cells_within']} / {e['cells']} |")  # the all column
        baselines_entry = summary["experiments"]["baselines"]
        assert set(baselines_entry["variants"]) == {baselines.TRANSPOSED, baselines.THROUGH_WALLS}
        assert baselines_entry["cells"] == 18  # the table as printed only
    del first["readings"]
    assert "side by side" not in index_markdown(first)  # one reading: no such table


# --- the baselines' floor and readings -----------------------------------------------------------


def _logs(rounds: list[tuple[int, int, bool]]) -> Logs:
    """Evaluation logs of rounds given as (P1's objective, P2's objective, met)."""
    n = len(rounds)
    objective = np.array([r[:2] for r in rounds], np.int8)
    met = np.array([r[2] for r in rounds], np.int8)
    return Logs(objective, met, *(np.zeros((n, 2), np.float32) for _ in range(3)))


def test_the_passing_floor_counts_passes_over_every_collaboration_round():
    """Of 5 collaboration rounds, 3 are both-pass and P1 passes in 2 (it meets in the third):
    the floor is 2 / 5 = 40 %, whatever happens when both meet or in competition."""
    logs = _logs([
        (PASS, PASS, False), (PASS, PASS, False), (PASS, PASS, True),  # 2 of 3 passed
        (MEET, MEET, True), (MEET, MEET, False),  # not counted in the floor
        (MEET, PASS, True), (PASS, MEET, True), (MEET, PASS, False),  # competition
    ])  # fmt: skip
    assert passing_floor(logs) == pytest.approx(40.0)
    assert success_when(logs, PASS, PASS) == pytest.approx(200 / 3)
    assert success_when(logs, MEET, PASS) == pytest.approx(50.0)  # caught 1 of 2
    assert catch_needed(73.29) == pytest.approx(46.58)  # escaping always covers half


def _random_p1_passes_pure_sf_exactly() -> float:
    """P(pass) of a random P1 against a Pure-SF P2 when both want to pass, by enumerating every
    start and move (reference.social_force: the rules written out apart from agents/)."""
    dist = {(x1, x2): 1 / 25 for x1 in range(5) for x2 in range(5)}
    for _turn in range(5):
        after = {}
        for (x1, x2), p in dist.items():
            ties = {reference.social_force(x2, x1, PASS, u) for u in np.linspace(0, 1, 12, False)}
            for a1 in range(3):
                for a2 in ties:
                    key = (reference.column_after(x1, a1), reference.column_after(x2, a2))
                    after[key] = after.get(key, 0.0) + p / 3 / len(ties)
        dist = after
    return sum(p for (x1, x2), p in dist.items() if x1 != x2)


def test_a_random_p1_keeps_a_floor_above_the_papers_non_te_srcl():
    """The kernel's random P1 against Pure-SF passes as often as the enumeration says, so its
    SRCL floor is half that, and the paper's Non-TE vs. Pure-SF SRCL (43.09) lies below it."""
    exact = _random_p1_passes_pure_sf_exactly()
    [logs] = evaluate([seats_of("random", "pure_sf")], np.zeros((1, 2, layout(5).q_size)), [0],
                      40_000)  # fmt: skip
    both_pass = int(((logs.objective[:, 0] == PASS) & (logs.objective[:, 1] == PASS)).sum())
    se = 100 * np.sqrt(exact * (1 - exact) / both_pass)
    assert success_when(logs, PASS, PASS) == pytest.approx(100 * exact, abs=4 * se)
    assert passing_floor(logs) == pytest.approx(50 * exact, abs=4 * se)
    assert 50 * exact > paper_values("tab:cc_baseline")["rows"]["non_te-pure_sf"]["srcl"] + 3


def test_rms_z_is_the_root_mean_square_of_gaps_in_paper_stds():
    paper = paper_values("tab:cc")["rows"]["non_te-non_te"]  # SRCL 63.50 ± 10.76
    rows = [_row_with(paper["srcl"] + 2 * 10.76)]
    assert baselines.rms_z(Table("tab:cc", "t", (SRCL,), rows)) == pytest.approx(2.0)


def test_the_transposed_reading_swaps_only_the_non_te_block():
    paper = paper_values("tab:cc_baseline")["rows"]
    swapped = transposed(paper)
    for pair, row in paper.items():
        if pair.startswith("non_te-"):
            assert (swapped[pair]["srcp_p1"], swapped[pair]["srcl"]) == (
                row["srcl"],
                row["srcp_p1"],
            )
            assert swapped[pair]["srcl_std"] == row["srcp_p1_std"]
            assert swapped[pair]["srcp_p2"] == pytest.approx(100 - row["srcl"])
        else:
            assert swapped[pair] == row


def test_baselines_page_counts_the_table_as_printed_and_shows_both_other_readings(results):
    main, *variants = results["baselines"].tables
    assert main.variant is None
    assert [v.variant for v in variants] == [baselines.TRANSPOSED, baselines.THROUGH_WALLS]
    floors = results["baselines"].data["floors"]
    assert set(floors) == {*TABLE_ROWS["baselines"], "random-pure_sf", "random-ipk_sf",
                           "random-pk_sf"}  # fmt: skip
    assert "The floor under SRCL" in results["baselines"].to_markdown()


# --- the entropy heat map's two readings ----------------------------------------------------------


def test_the_papers_own_numbers_hold_its_h_plus_claims_on_like_pairs_only():
    """From its TE column (H(P+) = log2 3 − TE): Neg-TE vs. Neg-TE 1.12 > Non-TE vs. Non-TE
    1.03, but over every seat a type holds Neg-TE 0.99 < Non-TE 1.01."""
    rows = [PairRow(f"{a}-{b}", "", ("", ""), [{"h_plus_p1": 0.0, "h_plus_p2": 0.0}])
            for a, b in SELFPLAY_PAIRS]  # fmt: skip
    readings = entropy_heatmap.h_plus_readings(rows)
    like, every = readings["like pairs"], readings["every seat"]
    assert like["neg_te"]["paper"] == pytest.approx(1.12, abs=0.001)
    assert like["non_te"]["paper"] == pytest.approx(1.03, abs=0.001)
    assert every["neg_te"]["paper"] == pytest.approx(0.9925, abs=0.001)
    assert every["non_te"]["paper"] == pytest.approx(1.01, abs=0.001)
    assert like["pos_te"]["paper"] < like["non_te"]["paper"]
    assert like["neg_te"]["seats"] == ["neg_te-neg_te P1", "neg_te-neg_te P2"]
    assert len(every["neg_te"]["seats"]) == 4


def test_h_plus_readings_average_the_right_seats_per_seed():
    values = {"non_te-non_te": (1.0, 3.0), "non_te-neg_te": (5.0, 7.0), "neg_te-neg_te": (2.0, 4.0)}
    rows = [PairRow(f"{a}-{b}", "", ("", ""), [
        {"h_plus_p1": s * values.get(f"{a}-{b}", (0.0, 0.0))[0],
         "h_plus_p2": s * values.get(f"{a}-{b}", (0.0, 0.0))[1]} for s in (1, 2)])
        for a, b in SELFPLAY_PAIRS]  # fmt: skip
    readings = entropy_heatmap.h_plus_readings(rows)
    assert readings["like pairs"]["neg_te"]["per_seed"] == [3.0, 6.0]
    assert readings["like pairs"]["neg_te"]["ours"] == pytest.approx(4.5)
    # Non-TE holds non_te-non_te P1, P2 (1, 3), non_te-neg_te P1 (5), non_te-pos_te P1 (0)
    assert readings["every seat"]["non_te"]["per_seed"] == [2.25, 4.5]


def test_h_plus_claims_are_judged_on_like_pairs_not_on_every_seat():
    """Neg-TE vs. Neg-TE above Non-TE vs. Non-TE on average (in 1 of 2 seeds) holds the claim
    "resisting influence increases this entropy", though Neg-TE's mean over every seat it holds
    is far below Non-TE's; lowering the like pair below Non-TE's fails it."""

    def rows_with(neg_like: tuple[float, float]):
        values = {"non_te-non_te": ((1.0, 1.0), (1.0, 1.0)), "non_te-neg_te": ((1.5, 0.2),) * 2,
                  "non_te-pos_te": ((1.5, 0.1),) * 2, "pos_te-pos_te": ((0.1, 0.1),) * 2,
                  "pos_te-neg_te": ((0.3, 0.2),) * 2,
                  "neg_te-neg_te": tuple((v, v) for v in neg_like)}  # fmt: skip
        return [PairRow(f"{a}-{b}", "", ("", ""), [{"h_plus_p1": s[0], "h_plus_p2": s[1]}
                                                   for s in values[f"{a}-{b}"]])
                for a, b in SELFPLAY_PAIRS]  # fmt: skip

    readings = entropy_heatmap.h_plus_readings(rows_with((1.3, 0.95)))
    assert readings["every seat"]["neg_te"]["ours"] < readings["every seat"]["non_te"]["ours"]
    claim = entropy_heatmap.h_plus_claim("resists", readings, "neg_te", +1)
    assert claim.holds
    assert "higher in 1/2 seeds" in claim.evidence
    assert entropy_heatmap.h_plus_claim("promotes", readings, "pos_te", -1).holds
    assert not entropy_heatmap.h_plus_claim("promotes", readings, "neg_te", -1).holds
    lowered = entropy_heatmap.h_plus_readings(rows_with((0.9, 0.95)))
    assert not entropy_heatmap.h_plus_claim("resists", lowered, "neg_te", +1).holds
