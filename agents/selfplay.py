"""Self-play training and evaluation of agent pairs, many runs vectorised through the kernel.

``train_runs`` trains every (pair, seed) run at once (30000 episodes by default, SPEC §2), then
evaluates the trained policies with ε = 0 and learning off, and returns per-run logs and tables.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from agents import kernel
from agents.qtable import Layout, layout
from agents.te import TE_MARGINALS

#: Agent types: (kernel kind, extra-reward mode, φ). Names are the `--p1/--p2` TYPE values.
AGENT_TYPES = {
    "non_te": (kernel.LEARNER, kernel.TE_BONUS, 0.0),
    "pos_te": (kernel.LEARNER, kernel.TE_BONUS, 10.0),
    "neg_te": (kernel.LEARNER, kernel.TE_BONUS, -10.0),
    "mixed_te": (kernel.LEARNER, kernel.MIXED_TE_BONUS, 0.0),
    "pos_h": (kernel.LEARNER, kernel.ENTROPY_PENALTY, 10.0),
    "neg_h": (kernel.LEARNER, kernel.ENTROPY_PENALTY, -10.0),
    "random": (kernel.RANDOM, kernel.TE_BONUS, 0.0),
    "pure_sf": (kernel.PURE_SF, kernel.TE_BONUS, 0.0),
    "ipk_sf": (kernel.IPK_SF, kernel.TE_BONUS, 0.0),
    "pk_sf": (kernel.PK_SF, kernel.TE_BONUS, 0.0),
}
#: Threads that share the runs of a batch (the kernel releases the GIL).
WORKERS = os.cpu_count() or 1
LEARNING_TYPES = tuple(name for name, spec in AGENT_TYPES.items() if spec[0] == kernel.LEARNER)


@dataclass(frozen=True)
class AgentSpec:
    """One seat of a run: a type, optionally with its own φ, and whether it learns."""

    agent_type: str
    phi: float | None = None  # None: the type's φ
    learns: bool = True

    def __post_init__(self):
        if self.agent_type not in AGENT_TYPES:
            raise ValueError(
                f"unknown agent type {self.agent_type!r}; expected one of {', '.join(AGENT_TYPES)}"
            )

    @property
    def kind(self) -> int:
        return AGENT_TYPES[self.agent_type][0]

    @property
    def bonus(self) -> int:
        return AGENT_TYPES[self.agent_type][1]

    @property
    def has_q_table(self) -> bool:
        """A learner has a Q-table (and TE); baselines and random play do not."""
        return self.kind == kernel.LEARNER

    @property
    def effective_phi(self) -> float:
        return AGENT_TYPES[self.agent_type][2] if self.phi is None else float(self.phi)


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of a training run (SPEC §2, paper Appendix A)."""

    episodes: int = 30_000
    eval_episodes: int = 5_000  # ε = 0, learning off, after training
    history: int = 5  # n: columns remembered beyond the current one
    alpha: float = 0.8
    gamma: float = 0.8
    epsilon_horizon: int | None = None  # ε reaches 0 at this episode; None: ``episodes``
    chunk: int = 1_000  # episodes per kernel call (progress granularity only)
    #: TE's P−: "reachable" (SPEC §2: Q averaged over reachable opponent histories), "all"
    #: (the sum over them divided by every possible history, 5^(n+1): the paper's margin_Q
    #: as written) or "flat" (uniform, TE = log2 3 − H(P+)); agents.te.TE_MARGINALS.
    te_marginal: str = "reachable"
    #: The social-force baselines predict columns clamped at the walls (SPEC), or, False, as
    #: their equations read literally (agents.baselines).
    sf_walls: bool = True

    def __post_init__(self):
        if self.te_marginal not in TE_MARGINALS:
            expected = ", ".join(TE_MARGINALS)
            raise ValueError(
                f"unknown TE marginal {self.te_marginal!r}; expected one of {expected}"
            )


@dataclass
class Logs:
    """Per-episode record of a phase: objectives (E, 2), met (E,), mean TE/H+/H− per turn (E, 2)."""

    objective: np.ndarray
    met: np.ndarray
    te: np.ndarray
    h_plus: np.ndarray
    h_minus: np.ndarray


@dataclass
class Run:
    """One trained pair and what it did; ``q[i]`` is seat i's table (0 = P1, 1 = P2)."""

    p1: AgentSpec
    p2: AgentSpec
    seed: int
    q: np.ndarray  # (2, q_size)
    training: Logs
    evaluation: Logs
    config: TrainConfig = field(repr=False)

    @property
    def pair(self) -> str:
        return f"{self.p1.agent_type}-{self.p2.agent_type}"


def _empty_logs(runs: int, episodes: int) -> Logs:
    return Logs(
        np.zeros((runs, episodes, 2), np.int8),
        np.zeros((runs, episodes), np.int8),
        *(np.zeros((runs, episodes, 2), np.float32) for _ in range(3)),
    )


def _logs_of(logs: Logs, r: int) -> Logs:
    return Logs(logs.objective[r], logs.met[r], logs.te[r], logs.h_plus[r], logs.h_minus[r])


