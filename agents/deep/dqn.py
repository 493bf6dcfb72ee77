"""Double DQN whose reward adds d · r_TE; one file, top to bottom, as CleanRL's dqn.py reads.

Where it departs from CleanRL's dqn.py, and why:
- the target is double DQN's (the online network picks the next action, the target network
  values it), which overestimates less;
- the loss is Huber and the gradient's global norm is clipped at 10, and the defaults are
  highway-env's own DQN recipe for highway-fast (Stable-Baselines3's DQN with a 256-256 MLP,
  γ = 0.8, a target copy every 50 steps, ε from 1 to 0.05 over the first 10 % of 2·10⁴
  steps), which is known to learn that task;
- the replay buffer keeps the task reward alone. r_TE is recomputed for every sampled batch
  at update time, with the online network of that update (`te.te_reward` over B × (N + 1)
  rows), so the reward a transition is learnt from is d · r_TE of the policy being learnt, not
  of the network that happened to act. The samples of the others' part come from a sampler:
  uniformly from the replay buffer (the paper's reading), the N latest observations, or any
  callable.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache, partial
from itertools import pairwise
from pathlib import Path
from typing import Protocol

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import optax

from agents.deep.observation import ObservationSplit
from agents.deep.te import policy, te_reward

TE_SOURCES = ("replay", "recent")


@dataclass(frozen=True)
class DQNConfig:
    steps: int = 20_000  # environment steps of training
    learning_rate: float = 5e-4
    buffer_size: int = 15_000
    gamma: float = 0.8
    batch_size: int = 32
    learning_starts: int = 200  # steps of pure exploration before the first update
    train_frequency: int = 1  # steps between updates
    target_network_frequency: int = 50  # steps between copies into the target network
    start_e: float = 1.0
    end_e: float = 0.05
    exploration_fraction: float = 0.1  # share of the steps over which ε falls to end_e
    max_grad_norm: float = 10.0  # the gradient's global norm is clipped to this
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


class Network(Protocol):
    """A Q-network: hashable (it keys the jitted functions), its parameters a JAX pytree."""

    def init(self, key: jax.Array, inputs: int, actions: int) -> Params: ...

    def __call__(self, params, x: jax.Array) -> jax.Array:
        """Q-values, (n, inputs) -> (n, actions)."""


@dataclass(frozen=True)
class MLP:
    """ReLU layers of ``hidden`` units, initialised as PyTorch's nn.Linear (±1/√fan-in)."""

    hidden: tuple[int, ...] = (256, 256)

    def init(self, key: jax.Array, inputs: int, actions: int) -> Params:
        params = []
        for fan_in, fan_out in pairwise((inputs, *self.hidden, actions)):
            key, wk, bk = jax.random.split(key, 3)
            bound = 1 / np.sqrt(fan_in)
            params.append(
                (
                    jax.random.uniform(wk, (fan_in, fan_out), minval=-bound, maxval=bound),
                    jax.random.uniform(bk, (fan_out,), minval=-bound, maxval=bound),
                )
            )
        return params

    def __call__(self, params: Params, x: jax.Array) -> jax.Array:
        for w, b in params[:-1]:
            x = jax.nn.relu(x @ w + b)
        w, b = params[-1]
        return x @ w + b


def _batch_te(network, params, observations, samples, others, temperature):
    """r_TE at each of B observations, each with its own N samples: (B,), one pass of B(N+1)."""

    def one(observation, own_samples):
        return te_reward(partial(network, params), observation, own_samples, others,
                         temperature).r_te  # fmt: skip

    return jax.vmap(one)(observations, samples)


def td_targets(network, gamma, params, target, batch, samples, others, d, temperature, with_te):
    """Double DQN's targets for a batch, the reward being task reward + d · r_TE with r_TE of
    ``params`` (the network being updated) at each observation, over its own samples."""
    obs, _, task_rewards, next_obs, terminated = batch
    rewards = task_rewards
    if with_te:
        rewards = rewards + d * _batch_te(network, params, obs, samples, others, temperature)
    best = jnp.argmax(network(params, next_obs), axis=1)
    next_value = jnp.take_along_axis(network(target, next_obs), best[:, None], axis=1)[:, 0]
    return rewards + gamma * (1.0 - terminated) * next_value


