"""Simulated participants through a real server process: uvicorn on a loopback port, a temp
SQLite file or a PostgreSQL database, a short protocol. The export is checked row by row against
what the bots did."""

from __future__ import annotations

import json

import pandas as pd
import pytest

import corridor
from analysis.data import load_from_db, validate_rounds, validate_surveys
from analysis.pipeline import analyse
from bots import sim_study
from bots.check import check_export, read_csv
from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer

PARTICIPANTS, ROUNDS, PRACTICE = 6, 8, 2
#: The bots move at once (time scale 0): a turn's length is what each timed-out turn waits
#: (1 % of turns, 4 % for the human policy), and a move the server takes past it is a timeout too.
TURN_SECONDS = 1.0


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def server(request, tmp_path_factory):
    protocol = sim_study.sim_protocol(ROUNDS, practice=PRACTICE, turn_seconds=TURN_SECONDS)
    url = None  # LocalServer's own SQLite file
    if request.param == "postgresql":
        url = request.getfixturevalue("postgres").new_database()
    with LocalServer(tmp_path_factory.mktemp("bots"), protocol, database_url=url) as running:
        yield running


@pytest.fixture(scope="module")
def played(server):
    sim = Simulation(
        server.base_url, server.study, PARTICIPANTS, policy_named("non_te"),
        concurrency=3, seed=7, time_scale=0.0, admin_token=server.admin_token,
    )  # fmt: skip
    records, tally = simulate(sim)
    exports = {kind: read_csv(server.export(kind)) for kind in ("rounds", "turns", "surveys")}
    return records, tally, exports


def test_every_participant_finishes_the_whole_protocol(played):
    records, tally, _ = played
    assert [r.finished for r in records] == [True] * PARTICIPANTS
    assert tally.errors == 0 and not any(r.errors for r in records)
    assert tally.rounds == PARTICIPANTS * (PRACTICE + 3 * ROUNDS)
    assert tally.turns == 5 * tally.rounds
    # every move answered says how long the server took, and that is within what the bot waited
    assert len(tally.server_latencies) == len(tally.latencies) > 0
    assert all(0 < s <= c for s, c in zip(tally.server_latencies, tally.latencies, strict=True))
    assert all(sorted(r.surveys) == [1, 2, 3] for r in records)
    assert len({r.participant_id for r in records}) == PARTICIPANTS


def test_the_export_holds_every_turn_and_round_as_the_bots_played_them(played):
    records, tally, exports = played
    check = check_export(records, exports["rounds"], exports["turns"])
    assert check.ok, check.to_json()
    assert check.turns_checked == tally.turns
    assert check.rounds_checked == PARTICIPANTS * 3 * ROUNDS == len(exports["rounds"])
    timed_out = int(exports["turns"]["timed_out"].astype(int).sum())
    assert timed_out == tally.timeouts == sum(r.timeouts for r in records)


def test_the_check_notices_a_turn_played_otherwise(played):
    records, _, exports = played
    turns = exports["turns"].copy()
    played_row = turns.index[turns["timed_out"].astype(int) == 0][0]
    action = turns.loc[played_row, "participant_action"]
    turns.loc[played_row, "participant_action"] = "left" if action != "left" else "right"
    turns = turns.drop(index=turns.index[-1])
    check = check_export(records, exports["rounds"], turns)
    assert not check.ok
    assert len(check.mismatches) == 1 and check.lost_turns == 1


def test_survey_answers_are_exported_as_given(played):
    records, _, exports = played
    surveys = exports["surveys"]
    for record in records:
        mine = surveys[surveys["participant_id"] == record.participant_id]
        for block, answers in record.surveys.items():
            rows = mine[mine["block_order"] == block]
            assert dict(zip(rows["item"], rows["response"].astype(int), strict=True)) == answers


def test_the_glmm_fits_the_export(played):
    _, _, exports = played
    analysis = analyse(validate_rounds(exports["rounds"]), validate_surveys(exports["surveys"]))
    assert analysis.results.converged
    assert analysis.results.n_groups == PARTICIPANTS
    assert len(analysis.contrasts) == 6


