"""Opponents as the study server uses them: a state in, action probabilities, TE and an action out.

An opponent sees the round from its own seat: ``own_path`` is its columns so far this round
(start column first) and ``other_path`` the participant's; both hold t + 1 columns at turn t.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from agents.qtable import layout, load_artefact, sha256_of
from agents.rules import ACTIONS, TURNS, objective_index
from agents.te import softmax, transfer_entropy

PRETRAINED = Path(__file__).parent / "pretrained"
MANIFEST = PRETRAINED / "manifest.json"


@dataclass(frozen=True)
class Decision:
    probabilities: tuple[float, float, float]  # left, straight, right
    te: float  # transfer entropy (bits) from the participant's history to this action
    action: str


class Opponent(Protocol):
    sha256: str

    def decide(
        self,
        objective: str,
        own_path: Sequence[int],
        other_path: Sequence[int],
        rng: np.random.Generator,
    ) -> Decision: ...


def _turn_of(own_path: Sequence[int], other_path: Sequence[int]) -> int:
    turn = len(own_path) - 1
    if len(other_path) != len(own_path) or not 0 <= turn < TURNS:
        raise ValueError(
            f"paths must hold the same number of columns, 1..{TURNS}: "
            f"got {len(own_path)} and {len(other_path)}"
        )
    return turn


class RandomOpponent:
    """Uniform play: the practice-round opponent, and the chance baseline."""

    sha256 = "random"

    def decide(self, objective, own_path, other_path, rng):
        objective_index(objective)
        _turn_of(own_path, other_path)
        return Decision((1 / 3, 1 / 3, 1 / 3), 0.0, ACTIONS[int(rng.integers(3))])


class QTableOpponent:
    """A frozen Q-learning agent, served with ε = 0 (softmax policy, SPEC §2)."""

    def __init__(self, path: Path):
        q, self.meta = load_artefact(Path(path))
        self.sha256 = sha256_of(path)
        lay = layout(self.meta["history"])
        self._history = lay.history
        self._tables = [[lay.block(q, o, t) for t in range(TURNS)] for o in range(2)]
        sizes = lay.history.sizes
        self._marginals = [
            [self._tables[o][t].sum(axis=1) / sizes[t] for t in range(TURNS)] for o in range(2)
        ]

    @property
    def agent_type(self) -> str:
        return self.meta["agent_type"]

    def decide(self, objective, own_path, other_path, rng):
        o = objective_index(objective)
        t = _turn_of(own_path, other_path)
        own = self._history.id_of(t, own_path)
        other = self._history.id_of(t, other_path)
        row = self._tables[o][t][own, other]
        p = softmax(row)
        te, _, _ = transfer_entropy(row, self._marginals[o][t][own])
        action = ACTIONS[int(rng.choice(3, p=p))]
        return Decision((float(p[0]), float(p[1]), float(p[2])), float(te), action)


@dataclass(frozen=True)
class ArtefactInfo:
    """One manifest entry: what a shipped agent is, how it was trained and its file's hash."""

    agent_type: str
    role: str  # "p2": a study opponent; "p1": its co-trained Non-TE partner (simulated participant)
    pair: str  # the training pair, P1 first, e.g. "non_te-pos_te"
    phi: float
    history: int
    seed: int
    episodes: int
    sha256: str
    file: str
    metrics: dict  # the pair's metrics, evaluated from the stored tables with ε = 0
    training_metrics: dict  # the same averaged over the training episodes

    @property
    def path(self) -> Path:
        return PRETRAINED / self.file

    def load(self) -> QTableOpponent:
        return QTableOpponent(self.path)


def shipped_artefacts(agent_type: str | None = None, role: str = "p2") -> list[ArtefactInfo]:
    """Shipped agents from the manifest, optionally of one type; study opponents by default."""
    entries = json.loads(MANIFEST.read_text())["artefacts"]
    infos = [ArtefactInfo(**e) for e in entries]
    return [
        i for i in infos if i.role == role and (agent_type is None or i.agent_type == agent_type)
    ]
