"""Issue 32's last part through the real API: the monitor's live types (the posterior of
``corridor analyze types``, scored incrementally) and the adaptive opponent (one logged switch
after the warm-up, the opponent played from then on, both in the exports)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from agents.opponent import QTableOpponent
from agents.p1_types import p1_policy
from server.services import live_types
from tests.server.conftest import ADMIN, Player, create_study

WARMUP = 8
#: Shipped opponents (their P1 agents of each type are the hypotheses), no practice.
SHIPPED = {
    "name": "types",
    "practice": {"rounds": 0},
    "timing": {"turn_seconds": 5.0, "grace_seconds": 0.3, "outcome_seconds": 1.0},
    "completion": {"code": "DONE-123"},
}


def _study(client, **sections) -> str:
    return create_study(client, {**SHIPPED, **sections})


def _get(client, path):
    r = client.get(path, headers=ADMIN)
    assert r.status_code == 200, r.text
    return r


def _artefact(client, study, player, position) -> str:
    monitor = _get(client, f"/api/admin/studies/{study}/monitor").json()
    (me,) = [p for p in monitor["participants"] if p["participant_id"] == player.public_id]
    return next(b["artefact_sha256"] for b in me["blocks"] if b["position"] == position)


def play_as(player, client, study, clock, kind: str, rounds: int, seed: int = 0) -> None:
    """``rounds`` rounds of the current block as the shipped P1 agent of ``kind`` against the
    opponent the block plays (read from the monitor each round: an adaptive one switches)."""
    rng = np.random.default_rng(seed)
    game = player.state["game"]
    if game["status"] == "ready":
        game = player.start()
    block, done = game["block"], 0
    while done < rounds and player.state["stage"] == "play" and game["block"] == block:
        if game["status"] == "outcome":
            clock.advance(game["opens_in"])
            game = player.refresh()["game"]
            continue
        view = game["round"]
        policy = p1_policy(kind, _artefact(client, study, player, block))
        own = [p["x"] for p in view["participant_path"]]
        other = [p["x"] for p in view["opponent_path"]]
        action = policy.decide(view["objective"], own, other, rng).action
        result = player.move(action)
        done += result["round_result"] is not None
        game = player.state["game"] if player.state["stage"] == "play" else game


def _types(client, study) -> dict:
    return _get(client, f"/api/admin/studies/{study}/types").json()


def _csv(client, study, kind) -> list[dict]:
    text = _get(client, f"/api/admin/studies/{study}/export/{kind}.csv").text
    return list(csv.DictReader(io.StringIO(text)))


def _player(client, study) -> Player:
    player = Player(client, study)
    player.to_play()
    player.public_id = player.state["participant_id"]
    return player


def test_live_types_score_each_round_once_and_agree_with_analyze_types(
    client, clock, monkeypatch, tmp_path
):
    study = _study(client, blocks={"rounds": 6, "opponents": ["non_te"]})
    player = _player(client, study)
    play_as(player, client, study, clock, "pos_te", rounds=3)

    monkeypatch.setattr(live_types, "BUDGET_SECONDS", 0.0)  # no time left: all pending
    first = _types(client, study)
    assert first["pending_rounds"] == 3 and first["scored_rounds"] == 0
    (me,) = first["participants"]
    assert me["rounds"] == 0 and me["posterior"] is None and me["closest"] is None
    assert me["pending_rounds"] == me["blocks"][0]["pending_rounds"] == 3
    monkeypatch.undo()

    second = _types(client, study)
    assert (second["scored_rounds"], second["pending_rounds"]) == (3, 0)
    assert second["participants"][0]["rounds"] == 3
    assert second["participants"][0]["pending_rounds"] == 0
    again = _types(client, study)
    assert again["scored_rounds"] == 0, "a round is scored once"
    assert again["participants"] == second["participants"]

    play_as(player, client, study, clock, "pos_te", rounds=3)
    last = _types(client, study)
    assert last["scored_rounds"] == 3
    (me,) = last["participants"]
    assert me["rounds"] == 6 and me["closest"] == "pos_te"
    assert me["blocks"][0]["posterior"] == me["posterior"]

    # The same numbers as the export's inference (analysis.types) of the same turns.
    from analysis.types import infer_types, load_turns

    for kind in ("turns", "rounds"):
        (tmp_path / f"{kind}.csv").write_text(
            _get(client, f"/api/admin/studies/{study}/export/{kind}.csv").text
        )
    (expected,) = infer_types(load_turns(tmp_path / "turns.csv"), permutations=0, draws=5)[
        "participants"
    ]
    assert me["posterior"] == pytest.approx(expected["posterior"], abs=1e-4)
    assert me["moves"] == expected["moves"]


def test_the_live_types_of_an_unknown_study_are_a_404(client):
    r = client.get("/api/admin/studies/nosuchstudy/types", headers=ADMIN)
    assert r.status_code == 404, r.text


@pytest.mark.parametrize(
    ("plays", "rule", "expected"),
    [
        ("pos_te", {}, "pos_te"),  # the default rule: Pos-TE players get the Pos-TE opponent
        ("neg_te", {}, "neg_te"),
        ("non_te", {"non_te": "non_te"}, "non_te"),  # the rule keeps the opponent: no switch
    ],
)
def test_an_adaptive_block_switches_once_after_its_warmup_and_the_exports_say_so(
    client, clock, rows, plays, rule, expected
):
    # 8 warm-up rounds: enough for a Non-TE player (the softest policy) not to read as random
    study = _study(
        client,
        blocks={"rounds": WARMUP + 2, "opponents": ["adaptive"]},
        adaptive={"warmup_rounds": WARMUP, "start": "non_te", "rule": rule},
    )
    player = _player(client, study)
    start = _artefact(client, study, player, 1)
    play_as(player, client, study, clock, plays, rounds=WARMUP)
    assert rows("SELECT count(*) FROM opponent_switches") == [(1,)]
    after = _artefact(client, study, player, 1)
    play_as(player, client, study, clock, plays, rounds=2)
    assert player.state["stage"] == "survey"
    assert rows("SELECT count(*) FROM opponent_switches") == [(1,)], "at most one per block"

    (switch,) = _csv(client, study, "switches")
    switched = expected != "non_te"
    assert switch["closest"] == plays and switch["to_opponent"] == expected
    assert (switch["from_opponent"], switch["from_sha256"], switch["to_sha256"]) == (
        "non_te",
        start,
        after,
    )
    assert switch["switched"] == str(int(switched)) and (after != start) == switched
    assert (switch["round_index"], switch["warmup_rounds"]) == (str(WARMUP + 1), str(WARMUP))
    assert float(switch[f"posterior_{plays}"]) > 0.5

    rounds = _csv(client, study, "rounds")
    assert [r["opponent"] for r in rounds] == ["adaptive"] * (WARMUP + 2)
    assert [r["opponent_played"] for r in rounds] == ["non_te"] * WARMUP + [expected] * 2
    assert [r["artefact_sha256"] for r in rounds] == [start] * WARMUP + [after] * 2

    # The opponent's recorded probabilities are those of the opponent the export names.
    turns = _csv(client, study, "turns")
    for r in rounds:
        own = [t for t in turns if t["round_index"] == r["round_index"]]
        opponent = QTableOpponent(_shipped(r["artefact_sha256"]))
        mine = [int(own[0]["participant_x_before"])]
        theirs = [int(own[0]["opponent_x_before"])]
        for t in own:
            p = opponent.probabilities(r["opponent_objective"], theirs, mine)
            recorded = [float(t[f"opponent_p_{a}"]) for a in ("left", "straight", "right")]
            assert np.allclose(p, recorded, atol=1e-9)
            mine.append(int(t["participant_x_after"]))
            theirs.append(int(t["opponent_x_after"]))


def _shipped(sha256: str):
    from agents.opponent import shipped_artefacts

    return next(a.path for a in shipped_artefacts() if a.sha256 == sha256)


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"adaptive": {"warmup_rounds": 6}}, "warmup_rounds"),
        ({"adaptive": {"rule": {"pos_te": "human"}}}, "adaptive.rule.pos_te"),
        ({"adaptive": {"rule": {"someone": "pos_te"}}}, "adaptive.rule.someone"),
        (
            {"opponents": {"non_te": {"artefacts": "shipped"}}},
            "the adaptive block may play types with no artefacts",
        ),
    ],
)
def test_a_bad_adaptive_protocol_is_refused_naming_the_problem(client, change, named):
    protocol = {**SHIPPED, "blocks": {"rounds": 6, "opponents": ["non_te", "adaptive"]}, **change}
    r = client.post("/api/admin/studies", json={"protocol": protocol}, headers=ADMIN)
    assert r.status_code == 400, r.text
    assert named in r.json()["detail"]


def test_a_withdrawal_deletes_the_adaptive_blocks_decision(client, clock, rows):
    study = _study(
        client,
        blocks={"rounds": 3, "opponents": ["adaptive"]},
        adaptive={"warmup_rounds": 2},
    )
    player = _player(client, study)
    play_as(player, client, study, clock, "pos_te", rounds=2)
    assert rows("SELECT count(*) FROM opponent_switches") == [(1,)]
    r = client.request(
        "DELETE",
        f"/api/admin/studies/{study}/participants/{player.public_id}",
        json={"reason": "asked"},
        headers=ADMIN,
    )
    assert r.status_code == 200, r.text
    assert r.json()["rows_deleted"]["opponent_switches"] == 1
    assert rows("SELECT count(*) FROM opponent_switches") == [(0,)]
    assert _csv(client, study, "switches") == []


def test_a_warmup_without_a_move_keeps_the_opponent_and_logs_no_posterior(client, clock, rows):
    study = _study(
        client, blocks={"rounds": 3, "opponents": ["adaptive"]}, adaptive={"warmup_rounds": 2}
    )
    player = _player(client, study)
    start = _artefact(client, study, player, 1)
    player.start()
    for _ in range(2 * 5):  # every turn of the warm-up times out
        clock.advance(6.0)
        player.refresh()
    (switch,) = _csv(client, study, "switches")
    assert (switch["closest"], switch["posterior_random"], switch["switched"]) == ("", "", "0")
    assert (
        switch["to_sha256"] == switch["from_sha256"] == start == _artefact(client, study, player, 1)
    )


def test_a_study_without_an_adaptive_block_has_no_switches_export(client):
    study = _study(client, blocks={"rounds": 2, "opponents": ["non_te"]})
    r = client.get(f"/api/admin/studies/{study}/export/switches.csv", headers=ADMIN)
    assert r.status_code == 409 and "no adaptive block" in r.json()["detail"]
