"""The parallel-style environment: seeding, per-player results, random play."""

import numpy as np
import pytest

from agents.env import PLAYERS, CorridorEnv
from agents.rules import ACTIONS


def _play_random(env: CorridorEnv, seed: int, rounds: int):
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    trace = []
    for _ in range(rounds):
        obs, _ = env.reset()
        while env.agents:
            actions = {p: ACTIONS[int(rng.integers(3))] for p in PLAYERS}
            obs, _rewards, _terminations, _truncations, infos = env.step(actions)
        trace.append((obs["p1"]["own_path"], obs["p2"]["own_path"], infos["p1"]["outcome"]))
    return trace


def test_same_seed_same_trajectory_and_different_seed_differs():
    assert _play_random(CorridorEnv(), 7, 50) == _play_random(CorridorEnv(), 7, 50)
    assert _play_random(CorridorEnv(), 7, 50) != _play_random(CorridorEnv(), 8, 50)


def test_a_round_ends_after_five_turns_with_rewards_per_objective():
    env = CorridorEnv()
    obs, _ = env.reset(
        options={"objectives": {"p1": "meet", "p2": "pass"}, "start_columns": {"p1": 2, "p2": 2}}
    )
    assert obs["p1"] == {"turn": 0, "objective": "meet", "own_path": (2,), "other_path": (2,)}
    for turn in range(5):
        obs, rewards, terminations, truncations, infos = env.step({"p1": 1, "p2": "straight"})
        assert terminations["p1"] is (turn == 4)
        assert not any(truncations.values())
    assert infos["p1"] == {"outcome": "meet", "success": True, "condition": "competition"}
    assert rewards == {"p1": 10.0, "p2": -10.0}
    assert obs["p2"]["own_path"] == (2,) * 6
    assert env.agents == ()
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"p1": 1, "p2": 1})


def test_step_needs_an_action_from_each_player():
    env = CorridorEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="one action per player"):
        env.step({"p1": "left"})


def test_random_play_meets_one_round_in_five():
    trace = _play_random(CorridorEnv(), 0, 20_000)
    meet_rate = np.mean([outcome == "meet" for *_, outcome in trace])
    # Binomial SE at n = 20000 is 0.0028: 4 SE either side.
    assert meet_rate == pytest.approx(0.2, abs=0.012)
