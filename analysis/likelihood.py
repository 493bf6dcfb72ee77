"""The likelihood of a participant's moves under each agent type, without pandas (issue 32).

One implementation for :mod:`analysis.types` (the export's inference), the monitor's live view
(:mod:`server.services.live_types`) and the adaptive opponent (:mod:`server.play.adaptive`). A
move at turn t is scored in P1's state: the objective, the participant's columns before turns
1..t+1 (own path), the opponent's (other path); ``p = (1 − λ)·π(action) + λ/3``. Timed-out turns
are not the participant's choice and are not scored.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agents.rules import ACTIONS, OBJECTIVES, TURNS

LAPSE = 0.05


def moves_log_likelihood(
    policy,
    objective: str | None,
    participant_x: Sequence[int],
    opponent_x: Sequence[int],
    actions: Sequence[str],
    timed_out: Sequence[bool],
    lapse: float = LAPSE,
) -> float:
    """log P(a round's moves | a P1 policy; None: uniform keys), the objective mixed out (½ meet,
    ½ pass) when not known. ``participant_x``/``opponent_x``: the columns before turns 1..5."""
    objectives = [objective] if objective else list(OBJECTIVES)
    totals = []
    for goal in objectives:
        total = 0.0
        for t in range(TURNS):
            if timed_out[t]:
                continue
            if policy is None:
                p = 1.0 / 3.0
            else:
                probabilities = policy.probabilities(
                    goal, participant_x[: t + 1], opponent_x[: t + 1]
                )
                p = probabilities[ACTIONS.index(actions[t])]
            total += math.log((1.0 - lapse) * p + lapse / 3.0)
        totals.append(total)
    return logmeanexp(totals)


def logmeanexp(values: Sequence[float]) -> float:
    top = max(values)
    return top + math.log(sum(math.exp(v - top) for v in values) / len(values))


def type_policies(opponent_sha256: str) -> dict:
    """The P1 policy of each type (:data:`agents.p1_types.TYPES`) against a shipped opponent,
    None for ``random``; LookupError when the opponent has no P1 tables (not shipped)."""
    from agents.p1_types import TYPES, p1_policy

    return {t: None if t == "random" else p1_policy(t, opponent_sha256) for t in TYPES}


def posterior(log_likelihood) -> np.ndarray:
    """Posterior over hypotheses from summed log-likelihoods, uniform prior."""
    z = np.asarray(log_likelihood, float)
    w = np.exp(z - z.max(axis=-1, keepdims=True))
    return w / w.sum(axis=-1, keepdims=True)
