"""The double DQN on toy gymnasium tasks that run in seconds, and its replay buffer."""

from dataclasses import dataclass
from functools import partial

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.deep import dqn
from agents.deep.dqn import MLP, Agent, DQNConfig, ReplayBuffer, evaluate, train
from agents.deep.observation import ObservationSplit
from agents.deep.te import policy, te_reward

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
    assert len(agent.training["log"]) == 2500 // 2
    assert {row[2] for row in agent.training["log"]} == {2}  # every episode is two steps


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
    rng = np.random.default_rng(0)
    recent = dqn.from_recent(buffer, rng, (2, 3))
    assert recent.shape == (2, 3, 1)
    np.testing.assert_array_equal(recent[:, :, 0], [[6, 5, 4], [6, 5, 4]])
    uniform = dqn.from_replay(buffer, rng, (200,))[:, 0]
    assert set(uniform) == {2, 3, 4, 5, 6}  # what the ring still holds, each of it


def test_targets_add_d_times_the_r_te_of_the_network_being_updated():
    # r_TE must be the online network's at each batch row, over that row's own samples:
    # the targets equal those of the task reward + d · r_TE worked out by hand with te_reward.
    network, d, others, gamma = MLP((8,)), 3.0, np.array([3]), 0.8
    params = network.init(jax.random.PRNGKey(0), 4, 2)
    target = network.init(jax.random.PRNGKey(1), 4, 2)  # another network: it must not be read
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(6, 4)).astype(np.float32)
    actions, rewards = rng.integers(2, size=6).astype(np.int32), rng.normal(size=6)
    next_obs, terminated = rng.normal(size=(6, 4)), np.tile([0.0, 1.0], 3)
    batch = tuple(np.asarray(x, np.float32 if x is not actions else np.int32)
                  for x in (obs, actions, rewards, next_obs, terminated))  # fmt: skip
    samples = rng.normal(size=(6, 5, 1)).astype(np.float32) * 3
    r_te = np.array([te_reward(partial(network, params), o, s, others).r_te
                     for o, s in zip(obs, samples, strict=True)])  # fmt: skip
    assert np.abs(r_te).max() > 1e-3 and np.ptp(r_te) > 1e-3

    def targets(batch, d, with_te):
        return np.asarray(dqn.td_targets(network, gamma, params, target, batch, samples, others,
                                         d, 1.0, with_te))  # fmt: skip

    by_hand = (*batch[:2], batch[2] + d * r_te, *batch[3:])
    np.testing.assert_allclose(targets(batch, d, True), targets(by_hand, 0.0, False), rtol=1e-5)
    # double DQN: the online network picks the next action, the target network values it
    best = np.argmax(network(params, batch[3]), axis=1)
    value = np.asarray(network(target, batch[3]))[np.arange(6), best]
    np.testing.assert_allclose(targets(batch, 0.0, False),
                               batch[2] + gamma * (1 - batch[4]) * value, rtol=1e-5)  # fmt: skip


def test_train_takes_a_network_and_a_sampler_and_the_agent_saves_and_loads(tmp_path):
    calls = []

    def sampler(buffer, rng, shape):
        calls.append(shape)
        return dqn.from_replay(buffer, rng, shape)

    config = DQNConfig(steps=150, te_coefficient=1.0, **SMALL | {"learning_starts": 100})
    agent = train(Fork(), SPLIT, config, 0, network=MLP((8, 8)), sampler=sampler)
    assert [w.shape for w, _ in agent.params] == [(4, 8), (8, 8), (8, 2)]
    assert (32, 32) in calls  # a batch of 32 rows, 32 samples each, at every update
    assert calls.count((32, 32)) == 150 - 100
    agent.save(tmp_path / "agent.npz")
    again = Agent.load(tmp_path / "agent.npz")
    assert again.network == MLP((8, 8)) and again.training == agent.training
    rng = np.random.default_rng(1)
    for s in (-1.0, 1.0):
        o = observation("A", s)
        assert again.act(o, rng) == agent.act(o, rng)
        np.testing.assert_allclose(again.te([o], np.random.default_rng(2)),
                                   agent.te([o], np.random.default_rng(2)))  # fmt: skip


def test_a_network_that_is_not_an_mlp_must_be_given_back_to_load(tmp_path):
    @dataclass(frozen=True)
    class Linear:  # a network of its own class: save cannot name it
        def init(self, key, inputs, actions):
            return MLP(()).init(key, inputs, actions)

        def __call__(self, params, x):
            return MLP(())(params, x)

    agent = train(Fork(), SPLIT, DQNConfig(steps=20, **SMALL), 0, network=Linear())
    agent.save(tmp_path / "agent.npz")
    with pytest.raises(ValueError, match="not an MLP"):
        Agent.load(tmp_path / "agent.npz")
    assert Agent.load(tmp_path / "agent.npz", Linear()).network == Linear()


def test_stochastic_act_draws_from_the_softmax_policy():
    network = MLP(())
    params = [(jnp.zeros((4, 2)), jnp.array([1.0, 0.0]))]  # Q = (1, 0) everywhere
    for temperature in (1.0, 0.5):
        agent = Agent(params, SPLIT, temperature, 4, np.zeros((1, 1)), network=network)
        rng = np.random.default_rng(0)
        drawn = np.mean([agent.act(np.zeros(4), rng, greedy=False) for _ in range(4000)])
        expected = float(policy(jnp.array([1.0, 0.0]), temperature)[1])
        assert drawn == pytest.approx(expected, abs=0.025)
        assert agent.act(np.zeros(4), rng) == 0


def test_evaluate_plays_every_policy_from_the_same_initial_states():
    def always(action):
        return lambda observation, rng: action

    a, b = (evaluate(Fork(), always(x), 3, seed=5) for x in (0, 1))
    assert [len(e.rewards) for e in a] == [2, 2, 2]
    assert all(np.array_equal(x.observations[0], y.observations[0])
               for x, y in zip(a, b, strict=True))  # fmt: skip
    assert [e.actions for e in a] == [[0, 0]] * 3
    assert {e.observations[1][1] for e in a} == {1.0} and {e.observations[1][2] for e in b} == {1.0}


def test_config_refuses_an_unknown_sample_source():
    with pytest.raises(ValueError, match="te_source"):
        DQNConfig(te_source="future")