def test_analysis_reads_the_live_study_database_like_the_export(server, played):
    _, _, exports = played
    rounds, surveys = load_from_db(server.database_url)
    from_csv = validate_rounds(exports["rounds"])
    columns = ["participant_id", "opponent", "condition", "block_order", "round_index", "success"]
    key = ["participant_id", "block_order", "round_index"]
    pd.testing.assert_frame_equal(
        rounds[columns].sort_values(key).reset_index(drop=True),
        from_csv[columns].sort_values(key).reset_index(drop=True),
        check_dtype=False,
    )
    assert len(surveys) == len(validate_surveys(exports["surveys"]))


# The command's human policy and its processes, not the back end, are under test here: SQLite
# only (15 s).
@pytest.mark.parametrize("server", ["sqlite"], indirect=True)
def test_corridor_simulate_plays_as_a_human_over_two_processes(server, tmp_path, capsys):
    out = tmp_path / "summary.json"
    code = corridor.main(
        ["simulate", "--url", server.participant_link, "--participants", "3", "--policy",
         "human", "--time-scale", "0", "--seed", "3", "--json", str(out), "--processes", "2"]
    )  # fmt: skip
    assert code == 0
    summary = json.loads(out.read_text())
    assert summary["participants"] == summary["finished"] == 3 and summary["errors"] == 0
    assert summary["rounds"] == 3 * (PRACTICE + 3 * ROUNDS)
    assert len(summary["turn_latency_ms"]) == 3 and 0 < summary["client_cpu_share"] < 1
    assert "3 of 3 participants finished" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--url", "http://127.0.0.1:9/?study=x", "--policy", "random"], "cannot reach"),
        (["--url", "http://127.0.0.1:9/?study=x", "--policy", "sneaky"], "no policy 'sneaky'"),
        (["--url", "http://127.0.0.1:9/"], "names no study"),
        (["--url", "ftp://example"], "not an http(s) URL"),
    ],
)
def test_bad_input_is_named_in_one_line(args, message, capsys):
    with pytest.raises(SystemExit) as stop:
        corridor.main(["simulate", "--participants", "1", *args])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_the_matched_policy_asks_for_the_experimenter_token(server, capsys, monkeypatch):
    monkeypatch.delenv("CORRIDOR_ADMIN_TOKEN", raising=False)
    with pytest.raises(SystemExit) as stop:
        corridor.main(["simulate", "--url", server.participant_link, "--participants", "1"])
    assert stop.value.code == 2
    assert "experimenter token" in capsys.readouterr().err


def test_unknown_study_is_named(server, capsys):
    with pytest.raises(SystemExit):
        corridor.main(
            ["simulate", "--url", f"{server.base_url}/?study=nope", "--participants", "1",
             "--policy", "random"]
        )  # fmt: skip
    assert "no study 'nope'" in capsys.readouterr().err


@pytest.mark.slow
def test_sim_study_small_runs_both_variants_beside_the_paper(tmp_path):
    # 1-s turns: the bots move at once, and their timed-out turns (1 %) wait out the turn
    result = sim_study.run(participants=6, rounds=8, workdir=tmp_path, turn_seconds=1.0)
    assert [v.name for v in result.variants] == ["matched", "one agent"]
    for variant in result.variants:
        assert variant.check["ok"], variant.check
        assert variant.summary["finished"] == 6
        assert len(variant.contrasts) == 6
    paths = result.write(tmp_path / "out")
    page = paths[1].read_text()
    assert "tab:sim-glmm" in page and "-14.62" in page  # the paper's column beside ours
    data = json.loads(paths[0].read_text())
    assert set(data["variants"]) == {"matched", "one agent"}


@pytest.mark.parametrize("server", ["sqlite"], indirect=True)
def test_participants_of_a_type_are_inferred_as_that_type_from_the_export(server):
    """Pos-TE simulated participants over HTTP; the exports (with the simulated ones) go through
    the type inference, which names the type they played."""
    from analysis.types import blocks_from_frames, infer_types

    sim = Simulation(
        server.base_url, server.study, 2, policy_named("pos_te"),
        concurrency=2, seed=21, time_scale=0.0, admin_token=server.admin_token,
    )  # fmt: skip
    records, tally = simulate(sim)
    assert tally.finished == 2
    ids = {r.participant_id for r in records}
    turns, rounds = read_csv(server.export("turns")), read_csv(server.export("rounds"))
    mine = turns[turns["participant_id"].isin(ids)]
    result = infer_types(blocks_from_frames(mine, rounds), permutations=10, draws=10)
    assert {p["participant_id"] for p in result["participants"]} == ids
    assert [p["closest"] for p in result["participants"]] == ["pos_te", "pos_te"]
    assert all(p["rounds"] == 3 * ROUNDS for p in result["participants"])


