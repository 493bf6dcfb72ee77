"""Double DQN whose reward adds d · r_TE; one file, top to bottom, as CleanRL's dqn.py reads.

Where it departs from CleanRL's dqn.py, and why:
- the target is double DQN's (the online network picks the next action, the target network
  values it), which overestimates less;
- the loss is Huber, and the defaults are highway-env's own DQN recipe for highway-fast
  (256-256 MLP, γ = 0.8, a target copy every 50 steps), which is known to learn that task;
- the reward stored with a transition is r + d · r_TE, with r_TE at the observation the agent
  acted in, from the Q-network of that step (`te.te_reward`, one forward pass of N + 1 rows
  that also gives the Q-values to act on). The samples of the others' part come from the
  observations seen so far: uniformly from the replay buffer (the paper's reading), or the N
  latest ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache, partial
from itertools import pairwise

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import optax

from agents.deep.observation import ObservationSplit
from agents.deep.te import te_reward

TE_SOURCES = ("replay", "recent")


@dataclass(frozen=True)
class DQNConfig:
    steps: int = 10_000  # environment steps of training
    learning_rate: float = 5e-4
    buffer_size: int = 15_000
    gamma: float = 0.8
    batch_size: int = 32
    learning_starts: int = 200  # steps of pure exploration before the first update
    train_frequency: int = 1  # steps between updates
    target_network_frequency: int = 50  # steps between copies into the target network
    start_e: float = 1.0
    end_e: float = 0.05
    exploration_fraction: float = 0.7  # share of the steps over which ε falls to end_e
    hidden: tuple[int, ...] = (256, 256)
    te_coefficient: float = 0.0  # d: the reward adds d · r_TE
    te_samples: int = 32  # N, samples of the others' part per marginal
    te_source: str = "replay"  # "replay": uniform over the buffer; "recent": the N latest
    te_temperature: float = 1.0  # of the softmax over Q-values that makes the policy

    def __post_init__(self):
        if self.te_source not in TE_SOURCES:
            raise ValueError(f"te_source must be one of {TE_SOURCES}, got {self.te_source!r}")
        if self.te_temperature <= 0 or self.te_samples < 1 or self.steps < 1:
            raise ValueError("te_temperature must be > 0, te_samples and steps ≥ 1")


Params = list[tuple[jax.Array, jax.Array]]


def init_network(key: jax.Array, sizes: tuple[int, ...]) -> Params:
    """An MLP initialised as PyTorch's nn.Linear is (uniform in ±1/√fan-in)."""
    params = []
    for fan_in, fan_out in pairwise(sizes):
        key, wk, bk = jax.random.split(key, 3)
        bound = 1 / np.sqrt(fan_in)
        params.append(
            (
                jax.random.uniform(wk, (fan_in, fan_out), minval=-bound, maxval=bound),
                jax.random.uniform(bk, (fan_out,), minval=-bound, maxval=bound),
            )
        )
    return params


