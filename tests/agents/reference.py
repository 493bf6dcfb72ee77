"""A slow, plain reading of SPEC §2 to check the compiled kernel against.

Q-tables are dicts keyed by (objective, turn, own window, opponent window); P− is computed from
its definition, by averaging over every reachable opponent window (missing entries count as 0).
It draws from the kernel's random stream in the same order, so both must agree exactly.
"""

from __future__ import annotations

import numpy as np

from agents import kernel, rules
from agents.baselines import IPK_KNOWLEDGE, informed_sf, pure_sf
from agents.history import history_index, window_of
from agents.te import LOG2_3, entropy_bits, softmax


def self_play(kinds, bonuses, phis, seed_state, episodes, horizon, history=5, alpha=0.8, gamma=0.8):
    """Train one pair; returns the two Q dicts and per-episode (objectives, met)."""
    index = history_index(history)
    q = [{}, {}]
    rng = np.array([seed_state], dtype=np.uint64)
    log = []

    def row(i, key):
        return q[i].setdefault(key, np.zeros(3))

    def marginal(i, objective, t, own):
        rows = [q[i].get((objective, t, own, o), np.zeros(3)) for o in index.windows[t]]
        return np.mean(rows, axis=0)

    with np.errstate(over="ignore"):
        draw = lambda: kernel.uniform(rng, 0)  # noqa: E731
        for episode in range(episodes):
            eps = max(1.0 - episode / horizon, 0.0) if horizon else 0.0
            objective, path, phi = [0, 0], [None, None], [0.0, 0.0]
            for i in range(2):
                objective[i] = 1 if draw() < 0.5 else 0
                path[i] = (min(int(draw() * 5), 4),)
                phi[i] = phis[i]
                if bonuses[i] == kernel.MIXED_TE_BONUS:
                    phi[i] = kernel.MIXED_PHIS[min(int(draw() * 3), 2)]
            for t in range(rules.TURNS):
                keys, actions, extra = [None, None], [0, 0], [0.0, 0.0]
                for i in range(2):
                    j = 1 - i
                    own, other = path[i][-1], path[j][-1]
                    if kinds[i] == kernel.LEARNER:
                        w_own, w_other = window_of(path[i], history), window_of(path[j], history)
                        keys[i] = (objective[i], t, w_own, w_other)
                        values = row(i, keys[i]).copy()
                        p_plus = softmax(values)
                        h_plus = entropy_bits(p_plus)
                        h_minus = entropy_bits(softmax(marginal(i, objective[i], t, w_own)))
                        if draw() < eps:
                            actions[i] = min(int(draw() * 3), 2)
                        else:
                            u = draw()
                            actions[i] = (
                                0 if u < p_plus[0] else 1 if u < p_plus[0] + p_plus[1] else 2
                            )
                        if bonuses[i] == kernel.ENTROPY_PENALTY:
                            extra[i] = -phi[i] * h_plus / LOG2_3
                        elif bonuses[i] == kernel.FLAT_TE_BONUS:
                            extra[i] = phi[i] * (LOG2_3 - h_plus) / LOG2_3
                        else:
                            extra[i] = phi[i] * (h_minus - h_plus) / LOG2_3
                    elif kinds[i] == kernel.RANDOM:
                        actions[i] = min(int(draw() * 3), 2)
                    elif kinds[i] == kernel.PURE_SF:
                        actions[i] = pure_sf(own, other, objective[i], draw())
                    else:
                        knowledge = IPK_KNOWLEDGE if kinds[i] == kernel.IPK_SF else 1.0
                        u = (draw(), draw(), draw(), draw())
                        actions[i] = informed_sf(
                            own, other, objective[i], objective[j], knowledge, *u
                        )
                for i in range(2):
                    path[i] = (*path[i], rules.next_column(path[i][-1], actions[i]))
                did_meet = path[0][-1] == path[1][-1]
                for i in range(2):
                    if keys[i] is None:
                        continue
                    j = 1 - i
                    target = extra[i]
                    if t == rules.TURNS - 1:
                        target += 10.0 if rules.succeeded(objective[i], did_meet) else -10.0
                    else:
                        nxt = (objective[i], t + 1, window_of(path[i], history),
                               window_of(path[j], history))  # fmt: skip
                        target += gamma * q[i].get(nxt, np.zeros(3)).max()
                    values = row(i, keys[i])
                    values[actions[i]] = (1 - alpha) * values[actions[i]] + alpha * target
            log.append((tuple(objective), did_meet))
    return q, log
