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
from agents.te import LOG2_3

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
    """A frozen Q-learning agent, served with ε = 0 (softmax policy, SPEC §2).

    Every state's probabilities, TE and cumulative probabilities are worked out when the
    artefact loads (about 10 ms more, once per process; about twice the table's memory): the
    tables never change, and numpy's calls on one state's three numbers took three quarters
    of a decision, a tenth of a move's server time. The action is drawn as
    ``rng.choice(3, p=probabilities)`` draws it, from the same one uniform number.
    """

    def __init__(self, path: Path):
        q, self.meta = load_artefact(Path(path))
        self.sha256 = sha256_of(path)
        lay = layout(self.meta["history"])
        self._history = lay.history
        # TE as the agent was trained to read it (artefacts name only a reading other than SPEC's)
        te_marginal = self.meta.get("te_marginal", "reachable")
        counts = lay.history.marginal_counts(te_marginal)
        self._policies = [[_policy(lay.block(q, o, t), counts[t], te_marginal == "flat")
                           for t in range(TURNS)] for o in range(2)]  # fmt: skip

    @property
    def agent_type(self) -> str:
        return self.meta["agent_type"]

    def probabilities(self, objective, own_path, other_path) -> np.ndarray:
        """The policy's (left, straight, right) probabilities in a state, as ``decide`` uses."""
        o = objective_index(objective)
        t = _turn_of(own_path, other_path)
        own = self._history.id_of(t, own_path)
        other = self._history.id_of(t, other_path)
        return self._policies[o][t][0][:, own, other]

    def decide(self, objective, own_path, other_path, rng):
        o = objective_index(objective)
        t = _turn_of(own_path, other_path)
        own = self._history.id_of(t, own_path)
        other = self._history.id_of(t, other_path)
        probabilities, te, cdf = self._policies[o][t]
        below_straight, below_right = cdf[:, own, other].tolist()
        u = rng.random()
        action = ACTIONS[0 if u < below_straight else 1 if u < below_right else 2]
        return Decision(tuple(probabilities[:, own, other].tolist()), float(te[own, other]), action)


def _policy(table: np.ndarray, m: int, flat: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The softmax policy of a turn's table (own history, other's history, action), action
    first: its probabilities (action, own, other), the TE of each state
    (:func:`agents.te.transfer_entropy`, P− from the sum over the other's histories divided by
    ``m``, or uniform if ``flat``) and the first two of the cumulative probabilities
    ``Generator.choice`` compares its uniform number with (2, own, other).

    With the action first, numpy works along long rows rather than on threes (five times
    faster), and the sums add the three actions in the order ``e.sum()`` adds one state's, so
    the results are the per-state ones bit for bit."""
    marginal = _softmax(np.moveaxis(table.sum(axis=1) / m, -1, 0))  # (action, own)
    p = _softmax(np.ascontiguousarray(np.moveaxis(table, -1, 0)))
    h_minus = np.full(table.shape[0], LOG2_3) if flat else _entropy_bits(marginal)
    te = h_minus[:, None] - _entropy_bits(p)
    total = p[0] + p[1] + p[2]
    below_straight = p[0] / total
    below_right = (p[0] + p[1]) / total
    return p, te, np.stack([below_straight, below_right])


def _softmax(q: np.ndarray) -> np.ndarray:
    """Softmax over the first axis (the three actions)."""
    e = np.exp(q - np.maximum(np.maximum(q[0], q[1]), q[2]))
    return e / (e[0] + e[1] + e[2])


def _entropy_bits(p: np.ndarray) -> np.ndarray:
    """Entropy in bits over the first axis, as :func:`agents.te.entropy_bits` adds it up."""
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0.0, p * np.log2(p), 0.0)
    return -(terms[0] + terms[1] + terms[2])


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