@pytest.mark.parametrize("server", ["sqlite"], indirect=True)
def test_corridor_simulate_plays_a_p1_artefact_in_the_participants_seat(server, tmp_path, capsys):
    from agents.p1_types import DIRECTORY

    artefact = sorted(DIRECTORY.glob("neg_te_*.npz"))[0]
    code = corridor.main(
        ["simulate", "--url", server.participant_link, "--participants", "1",
         "--participant-policy", str(artefact), "--time-scale", "0"]
    )  # fmt: skip
    assert code == 0
    assert "1 of 1 participants finished" in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:
        corridor.main(
            ["simulate", "--url", server.participant_link, "--participants", "1",
             "--participant-policy", str(tmp_path / "missing.npz")]
        )  # fmt: skip
    assert stop.value.code == 2
    assert "cannot play the P1 artefact" in capsys.readouterr().err


@pytest.fixture(scope="module")
def adaptive_server(tmp_path_factory):
    """Three agent blocks and an adaptive one (warm-up 3 of 8 rounds), on SQLite."""
    protocol = sim_study.sim_protocol(ROUNDS, practice=0, turn_seconds=TURN_SECONDS)
    protocol["blocks"]["opponents"] = ["non_te", "pos_te", "neg_te", "adaptive"]
    protocol["adaptive"] = {"warmup_rounds": 3, "start": "non_te"}
    with LocalServer(tmp_path_factory.mktemp("adaptive"), protocol) as running:
        yield running


@pytest.mark.parametrize(("plays", "switches_to"), [("pos_te", "pos_te"), ("neg_te", "neg_te")])
def test_corridor_simulate_plays_an_adaptive_study(adaptive_server, capsys, plays, switches_to):
    """`corridor simulate` through an adaptive block: each participant's one switch after the
    warm-up is in switches.csv with the type they played, rounds.csv names the opponent played
    per round, and the analysis reads the block against the opponents it had (both before and
    after the switch: the type they played), with ``adaptive`` an opponent level."""
    from analysis.types import blocks_from_frames, infer_types

    server = adaptive_server
    before = set(read_csv(server.export("participants"))["participant_id"])
    code = corridor.main(
        ["simulate", "--url", server.participant_link, "--participants", "2",
         "--participant-policy", plays, "--time-scale", "0", "--admin-token", server.admin_token]
    )  # fmt: skip
    assert code == 0 and "2 of 2 participants finished" in capsys.readouterr().out
    ids = set(read_csv(server.export("participants"))["participant_id"]) - before
    switches = read_csv(server.export("switches"))
    switches = switches[switches["participant_id"].isin(ids)]
    assert len(switches) == 2 and set(switches["closest"]) == {plays}
    assert set(switches["to_opponent"]) == {switches_to} and set(switches["switched"]) == {1}
    rounds = read_csv(server.export("rounds"))
    rounds = rounds[rounds["participant_id"].isin(ids)]
    adaptive = rounds[rounds["opponent"] == "adaptive"].sort_values(
        ["participant_id", "round_index"]
    )
    assert list(adaptive["opponent_played"]) == (["non_te"] * 3 + [switches_to] * (ROUNDS - 3)) * 2
    others = rounds[rounds["opponent"] != "adaptive"]
    assert (others["opponent_played"] == others["opponent"]).all()
    assert validate_rounds(rounds)["opponent"].cat.categories[0] == "adaptive"  # R's reference

    turns = read_csv(server.export("turns"))
    result = infer_types(
        blocks_from_frames(turns[turns["participant_id"].isin(ids)], rounds), permutations=0,
        draws=5,
    )  # fmt: skip
    for person in result["participants"]:
        assert person["closest"] == plays
        assert [b["closest"] for b in person["blocks"]] == [plays] * 4
