"""Type inference from the moves (analysis/types.py): turns made where the truth is known."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from agents.opponent import shipped_artefacts
from agents.p1_types import DIRECTORY as types_dir
from agents.p1_types import p1_policy, verify
from agents.qtable import layout, load_artefact
from agents.rules import ACTIONS, OBJECTIVES, TURNS, next_column
from agents.te import softmax
from analysis import types
from analysis.data import DataError


def opponent_of(kind: str = "pos_te", seed: int = 0):
    return next(i for i in shipped_artefacts(kind) if i.seed == seed)


def play(p1_type: str, opponent, rounds: int, seed: int, pid: str = "P1", order: int = 1):
    """Rounds of a P1 of ``p1_type`` (or uniform) against a shipped opponent, as the exports
    write them (turns and rounds frames)."""
    rng = np.random.default_rng(seed)
    p2 = opponent.load()
    p1 = None if p1_type == "random" else p1_policy(p1_type, opponent.sha256)
    turns, round_rows = [], []
    for index in range(1, rounds + 1):
        objective, opp_objective = (OBJECTIVES[int(rng.integers(2))] for _ in range(2))
        mine, theirs = [int(rng.integers(5))], [int(rng.integers(5))]
        for t in range(TURNS):
            if p1 is None:
                a1 = ACTIONS[int(rng.integers(3))]
            else:
                a1 = p1.decide(objective, mine, theirs, rng).action
            d2 = p2.decide(opp_objective, theirs, mine, rng)
            turns.append(
                {
                    "participant_id": pid, "opponent": opponent.agent_type,
                    "block_order": order, "round_index": index, "turn_index": t + 1,
                    "participant_action": a1, "opponent_action": d2.action,
                    "participant_x_before": mine[-1], "opponent_x_before": theirs[-1],
                    "timed_out": 0, "opponent_p_left": d2.probabilities[0],
                    "opponent_p_straight": d2.probabilities[1],
                    "opponent_p_right": d2.probabilities[2],
                }
            )  # fmt: skip
            mine.append(next_column(mine[-1], ACTIONS.index(a1)))
            theirs.append(next_column(theirs[-1], ACTIONS.index(d2.action)))
        round_rows.append(
            {
                "participant_id": pid, "block_order": order, "round_index": index,
                "own_objective": objective, "opponent_objective": opp_objective,
                "artefact_sha256": opponent.sha256,
            }
        )  # fmt: skip
    return pd.DataFrame(turns), pd.DataFrame(round_rows)


def test_shipped_p1_type_tables_match_their_manifest():
    assert verify() == []


def test_log_likelihood_is_p1s_moves_in_p1s_state():
    """Worked out from the raw Q-table: P1's objective, the participant's columns as own
    history, the opponent's as other history, up to and including the turn's start column.
    A likelihood that swaps the seats or shifts the history gives another number."""
    opponent = opponent_of("neg_te", 1)
    turns, rounds = play("pos_te", opponent, 6, seed=3)
    blocks = types.blocks_from_frames(turns, rounds)
    policy = p1_policy("pos_te", opponent.sha256)
    q, meta = load_artefact(next(
        types_dir / e["file"] for e in json.loads((types_dir / "manifest.json").read_text())
        ["artefacts"] if e["opponent_sha256"] == opponent.sha256 and e["agent_type"] == "pos_te"
    ))  # fmt: skip
    lay = layout(meta["history"])
    differs = 0
    for r in blocks[0].rounds:
        o = OBJECTIVES.index(r.objective)
        expected = 0.0
        for t in range(TURNS):
            own = lay.history.id_of(t, r.participant_x[: t + 1])
            other = lay.history.id_of(t, r.opponent_x[: t + 1])
            p = softmax(lay.block(q, o, t)[own, other])[ACTIONS.index(r.participant_actions[t])]
            expected += math.log(0.95 * p + 0.05 / 3)
        assert types.round_log_likelihood(policy, r, 0.05) == pytest.approx(expected, abs=1e-9)
        differs += r.participant_x != r.opponent_x
    assert differs >= 4  # the seats' paths differ, so a swap would show


@pytest.mark.parametrize("truth", ["pos_te", "neg_te", "non_te", "random"])
def test_posterior_finds_the_type_that_played(truth):
    opponent = opponent_of("non_te", 2)
    turns, rounds = play(truth, opponent, 60, seed=11)
    result = types.infer_types(types.blocks_from_frames(turns, rounds), permutations=20, draws=50)
    person = result["participants"][0]
    assert person["closest"] == truth
    assert person["posterior"][truth] > 0.9
    assert person["rounds"] == 60


def test_timed_out_turns_and_practice_are_not_scored():
    opponent = opponent_of("pos_te", 0)
    turns, rounds = play("non_te", opponent, 3, seed=5)
    practice = turns.assign(block_order=0, opponent="random")
    turns.loc[[0, 7], "timed_out"] = 1
    turns.loc[[0, 7], "participant_action"] = "straight"
    blocks = types.blocks_from_frames(pd.concat([practice, turns]), rounds)
    assert [b.block_order for b in blocks] == [1]
    table = types.block_log_likelihoods(blocks[0])
    assert table["random"].tolist() == pytest.approx([4 * math.log(1 / 3), 4 * math.log(1 / 3),
                                                      5 * math.log(1 / 3)])  # fmt: skip


def test_without_rounds_export_objective_is_mixed_and_opponent_found_from_probabilities():
    opponent = opponent_of("neg_te", 2)
    turns, _ = play("neg_te", opponent, 40, seed=8)
    blocks = types.blocks_from_frames(turns, None)
    assert blocks[0].artefact_sha256 == opponent.sha256
    assert blocks[0].rounds[0].objective is None
    result = types.infer_types(blocks, permutations=0, draws=20)
    assert result["participants"][0]["closest"] == "neg_te"
    json.dumps(result, allow_nan=False)  # strict JSON without the permutation test too
    assert "Transfer entropy" not in types.report_section(result)


def test_te_from_moves_follows_the_agents_definition_and_its_permutation_test():
    rng = np.random.default_rng(0)
    n = 400
    state = rng.integers(4, size=n)
    other = rng.integers(5, size=n)
    follows = np.where(rng.random(n) < 0.9, other % 3, rng.integers(3, size=n))
    dependent = types.te_from_moves(follows, state, other, 200, rng)
    independent = types.te_from_moves(rng.integers(3, size=n), state, other, 200, rng)
    # the plug-in value is the agents' H(P−) − H(P+), averaged over the moves' states
    expected = 0.0
    for i in range(n):
        same_s = state == state[i]
        same_sx = same_s & (other == other[i])
        p_minus = np.bincount(follows[same_s], minlength=3) / same_s.sum()
        p_plus = np.bincount(follows[same_sx], minlength=3) / same_sx.sum()
        expected += types.te_check(p_plus, p_minus) / n
    assert dependent["te"] == pytest.approx(expected, abs=1e-9)
    assert dependent["p_value"] < 0.01 and dependent["te_corrected"] > 0.5
    assert independent["te"] > 0  # the plug-in bias a short block shows ...
    assert independent["p_value"] > 0.05  # ... which the permutation test does not take for TE
    assert abs(independent["te_corrected"]) < 0.03


def test_bad_turns_are_named():
    with pytest.raises(DataError, match="lacks the column"):
        types.blocks_from_frames(pd.DataFrame({"participant_id": ["a"]}))
    opponent = opponent_of()
    turns, rounds = play("random", opponent, 2, seed=1)
    with pytest.raises(DataError, match="participant_action holds 'up'"):
        types.blocks_from_frames(turns.assign(participant_action="up"), rounds)
    unknown = rounds.assign(artefact_sha256="f" * 64)
    with pytest.raises(DataError, match="not a shipped artefact"):
        types.infer_types(types.blocks_from_frames(turns, unknown), permutations=0, draws=5)


def test_corridor_analyze_types_writes_json_csv_and_figure(tmp_path, capsys):
    import corridor

    frames = [play(t, opponent_of(kind, 1), 12, seed=s, pid=f"P-{t}", order=1 + (s == 2))
              for s, (t, kind) in enumerate([("neg_te", "pos_te"), ("non_te", "pos_te"),
                                             ("neg_te", "non_te")])]  # fmt: skip
    pd.concat([f[0] for f in frames]).to_csv(tmp_path / "turns.csv", index=False)
    pd.concat([f[1] for f in frames]).to_csv(tmp_path / "rounds.csv", index=False)
    out = tmp_path / "out" / "types.json"
    code = corridor.main(["analyze", "types", "--turns", str(tmp_path / "turns.csv"),
                          "--json", str(out), "--permutations", "20"])  # fmt: skip
    assert code == 0
    result = json.loads(out.read_text())
    people = {p["participant_id"]: p for p in result["participants"]}
    assert {k: p["closest"] for k, p in people.items()} == {
        "P-neg_te": "neg_te",
        "P-non_te": "non_te",
    }  # the third is the first's second block: one participant of 24 rounds
    assert people["P-neg_te"]["rounds"] == 24 and sum(people["P-non_te"]["posterior"].values()) == (
        pytest.approx(1.0)
    )
    assert set(people["P-non_te"]["te"]) == {"opponent_to_participant", "participant_to_opponent"}
    assert result["share_closest"]["neg_te"]["count"] == 1
    table = pd.read_csv(out.with_suffix(".csv"))
    assert set(table["block_order"].astype(str)) == {"all", "1", "2"}
    with pytest.raises(SystemExit) as stop:  # the same turns twice
        pd.concat([f[0] for f in frames] * 2).to_csv(tmp_path / "turns.csv", index=False)
        corridor.main(["analyze", "types", "--turns", str(tmp_path / "turns.csv"), "--json",
                       str(out)])  # fmt: skip
    assert stop.value.code == 2 and "repeated turn" in capsys.readouterr().err
    assert out.with_suffix(".png").stat().st_size > 10_000


def test_corridor_analyze_types_names_bad_input(tmp_path, capsys):
    import corridor

    (tmp_path / "turns.csv").write_text("participant_id,round_index\na,1\n")
    for turns, message in ((tmp_path / "nope.csv", "turns file not found"),
                           (tmp_path / "turns.csv", "lacks the column")):  # fmt: skip
        with pytest.raises(SystemExit) as stop:
            corridor.main(["analyze", "types", "--turns", str(turns), "--json",
                           str(tmp_path / "o.json")])  # fmt: skip
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err


def _result(closest: list[str]) -> dict:
    names = list(types.TYPES)
    people = [
        {"participant_id": str(i), "closest": c, "posterior": {n: float(n == c) for n in names},
         "te": {"opponent_to_participant": {"te_corrected": 0.01, "p_value": 0.5}}}
        for i, c in enumerate(closest)
    ]  # fmt: skip
    return {"method": {"hypotheses": names, "lapse": 0.05}, "participants": people,
            "share_closest": types.share_closest(people, names)}  # fmt: skip


@pytest.mark.parametrize(
    ("closest", "verdict"),
    [
        (["non_te"] * 40 + ["pos_te"] * 5 + ["neg_te"] * 3, "**supported**"),
        (["non_te"] * 4 + ["pos_te"] * 3 + ["random"], "**not contradicted**"),
        (["non_te"] * 3 + ["neg_te"] * 3, "**not supported** (the most common type: Non-TE, Neg"),
        (["pos_te"] * 9 + ["non_te"], "**not supported** (the most common type: Pos-TE)"),
    ],
)
def test_report_section_judges_the_typical_human_claim_from_the_shares(closest, verdict):
    text = types.report_section(_result(closest), "types.png")
    assert f'Non-TE": {verdict}' in text
    assert f"{closest.count('non_te')} | " in text and "![Posterior" in text


def test_corridor_analyze_report_with_turns_has_the_types_section(tmp_path):
    """`analyze report --turns`: the types table (its CSV), the figure and the verdict, on the
    page and in the Markdown; without --turns, no such section."""
    import corridor

    rng = np.random.default_rng(5)
    frames = [
        play(truth, opponent_of(kind, 0), 10, seed=10 * i + j, pid=f"P{i}", order=j + 1)
        for i, truth in enumerate(["neg_te", "neg_te", "non_te", "random"])
        for j, kind in enumerate(["pos_te", "neg_te", "non_te"])
    ]
    turns = pd.concat([f[0] for f in frames])
    rounds = pd.concat([f[1] for f in frames])
    rounds["opponent"] = rounds["block_order"].map({1: "pos_te", 2: "neg_te", 3: "non_te"})
    rounds["condition"] = [
        "collaboration" if a == b else "competition"
        for a, b in zip(rounds["own_objective"], rounds["opponent_objective"], strict=True)
    ]
    rounds["success"] = rng.integers(0, 2, len(rounds))
    turns.to_csv(tmp_path / "turns.csv", index=False)
    rounds.to_csv(tmp_path / "rounds.csv", index=False)
    base = ["analyze", "report", "--rounds", str(tmp_path / "rounds.csv")]
    assert corridor.main([*base, "--turns", str(tmp_path / "turns.csv"),
                          "--out", str(tmp_path / "with")]) == 0  # fmt: skip
    markdown = (tmp_path / "with" / "report.md").read_text()
    assert "## Which agent does each participant play like?" in markdown
    assert 'The paper\'s "typical human ≈ Non-TE": not supported' in markdown
    table = pd.read_csv(tmp_path / "with" / "types.csv").set_index("type")
    assert table.loc["Neg-TE", "closest_for"] == 2 and table["closest_for"].sum() == 4
    assert (tmp_path / "with" / "fig_types.png").stat().st_size > 10_000
    assert (
        "Participants by the agent type they play like"
        in (tmp_path / "with" / "report.html").read_text()
    )
    assert f"--turns {tmp_path / 'turns.csv'}" in markdown  # the command that remakes it
    assert corridor.main([*base, "--out", str(tmp_path / "without")]) == 0
    assert "play like" not in (tmp_path / "without" / "report.md").read_text()
