"""A slow, plain reading of SPEC §2 to check the compiled kernel against.

It shares nothing with the code under test but the random stream (``kernel.uniform``) and the
names of agent kinds: the rules, softmax, entropies, P− (the mean of Q over every reachable
opponent window, or over every window of n + 1 columns for the "all" reading, missing entries
counting as 0), the rewards and the social-force baselines are
written out again here, so a mistake in ``agents/`` cannot hide in a helper both share.
Q-tables are dicts keyed by (objective, turn, own window, opponent window). It draws from the
kernel's stream in the kernel's order, so both must agree exactly.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import cache

import numpy as np

from agents import kernel

COLUMNS, TURNS, MEET = 5, 5, 1
LOG2_3 = math.log2(3)
MIXED_PHIS = (0.0, 10.0, -10.0)


def column_after(x, action):
    return min(max(x + action - 1, 0), COLUMNS - 1)


def window(path, n):
    padded = (path[0],) * max(0, n + 1 - len(path)) + tuple(path)
    return padded[-(n + 1) :]


@cache
def reachable_windows(t, n):
    """Every window an opponent can show at turn t: all start columns and t moves."""
    found = set()
    for start in range(COLUMNS):
        for moves in itertools.product(range(3), repeat=t):
            path = [start]
            for a in moves:
                path.append(column_after(path[-1], a))
            found.add(window(path, n))
    return sorted(found)


@cache
def every_window(n):
    """Every window of n + 1 columns, reachable or not: the "all" reading's m observations."""
    return tuple(itertools.product(range(COLUMNS), repeat=n + 1))


def softmax(q):
    e = [math.exp(v - max(q)) for v in q]
    return [v / sum(e) for v in e]


def entropy(p):
    return -sum(v * math.log2(v) for v in p if v > 0)


def lead(x, action, walls):
    """The column a move is predicted to lead to: clamped (walls), or x + move literally."""
    return column_after(x, action) if walls else x + action - 1


def social_force(own, target, objective, u, walls=True):
    """Meet: step to the column nearest ``target``; pass: farthest; ties uniform via u."""
    gaps = [abs(lead(own, a, walls) - target) for a in range(3)]
    best = min(gaps) if objective == MEET else max(gaps)
    ties = [a for a in range(3) if gaps[a] == best]
    return ties[min(int(u * len(ties)), len(ties) - 1)]


def informed_social_force(own, other, objective, other_objective, knowledge, u, walls=True):
    """IPK-SF / PK-SF: u = (told?, guess, opponent's tie, own tie)."""
    if u[0] < knowledge:
        move = social_force(other, own, other_objective, u[2], walls)
        predicted = lead(other, move, walls)
    else:
        reachable = sorted({lead(other, a, walls) for a in range(3)})
        predicted = reachable[min(int(u[1] * len(reachable)), len(reachable) - 1)]
    return social_force(own, predicted, objective, u[3], walls)


@dataclass
class Phase:
    """Per episode: objectives, met, and each seat's mean over turns of TE, H(P+), H(P−)."""

    objective: list = field(default_factory=list)
    met: list = field(default_factory=list)
    te: list = field(default_factory=list)
    h_plus: list = field(default_factory=list)
    h_minus: list = field(default_factory=list)


def self_play(kinds, bonuses, phis, seed_state, episodes, eval_episodes, horizon, history=5,
              marginal="reachable", sf_walls=True, alpha=0.8, gamma=0.8):  # fmt: skip
    """Train one pair, then evaluate it (ε = 0, no learning); returns Q dicts and both phases.

    ``marginal``: P− over the reachable opponent windows, over "all" windows, or "flat".
    ``sf_walls``: the baselines' predicted columns clamped at the walls, or not."""
    q = [{}, {}]
    rng = np.array([seed_state], dtype=np.uint64)

    def draw():
        with np.errstate(over="ignore"):
            return kernel.uniform(rng, 0)

    def values(i, key):
        return q[i].get(key, np.zeros(3))

    def episode(eps, learn, log):
        objective, path, phi = [0, 0], [None, None], [0.0, 0.0]
        for i in range(2):
            objective[i] = 1 if draw() < 0.5 else 0
            path[i] = (min(int(draw() * 5), 4),)
            phi[i] = phis[i]
            if bonuses[i] == kernel.MIXED_TE_BONUS:
                phi[i] = MIXED_PHIS[min(int(draw() * 3), 2)]
        sums = np.zeros((3, 2))  # TE, H(P+), H(P−) summed over turns, per seat
        for t in range(TURNS):
            keys, actions, extra = [None, None], [0, 0], [0.0, 0.0]
            for i in range(2):
                j = 1 - i
                own, other = path[i][-1], path[j][-1]
                if kinds[i] == kernel.LEARNER:
                    mine = window(path[i], history)
                    keys[i] = (objective[i], t, mine, window(path[j], history))
                    p_plus = softmax(list(values(i, keys[i])))
                    others = (every_window(history) if marginal == "all"
                              else reachable_windows(t, history))  # fmt: skip
                    q_minus = sum(values(i, (objective[i], t, mine, o)) for o in others)
                    h_plus = entropy(p_plus)
                    h_minus = (LOG2_3 if marginal == "flat"
                               else entropy(softmax(list(q_minus / len(others)))))  # fmt: skip
                    te = h_minus - h_plus
                    sums[:, i] += te, h_plus, h_minus
                    if draw() < eps:
                        actions[i] = min(int(draw() * 3), 2)
                    else:
                        u = draw()
                        actions[i] = 0 if u < p_plus[0] else 1 if u < p_plus[0] + p_plus[1] else 2
                    if bonuses[i] == kernel.ENTROPY_PENALTY:
                        extra[i] = -phi[i] * h_plus  # Appendix E, as SPEC writes it
                    else:
                        extra[i] = phi[i] * te / LOG2_3
                elif kinds[i] == kernel.RANDOM:
                    actions[i] = min(int(draw() * 3), 2)
                elif kinds[i] == kernel.PURE_SF:
                    actions[i] = social_force(own, other, objective[i], draw(), sf_walls)
                else:
                    knowledge = 0.8 if kinds[i] == kernel.IPK_SF else 1.0
                    u = (draw(), draw(), draw(), draw())
                    actions[i] = informed_social_force(
                        own, other, objective[i], objective[j], knowledge, u, sf_walls
                    )
            for i in range(2):
                path[i] = (*path[i], column_after(path[i][-1], actions[i]))
            did_meet = path[0][-1] == path[1][-1]
            for i in range(2):
                if keys[i] is None or not learn:
                    continue
                j = 1 - i
                target = extra[i]
                if t == TURNS - 1:
                    target += 10.0 if (objective[i] == MEET) == did_meet else -10.0
                else:
                    nxt = (objective[i], t + 1, window(path[i], history),
                           window(path[j], history))  # fmt: skip
                    target += gamma * values(i, nxt).max()
                row = q[i].setdefault(keys[i], np.zeros(3))
                row[actions[i]] = (1 - alpha) * row[actions[i]] + alpha * target
        log.objective.append(tuple(objective))
        log.met.append(did_meet)
        for name, s in zip(("te", "h_plus", "h_minus"), sums / TURNS, strict=True):
            getattr(log, name).append(tuple(s))

    training, evaluation = Phase(), Phase()
    for e in range(episodes):
        episode(max(1.0 - e / horizon, 0.0) if horizon else 0.0, True, training)
    for _ in range(eval_episodes):
        episode(0.0, False, evaluation)
    return q, training, evaluation
