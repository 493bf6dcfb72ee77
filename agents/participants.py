"""Minds that play the participant's seat: what a simulated participant chooses, how fast, and
what it answers in the surveys.

A mind sees only what the participant's screen shows — its objective and both paths so far — plus,
for the matched Non-TE policy, which shipped opponent it faces (the paper's simulated participant
facing opponent X is the Non-TE P1 agent co-trained with X; SPEC §2). Reaction times are
ex-Gaussian (a normal plus an exponential tail, the usual fit to human choice times); a share of
turns is left to time out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from agents.baselines import pure_sf
from agents.opponent import ArtefactInfo, QTableOpponent, shipped_artefacts
from agents.rules import ACTIONS, objective_index


@dataclass(frozen=True)
class Timing:
    """Reaction times (ms, ex-Gaussian) and the share of turns left to time out."""

    mu_ms: float = 450.0
    sigma_ms: float = 80.0
    tau_ms: float = 250.0
    timeout_share: float = 0.01
    #: A turn left to time out is a key pressed too late (sent, and refused), not no key at all.
    late_press: bool = False

    def reaction_ms(self, rng: np.random.Generator) -> float:
        return max(100.0, rng.normal(self.mu_ms, self.sigma_ms) + rng.exponential(self.tau_ms))


@dataclass(frozen=True)
class Turn:
    """What the mind sees when a turn opens: its objective and both paths (start column first)."""

    objective: str
    own_path: Sequence[int]
    other_path: Sequence[int]
    opponent_sha256: str | None = None  # the block's artefact, for the matched policy only


#: How a policy picks an action: (turn, rng) -> "left" | "straight" | "right".
Chooser = Callable[[Turn, np.random.Generator], str]


@cache
def _agent(sha256: str) -> QTableOpponent:
    info = next(i for i in shipped_artefacts(role="p1") if i.sha256 == sha256)
    return info.load()


@cache
def partner_of(opponent_sha256: str) -> ArtefactInfo:
    """The Non-TE P1 agent trained alongside a shipped opponent (same pair, same seed)."""
    opponent = next((i for i in shipped_artefacts() if i.sha256 == opponent_sha256), None)
    if opponent is None:
        raise LookupError(f"opponent {opponent_sha256[:12]} is not a shipped artefact")
    return next(
        i
        for i in shipped_artefacts(role="p1")
        if i.pair == opponent.pair and i.seed == opponent.seed
    )


@cache
def _single_agent() -> ArtefactInfo:
    """The one Non-TE P1 agent that faces every opponent: seed 0 of the Non-TE pair."""
    return next(i for i in shipped_artefacts("non_te", role="p1") if i.pair == "non_te-non_te")


def _play_agent(info: ArtefactInfo, turn: Turn, rng: np.random.Generator) -> str:
    return _agent(info.sha256).decide(turn.objective, turn.own_path, turn.other_path, rng).action


def _matched(turn: Turn, rng: np.random.Generator) -> str:
    if turn.opponent_sha256 is None or turn.opponent_sha256 == "random":  # practice
        return _play_agent(_single_agent(), turn, rng)
    return _play_agent(partner_of(turn.opponent_sha256), turn, rng)


def _typed(agent_type: str) -> Chooser:
    """The P1 agent of a type trained against the block's opponent (:mod:`agents.p1_types`);
    in practice (random opponent) the one against the Non-TE pair's seed 0."""

    def choose(turn: Turn, rng: np.random.Generator) -> str:
        from agents.p1_types import p1_policy

        sha = turn.opponent_sha256
        if sha is None or sha == "random":
            sha = _practice_opponent()
        agent = p1_policy(agent_type, sha)
        return agent.decide(turn.objective, turn.own_path, turn.other_path, rng).action

    return choose


@cache
def _practice_opponent() -> str:
    return next(i for i in shipped_artefacts("non_te") if i.pair == "non_te-non_te").sha256


def artefact_policy(path: str) -> Policy:
    """A P1 artefact file (a trained Q-table) playing the participant's seat in every block."""
    from agents.p1_types import load_p1_artefact

    agent = load_p1_artefact(path)

    def choose(turn: Turn, rng: np.random.Generator) -> str:
        return agent.decide(turn.objective, turn.own_path, turn.other_path, rng).action

    return Policy(f"artefact:{agent.sha256[:12]}", f"the P1 artefact {path}", choose)


def _one_agent(turn: Turn, rng: np.random.Generator) -> str:
    return _play_agent(_single_agent(), turn, rng)


def _random(turn: Turn, rng: np.random.Generator) -> str:
    objective_index(turn.objective)
    return ACTIONS[int(rng.integers(3))]


def _pure_sf(turn: Turn, rng: np.random.Generator) -> str:
    a = pure_sf(
        turn.own_path[-1], turn.other_path[-1], objective_index(turn.objective), True,
        rng.random(),
    )  # fmt: skip
    return ACTIONS[a]


#: A person at the keyboard: the single Non-TE agent's choice, but one key in ten is a slip.
HUMAN_SLIP = 0.1


def _human(turn: Turn, rng: np.random.Generator) -> str:
    if rng.random() < HUMAN_SLIP:
        return _random(turn, rng)
    return _one_agent(turn, rng)


@dataclass(frozen=True)
class Policy:
    name: str
    description: str
    choose: Chooser
    timing: Timing = Timing()
    needs_opponent: bool = False  # must be told each block's artefact (admin API)


POLICIES: dict[str, Policy] = {
    p.name: p
    for p in (
        Policy(
            "non_te",
            "the Non-TE P1 agent co-trained with the opponent faced (the paper's design)",
            _matched,
            needs_opponent=True,
        ),
        Policy(
            "pos_te",
            "the Pos-TE P1 agent trained against the opponent faced (agents/p1_types.py)",
            _typed("pos_te"),
            needs_opponent=True,
        ),
        Policy(
            "neg_te",
            "the Neg-TE P1 agent trained against the opponent faced (agents/p1_types.py)",
            _typed("neg_te"),
            needs_opponent=True,
        ),
        Policy("non_te_one", "one Non-TE P1 agent (of the Non-TE pair) against all", _one_agent),
        Policy(
            "human",
            "a person at the keyboard: the single Non-TE agent with slips, slower, sometimes late",
            _human,
            Timing(mu_ms=650.0, sigma_ms=150.0, tau_ms=600.0, timeout_share=0.04, late_press=True),
        ),
        Policy("random", "uniformly random keys", _random),
        Policy("pure_sf", "the Pure-SF baseline: reacts to where the opponent is now", _pure_sf),
    )
}


def survey_answers(
    items: Sequence[str], success_rate: float, leaning: float, rng: np.random.Generator
) -> dict[str, int]:
    """Likert answers (1..5) about one opponent: the better the block went, the higher, plus this
    participant's own leaning and item noise."""
    latent = 3.0 + 3.0 * (success_rate - 0.5) + leaning
    return {item: int(np.clip(np.rint(latent + rng.normal(0.0, 0.8)), 1, 5)) for item in items}
