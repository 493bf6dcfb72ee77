"""Bots in pairs (SPEC §7): a study of human blocks only, played through a real server
process by bots the lobby pairs; the export checked against them, and the crossed GLMM of
``corridor analyze glmm`` fitted on it."""

from __future__ import annotations

import json

import pytest

import corridor
from bots.check import check_export, read_csv
from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer

PARTICIPANTS, ROUNDS = 6, 8
CROSSED = "success ~ condition + block_order + (1 | participant_id) + (1 | partner_id)"


def pairs_protocol(rounds: int, turn_seconds: float = 1.0) -> dict:
    """Two human blocks (paired anew in each), no practice; the lobby waits long enough for
    a bot to come. The bots move at once: a turn's length is what a timed-out turn waits."""
    return {
        "name": "sim-pairs",
        "blocks": {"rounds": rounds, "opponents": ["human", "human"]},
        "practice": {"rounds": 0},
        "timing": {"turn_seconds": turn_seconds, "grace_seconds": 0.05, "outcome_seconds": 0.0},
        "human": {"max_wait_seconds": 60, "fallback": "non_te"},
    }


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    with LocalServer(tmp_path_factory.mktemp("pairs"), pairs_protocol(ROUNDS)) as server:
        sim = Simulation(
            server.base_url, server.study, PARTICIPANTS, policy_named("non_te"),
            concurrency=PARTICIPANTS, seed=3, time_scale=0.0, admin_token=server.admin_token,
        )  # fmt: skip
        records, tally = simulate(sim)
        exports = {kind: server.export(kind) for kind in ("rounds", "turns")}
    return records, tally, exports


def test_bots_in_pairs_finish_and_the_export_is_what_they_did(played):
    records, tally, exports = played
    assert [r.finished for r in records] == [True] * PARTICIPANTS and tally.errors == 0
    rounds, turns = read_csv(exports["rounds"]), read_csv(exports["turns"])
    check = check_export(records, rounds, turns)
    assert check.ok, check.to_json()
    assert len(rounds) == PARTICIPANTS * 2 * ROUNDS
    assert set(rounds["partner_kind"]) == {"human"}
    for _, block in rounds.groupby("block_order"):
        partners = dict(zip(block["participant_id"], block["partner_id"], strict=True))
        assert all(partners[partners[p]] == p for p in partners)  # pairs, seen from both sides
        assert len(partners) == PARTICIPANTS


def test_the_crossed_glmm_runs_on_the_export(played, tmp_path):
    _, _, exports = played
    path = tmp_path / "rounds.csv"
    path.write_text(exports["rounds"])
    out = tmp_path / "glmm.json"
    words = ["analyze", "glmm", "--rounds", str(path), "--formula", CROSSED, "--json", str(out)]
    assert corridor.main(words) == 0
    fit = json.loads(out.read_text())
    assert set(fit["fixef"]) >= {"(Intercept)", "block_order"} and "loglik" in fit
    assert json.dumps(fit).count("partner_id") >= 1


def test_the_bots_loop_runs_where_an_event_loop_already_runs():
    """Playwright's sync API (a browser test earlier in the process) or a notebook leaves a
    loop running in the thread: ``simulate`` then ran into 'asyncio.run() cannot be called
    from a running event loop' (this module's fixture failed so in a full run)."""
    from bots.driver import run_loop
    from tests.conftest import run_on_own_loop

    async def answer():
        return 42

    async def inside_a_loop():
        return run_loop(answer())

    assert run_on_own_loop(inside_a_loop()) == 42  # (the test's own thread may hold one too)