class _Batch:
    """Arrays of a set of runs as the kernel takes them."""

    def __init__(self, seats: Sequence[tuple[AgentSpec, AgentSpec]], seeds: Sequence[int],
                 lay: Layout, q: np.ndarray | None):  # fmt: skip
        runs = len(seats)
        self.lay = lay
        self.q = np.zeros((runs, 2, lay.q_size)) if q is None else q
        self.msum = np.stack([[lay.marginal_sums(qi) for qi in qr] for qr in self.q])
        self.rng = np.array([_stream_seed(s) for s in seeds], dtype=np.uint64)
        self.kind = np.array([[a.kind for a in pair] for pair in seats], np.int64)
        self.bonus = np.array([[a.bonus for a in pair] for pair in seats], np.int64)
        self.phi = np.array([[a.effective_phi for a in pair] for pair in seats], np.float64)
        self.learns = np.array([[int(a.learns) for a in pair] for pair in seats], np.int64)
        h = lay.history
        self.sizes = np.array(h.sizes, np.int64)
        self.successor = np.concatenate(h.successor).astype(np.int64)
        self.successor_offset = np.cumsum([0, *h.sizes[:-2]]).astype(np.int64)
        self.start_id = h.start.astype(np.int64)

    def play(self, first: int, episodes: int, horizon: int, config: TrainConfig,
             logs: Logs, learns: bool, progress: Callable[[int], None] | None) -> None:  # fmt: skip
        learns_now = self.learns if learns else np.zeros_like(self.learns)
        runs = self.q.shape[0]
        bounds = np.linspace(0, runs, min(WORKERS, runs) + 1).astype(int)
        groups = [slice(a, b) for a, b in itertools.pairwise(bounds)]

        def play_group(g: slice, start: int, part: Logs) -> None:
            kernel.play(
                self.q[g], self.msum[g], self.rng[g], self.kind[g], self.bonus[g], self.phi[g],
                learns_now[g], start, part.objective.shape[1], horizon, config.alpha, config.gamma,
                config.te_marginal == "flat", config.sf_walls,
                self.lay.q_offset, self.lay.m_offset, self.sizes,
                np.array(self.lay.history.marginal_counts(config.te_marginal), np.int64),
                self.successor, self.successor_offset, self.start_id,
                part.objective[g], part.met[g], part.te[g], part.h_plus[g], part.h_minus[g],
            )  # fmt: skip

        done = 0
        with ThreadPoolExecutor(len(groups)) as pool:
            while done < episodes:
                n = min(config.chunk, episodes - done)
                part = _empty_logs(runs, n)
                list(pool.map(lambda g, s=first + done, p=part: play_group(g, s, p), groups))
                for name in ("objective", "met", "te", "h_plus", "h_minus"):
                    getattr(logs, name)[:, done : done + n] = getattr(part, name)
                done += n
                if progress:
                    progress(n)


def _stream_seed(seed: int) -> int:
    """A run's RNG stream start: the seed itself, spread so nearby seeds share no prefix."""
    return (int(seed) * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) % 2**64


def train_runs(
    seats: Sequence[tuple[AgentSpec, AgentSpec]],
    seeds: Sequence[int],
    config: TrainConfig = TrainConfig(),
    progress: Callable[[int], None] | None = None,
) -> list[Run]:
    """Train and evaluate run k = (seats[k], seeds[k]) for every k, all in one batch.

    ``progress(n)`` is called after every n episodes played by all runs (training and evaluation).
    """
    if len(seats) != len(seeds):
        raise ValueError("one seed per run")
    lay = layout(config.history)
    batch = _Batch(seats, seeds, lay, None)
    horizon = config.epsilon_horizon or config.episodes
    training = _empty_logs(len(seats), config.episodes)
    batch.play(0, config.episodes, horizon, config, training, learns=True, progress=progress)
    evaluation = _empty_logs(len(seats), config.eval_episodes)
    batch.play(0, config.eval_episodes, 0, config, evaluation, learns=False, progress=progress)
    return [
        Run(p1, p2, seed, batch.q[r], _logs_of(training, r), _logs_of(evaluation, r), config)
        for r, ((p1, p2), seed) in enumerate(zip(seats, seeds, strict=True))
    ]


def evaluate(
    seats: Sequence[tuple[AgentSpec, AgentSpec]],
    tables: np.ndarray,
    seeds: Sequence[int],
    episodes: int,
    history: int = 5,
    te_marginal: str = "reachable",
    sf_walls: bool = True,
) -> list[Logs]:
    """Play frozen tables (R, 2, q_size) with ε = 0: baselines tests and shipped-agent checks."""
    config = TrainConfig(history=history, episodes=0, eval_episodes=episodes,
                         te_marginal=te_marginal, sf_walls=sf_walls)  # fmt: skip
    batch = _Batch(seats, seeds, layout(history), np.array(tables, dtype=np.float64))
    logs = _empty_logs(len(seats), episodes)
    batch.play(0, episodes, 0, config, logs, learns=False, progress=None)
    return [_logs_of(logs, r) for r in range(len(seats))]


def warm_up() -> None:
    """Compile the kernel's ``play`` into numba's on-disk cache (``make install`` does this
    once): a short training run of one pair."""
    train_runs([(AgentSpec("non_te"), AgentSpec("pos_te"))], [0], TrainConfig(10, 1))


if __name__ == "__main__":
    warm_up()