@cache
def _updater(network: Network, learning_rate: float, gamma: float, max_grad_norm: float):
    """Adam after clipping the gradient's global norm, and the jitted update step, built once
    per process for each (network, learning rate, γ, clip)."""
    optimizer = optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(learning_rate))

    @partial(jax.jit, static_argnames="with_te")
    def update(params, target, opt_state, batch, samples, others, d, temperature, with_te):
        # the targets, r_TE included, are constants of the loss
        y = td_targets(network, gamma, params, target, batch, samples, others, d, temperature,
                       with_te)  # fmt: skip

        def loss(p):
            q = jnp.take_along_axis(network(p, batch[0]), batch[1][:, None], axis=1)[:, 0]
            return optax.huber_loss(q, y).mean()

        updates, opt_state = optimizer.update(jax.grad(loss)(params), opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    return optimizer, update


@cache
def _reads(network: Network):
    """The jitted Q-values and batched r_TE of a network."""
    return jax.jit(network), jax.jit(partial(_batch_te, network))


def _padded(n: int) -> int:
    """The next power of two: batched reads of any length compile a handful of shapes only."""
    return 1 << max(0, n - 1).bit_length()


def read_te(network, params, observations, samples, others, temperature) -> np.ndarray:
    """r_TE at n flattened observations, row i marginalised over samples[i] (N, len(others))
    of the others' part: one batched pass of n (N + 1) rows."""
    n = len(observations)
    rows = np.zeros((_padded(n), observations.shape[1]), np.float32)
    rows[:n] = observations
    padded = np.zeros((len(rows), *samples.shape[1:]), np.float32)
    padded[:n] = samples
    return np.asarray(_reads(network)[1](params, rows, padded, others, temperature))[:n]


class ReplayBuffer:
    """A ring of the last ``capacity`` transitions, flattened observations as float32; the
    reward kept is the task's alone (r_TE is recomputed when a transition is sampled)."""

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

    def held(self) -> np.ndarray:
        """The observations the ring holds now (a view)."""
        return self.observations[: self.size]


#: Draws observations whose others' part feeds the Monte-Carlo marginal: (buffer, rng, shape)
#: -> an array of shape (*shape, observation size); only its others' entries are read.
Sampler = Callable[[ReplayBuffer, np.random.Generator, tuple[int, ...]], np.ndarray]


def from_replay(buffer: ReplayBuffer, rng: np.random.Generator, shape) -> np.ndarray:
    """Uniformly from the observations the buffer holds (the paper's p(s))."""
    return buffer.observations[rng.integers(buffer.size, size=shape)]


def from_recent(buffer: ReplayBuffer, rng: np.random.Generator, shape) -> np.ndarray:
    """The shape[-1] latest observations (every row of a batch gets the same ones)."""
    n = shape[-1]
    if buffer.size < n:
        return from_replay(buffer, rng, shape)
    latest = buffer.observations[(buffer.next - 1 - np.arange(n)) % len(buffer.actions)]
    return np.broadcast_to(latest, (*shape, latest.shape[-1]))


SAMPLERS: dict[str, Sampler] = {"replay": from_replay, "recent": from_recent}


def flat(observation) -> np.ndarray:
    return np.asarray(observation, np.float32).ravel()


@dataclass
class Agent:
    """A trained Q-network: acts (greedily, or sampling its softmax policy) and reads r_TE.

    r_TE marginalises over a pool of the others' parts; by default the pool is the one
    training left (its replay buffer), and every read can be given another (a common pool
    makes the r_TE of several agents comparable).
    """

    params: Params
    split: ObservationSplit
    temperature: float
    te_samples: int
    pool: np.ndarray  # the others' part of observations, (n, len(split.others))
    training: dict = field(default_factory=dict)
    network: Network = MLP()

    def act(self, observation, rng: np.random.Generator, greedy: bool = True) -> int:
        """The greedy action, or one drawn from π(a | o) = softmax(Q(o, ·) / temperature)."""
        q = np.asarray(_reads(self.network)[0](self.params, flat(observation)[None]))[0]
        if greedy:
            return int(np.argmax(q))
        p = np.asarray(policy(q, self.temperature), float)
        return int(rng.choice(len(p), p=p / p.sum()))

    def te(self, observations, rng: np.random.Generator, pool: np.ndarray | None = None):
        """r_TE at each of ``observations`` (n, ...), N samples from ``pool`` each: one batched
        read of n (N + 1) rows."""
        pool = self.pool if pool is None else pool
        observations = np.asarray(observations, np.float32).reshape(len(observations), -1)
        samples = pool[rng.integers(len(pool), size=(len(observations), self.te_samples))]
        return read_te(self.network, self.params, observations, samples,
                       np.array(self.split.others), self.temperature)  # fmt: skip

    def decide(self, observation, rng: np.random.Generator, greedy: bool = True):
        """(action, r_TE at ``observation`` against the agent's own pool)."""
        return self.act(observation, rng, greedy), float(self.te([flat(observation)], rng)[0])

    def save(self, path: Path) -> None:
        """One .npz: the parameters, the pool and (as JSON) the rest; the network must be an
        MLP (another network is given back to ``load``)."""
        meta = {
            "split": {"size": self.split.size, "others": list(self.split.others)},
            "temperature": self.temperature,
            "te_samples": self.te_samples,
            "training": self.training,
            "hidden": list(self.network.hidden) if isinstance(self.network, MLP) else None,
        }
        arrays = {f"p{i}_{j}": np.asarray(x) for i, layer in enumerate(self.params)
                  for j, x in enumerate(layer)}  # fmt: skip
        with open(path, "wb") as file:
            np.savez_compressed(file, pool=self.pool, meta=json.dumps(meta), **arrays)

    @classmethod
    def load(cls, path: Path, network: Network | None = None) -> Agent:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            layers = len([k for k in data.files if k.endswith("_0") and k.startswith("p")])
            params = [(jnp.asarray(data[f"p{i}_0"]), jnp.asarray(data[f"p{i}_1"]))
                      for i in range(layers)]  # fmt: skip
            pool = data["pool"]
        if network is None:
            if meta["hidden"] is None:
                raise ValueError(f"{path} holds a network that is not an MLP: pass it to load")
            network = MLP(tuple(meta["hidden"]))
        split = ObservationSplit(meta["split"]["size"], tuple(meta["split"]["others"]))
        return cls(params, split, meta["temperature"], meta["te_samples"], pool,
                   meta["training"], network)  # fmt: skip


def train(
    env: gym.Env,
    split: ObservationSplit,
    config: DQNConfig,
    seed: int,
    progress: Callable[[int], None] | None = None,
    *,
    network: Network | None = None,
    sampler: Sampler | None = None,
    checkpoint_every: int = 0,
    on_checkpoint: Callable[[int, Agent], None] | None = None,
) -> Agent:
    """Train on ``env`` for ``config.steps`` steps; ``progress(k)`` hears of every k steps.

    ``network`` defaults to an MLP of ``config.hidden``; ``sampler`` to ``config.te_source``'s.
    ``on_checkpoint(step, agent)`` is called every ``checkpoint_every`` steps (a learning
    curve), with the agent as it stands. The log, ``agent.training["log"]``, has one row per
    episode: [step at its end, task return, length, mean r_TE over its observations].
    """
    if split.size != int(np.prod(env.observation_space.shape)):
        raise ValueError(f"the split is of {split.size} entries, the observations are "
                         f"{env.observation_space.shape}")  # fmt: skip
    rng = np.random.default_rng(seed)
    n_actions = int(env.action_space.n)
    network = network or MLP(config.hidden)
    sampler = sampler or SAMPLERS[config.te_source]
    params = network.init(jax.random.PRNGKey(seed), split.size, n_actions)
    target = params
    optimizer, update = _updater(network, config.learning_rate, config.gamma,
                                 config.max_grad_norm)  # fmt: skip
    q_values = _reads(network)[0]
    opt_state = optimizer.init(params)
    buffer = ReplayBuffer(config.buffer_size, split.size)
    others = np.array(split.others)
    d, with_te = config.te_coefficient, config.te_coefficient != 0
    explore_steps = max(1.0, config.exploration_fraction * config.steps)

    def marginal_samples(shape) -> np.ndarray:
        return split.others_of(sampler(buffer, rng, (*shape, config.te_samples)))

    def agent(pool: np.ndarray) -> Agent:
        return Agent(params, split, config.te_temperature, config.te_samples, pool,
                     {"log": log}, network)  # fmt: skip

    observation = flat(env.reset(seed=seed)[0])
    log, episode, reported = [], [], 0
    for step in range(config.steps):
        epsilon = max(config.end_e, config.start_e
                      + (config.end_e - config.start_e) * step / explore_steps)  # fmt: skip
        if rng.random() < epsilon:
            action = int(rng.integers(n_actions))
        else:
            action = int(jnp.argmax(q_values(params, observation[None])[0]))
        next_observation, reward, terminated, truncated, _ = env.step(action)
        next_observation = flat(next_observation)
        buffer.add(observation, action, float(reward), next_observation, float(terminated))
        episode.append((observation, float(reward)))
        observation = next_observation
        if terminated or truncated:
            seen = np.array([o for o, _ in episode])
            te = read_te(network, params, seen, marginal_samples((len(seen),)), others,
                         config.te_temperature).mean()  # fmt: skip
            log.append([step + 1, sum(r for _, r in episode), len(episode), float(te)])
            episode = []
            observation = flat(env.reset()[0])
        if step >= config.learning_starts and step % config.train_frequency == 0:
            batch = buffer.sample(rng, config.batch_size)
            samples = (marginal_samples((config.batch_size,)) if with_te
                       else np.zeros((1, 1, len(others)), np.float32))  # fmt: skip
            params, opt_state = update(params, target, opt_state, batch, samples, others, d,
                                       config.te_temperature, with_te)  # fmt: skip
        if step % config.target_network_frequency == 0:
            target = params
        if on_checkpoint and checkpoint_every and (step + 1) % checkpoint_every == 0:
            on_checkpoint(step + 1, agent(split.others_of(buffer.held())))
        if progress and (step + 1 - reported >= 100 or step + 1 == config.steps):
            progress(step + 1 - reported)
            reported = step + 1
    return agent(split.others_of(buffer.held()).copy())


@dataclass
class Episode:
    """One play: the flattened observations acted in, and each step's action, reward, info."""

    observations: np.ndarray
    actions: list[int]
    rewards: list[float]
    infos: list[dict]


def evaluate(
    env: gym.Env,
    act: Callable[[np.ndarray, np.random.Generator], int],
    episodes: int,
    seed: int,
    rng: np.random.Generator | None = None,
) -> list[Episode]:
    """``episodes`` plays of ``act`` (an ``Agent.act``, or any policy) on ``env``, episode i
    reset with seed ``seed + i``, so every policy evaluated so meets the same initial states."""
    rng = rng or np.random.default_rng(seed)
    played = []
    for i in range(episodes):
        observation = flat(env.reset(seed=seed + i)[0])
        episode, done = Episode([], [], [], []), False
        while not done:
            action = act(observation, rng)
            next_observation, reward, terminated, truncated, info = env.step(action)
            episode.observations.append(observation)
            episode.actions.append(action)
            episode.rewards.append(float(reward))
            episode.infos.append(info)
            observation, done = flat(next_observation), terminated or truncated
        episode.observations = np.array(episode.observations)
        played.append(episode)
    return played


def training_summary(log: list[list[float]], d: float) -> dict:
    """Episodes, mean task return and mean r_TE of a training log, and the TE term's share:
    mean |d · r_TE| per step over mean task reward per step."""
    if not log:
        return {"episodes": 0, "mean_return": None, "mean_te": None, "te_share": None}
    _, returns, lengths, te = (np.array(c, float) for c in zip(*log, strict=True))
    steps = lengths.sum()
    mean_te = float((te * lengths).sum() / steps)
    reward_per_step = returns.sum() / steps
    return {
        "episodes": len(log),
        "mean_return": float(returns.mean()),
        "mean_te": mean_te,
        "te_share": float(abs(d * mean_te) / reward_per_step) if reward_per_step else None,
    }