def q_values(params: Params, x: jax.Array) -> jax.Array:
    for w, b in params[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = params[-1]
    return x @ w + b


@jax.jit
def _read(params, observation, samples, others, temperature):
    return te_reward(partial(q_values, params), observation, samples, others, temperature)


@cache
def _updater(learning_rate: float, gamma: float):
    """Adam and the jitted update step, built once per process for each (learning rate, γ)."""
    optimizer = optax.adam(learning_rate)

    @jax.jit
    def update(params, target, opt_state, obs, actions, rewards, next_obs, terminated):
        best = jnp.argmax(q_values(params, next_obs), axis=1)
        next_value = jnp.take_along_axis(q_values(target, next_obs), best[:, None], axis=1)[:, 0]
        td_target = rewards + gamma * (1.0 - terminated) * next_value

        def loss(p):
            q = jnp.take_along_axis(q_values(p, obs), actions[:, None], axis=1)[:, 0]
            return optax.huber_loss(q, td_target).mean()

        updates, opt_state = optimizer.update(jax.grad(loss)(params), opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    return optimizer, update


class ReplayBuffer:
    """A ring of the last ``capacity`` transitions, flattened observations as float32."""

    def __init__(self, capacity: int, observation_size: int):
        self.observations = np.zeros((capacity, observation_size), np.float32)
        self.next_observations = np.zeros_like(self.observations)
        self.actions = np.zeros(capacity, np.int32)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.size = self.next = 0

    def add(self, observation, action, reward, next_observation, terminated) -> None:
        i = self.next
        self.observations[i], self.next_observations[i] = observation, next_observation
        self.actions[i], self.rewards[i], self.terminated[i] = action, reward, terminated
        self.next = (i + 1) % len(self.actions)
        self.size = min(self.size + 1, len(self.actions))

    def sample(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
        i = rng.integers(self.size, size=n)
        return (self.observations[i], self.actions[i], self.rewards[i],
                self.next_observations[i], self.terminated[i])  # fmt: skip

    def seen(self, source: str, n: int, rng: np.random.Generator) -> np.ndarray:
        """Rows of ``n`` observations seen so far: uniform over the buffer, or the n latest."""
        if source == "recent" and self.size >= n:
            return self.observations[(self.next - 1 - np.arange(n)) % len(self.actions)]
        return self.observations[rng.integers(self.size, size=n)]


def flat(observation) -> np.ndarray:
    return np.asarray(observation, np.float32).ravel()


@dataclass
class Agent:
    """A trained Q-network that acts greedily and reads r_TE against a pool of seen others."""

    params: Params
    split: ObservationSplit
    temperature: float
    te_samples: int
    pool: np.ndarray  # the others' part of observations seen in training
    training: dict = field(default_factory=dict)

    def decide(self, observation, rng: np.random.Generator) -> tuple[int, float]:
        """Greedy action and r_TE at ``observation``."""
        samples = self.pool[rng.integers(len(self.pool), size=self.te_samples)]
        reading = _read(self.params, flat(observation), samples, np.array(self.split.others),
                        self.temperature)  # fmt: skip
        return int(jnp.argmax(reading.q_values)), float(reading.r_te)


def train(
    env: gym.Env,
    split: ObservationSplit,
    config: DQNConfig,
    seed: int,
    progress: Callable[[int], None] | None = None,
) -> Agent:
    """Train on ``env`` for ``config.steps`` steps; ``progress(k)`` hears of every k steps."""
    if split.size != int(np.prod(env.observation_space.shape)):
        raise ValueError(f"the split is of {split.size} entries, the observations are "
                         f"{env.observation_space.shape}")  # fmt: skip
    rng = np.random.default_rng(seed)
    n_actions = int(env.action_space.n)
    params = init_network(jax.random.PRNGKey(seed), (split.size, *config.hidden, n_actions))
    target = params
    optimizer, update = _updater(config.learning_rate, config.gamma)
    opt_state = optimizer.init(params)
    buffer = ReplayBuffer(config.buffer_size, split.size)
    others = np.array(split.others)
    explore_steps = max(1.0, config.exploration_fraction * config.steps)
    observation = flat(env.reset(seed=seed)[0])
    te_sum, returns, episode_return, reported = 0.0, [], 0.0, 0
    for step in range(config.steps):
        if buffer.size:
            samples = split.others_of(buffer.seen(config.te_source, config.te_samples, rng))
        else:  # nothing seen yet: the marginal is the policy itself, r_TE = 0
            samples = np.tile(split.others_of(observation), (config.te_samples, 1))
        reading = _read(params, observation, samples, others, config.te_temperature)
        epsilon = max(config.end_e, config.start_e
                      + (config.end_e - config.start_e) * step / explore_steps)  # fmt: skip
        if rng.random() < epsilon:
            action = int(rng.integers(n_actions))
        else:
            action = int(jnp.argmax(reading.q_values))
        next_observation, reward, terminated, truncated, _ = env.step(action)
        r_te = float(reading.r_te)
        te_sum += r_te
        episode_return += float(reward)
        next_observation = flat(next_observation)
        buffer.add(observation, action, float(reward) + config.te_coefficient * r_te,
                   next_observation, float(terminated))  # fmt: skip
        observation = next_observation
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            observation = flat(env.reset()[0])
        if step >= config.learning_starts and step % config.train_frequency == 0:
            params, opt_state = update(
                params, target, opt_state, *buffer.sample(rng, config.batch_size)
            )
        if step % config.target_network_frequency == 0:
            target = params
        if progress and (step + 1 - reported >= 100 or step + 1 == config.steps):
            progress(step + 1 - reported)
            reported = step + 1
    training = {
        "episodes": len(returns),
        "mean_return": float(np.mean(returns)) if returns else None,
        "mean_te": te_sum / config.steps,
    }
    pool = split.others_of(buffer.observations[: buffer.size])
    return Agent(params, split, config.te_temperature, config.te_samples, pool, training)
