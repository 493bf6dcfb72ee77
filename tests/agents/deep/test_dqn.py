"""The double DQN on toy gymnasium tasks that run in seconds, and its replay buffer."""

import gymnasium as gym
import jax
import numpy as np
import pytest

from agents.deep.dqn import DQNConfig, ReplayBuffer, train
from agents.deep.observation import ObservationSplit

SMALL = {"hidden": (32,), "buffer_size": 3000, "learning_starts": 100, "exploration_fraction": 0.5}


class Fork(gym.Env):
    """Step 1: go to A (action 0) or B (1). Step 2: at A, +1 for the action matching the
    other's signal s = ±1; at B, +1 whatever the action. Observation (start, at A, at B, s).

    Both branches pay the same, so only the TE reward tells them apart: the policy at A reads
    s (r_TE > 0 there), the one at B does not (r_TE ≈ 0). d > 0 should send the agent to A,
    d < 0 to B.
    """

    observation_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.at = None
        return np.array([1, 0, 0, 0], np.float32), {}

    def step(self, action):
        if self.at is None:
            self.at = "AB"[action]
            self.s = self.np_random.choice([-1.0, 1.0])
            return (
                np.array([0, self.at == "A", self.at == "B", self.s], np.float32),
                0.0,
                False,
                False,
                {},
            )
        reward = 1.0 if self.at == "B" or action == (self.s > 0) else 0.0
        return np.zeros(4, np.float32), reward, True, False, {}


SPLIT = ObservationSplit(4, (3,))


def observation(at, s):
    return np.array([0, at == "A", at == "B", s], np.float32)


@pytest.mark.parametrize(("d", "branch"), [(4.0, 0), (-4.0, 1)])
def test_the_sign_of_d_picks_the_branch_where_the_others_matter(d, branch):
    agent = train(Fork(), SPLIT, DQNConfig(steps=2500, te_coefficient=d, **SMALL), seed=0)
    rng = np.random.default_rng(0)
    action, _ = agent.decide(np.array([1, 0, 0, 0], np.float32), rng)
    assert action == branch
    # At A the learnt policy follows s (so its TE is positive); at B it ignores s.
    assert [agent.decide(observation("A", s), rng)[0] for s in (-1.0, 1.0)] == [0, 1]
    te_a = np.mean([agent.decide(observation("A", s), rng)[1] for s in (-1.0, 1.0)])
    te_b = np.mean([agent.decide(observation("B", s), rng)[1] for s in (-1.0, 1.0)])
    assert te_a > 0.05 > abs(te_b)
    assert agent.training["episodes"] == 2500 // 2


def test_same_seed_same_network_and_another_seed_another():
    config = DQNConfig(steps=300, te_coefficient=1.0, **SMALL)
    a, b, c = (train(Fork(), SPLIT, config, seed) for seed in (3, 3, 4))
    leaves = [jax.tree_util.tree_leaves(x.params) for x in (a, b, c)]
    assert all(np.array_equal(x, y) for x, y in zip(leaves[0], leaves[1], strict=True))
    assert not np.array_equal(leaves[0][0], leaves[2][0])


def test_a_split_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="split is of 5 entries"):
        train(Fork(), ObservationSplit(5, (4,)), DQNConfig(steps=10), seed=0)


def test_recent_source_reads_the_latest_observations_across_the_ring():
    buffer = ReplayBuffer(5, 1)
    for i in range(7):
        buffer.add([i], 0, 0.0, [i], 0.0)
    np.testing.assert_array_equal(
        buffer.seen("recent", 3, np.random.default_rng(0))[:, 0], [6, 5, 4]
    )
    uniform = buffer.seen("replay", 200, np.random.default_rng(0))[:, 0]
    assert set(uniform) == {2, 3, 4, 5, 6}  # what the ring still holds, each of it


def test_config_refuses_an_unknown_sample_source():
    with pytest.raises(ValueError, match="te_source"):
        DQNConfig(te_source="future")
