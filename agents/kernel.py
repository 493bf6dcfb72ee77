"""The compiled inner loop: many independent self-play runs of the corridor dilemma at once.

One call plays ``n_episodes`` episodes of every run it is given (a run = one (P1, P2) pair and
one seed). It releases the GIL, so the driver spreads runs over the cores with threads (a
plain function compiles in half the time of a ``prange`` one). All state a run needs between
calls lives in the arrays it is given (Q-tables, marginal sums, RNG state), so the driver can
call it in chunks, report progress between them and get bit-identical results whatever the
chunking.

Learning follows SPEC §2: softmax policy with ε-greedy on top during training, Q-learning with
α and γ, game reward ±10 on turn 5, plus φ·TE/log2(3) (or −φ·H(P+) for the entropy-only
ablation) for every action. TE's P− is the policy of Q summed over the reachable opponent
histories and divided by ``marginal_m[t]``: their number (SPEC), or every possible window,
5^(n+1) (`--te-marginal all`, the paper's margin_Q read literally); or, with
``flat_marginal``, uniform: TE = log2(3) − H(P+) (`--te-marginal flat`, docs/reproduction.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.extending import register_jitable

from agents.baselines import IPK_KNOWLEDGE, informed_sf, pure_sf
from agents.rules import TURNS, met, next_column, succeeded
from agents.te import LOG2_3, transfer_entropy

# Agent kinds
LEARNER, RANDOM, PURE_SF, IPK_SF, PK_SF = 0, 1, 2, 3, 4
# Extra reward of a learner
TE_BONUS, MIXED_TE_BONUS, ENTROPY_PENALTY = 0, 1, 2
#: φ values a Mixed-TE agent draws from, one per episode (Appendix D).
MIXED_PHIS = (0.0, 10.0, -10.0)
#: Game reward on turn 5 for success (and its negative for failure).
WIN_REWARD = 10.0

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@register_jitable
def uniform(state, r):
    """Next uniform draw in [0, 1) of run r's stream (splitmix64; portable and seedable)."""
    z = state[r] + _GOLDEN
    state[r] = z
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@register_jitable
def _sample(p, u):
    if u < p[0]:
        return 0
    if u < p[0] + p[1]:
        return 1
    return 2


@njit(nogil=True, cache=True)
def play(
    q, msum, rng, kind, bonus, phi, learns,
    first_episode, n_episodes, horizon, alpha, gamma, flat_marginal, sf_walls,
    q_offset, m_offset, sizes, marginal_m, successor, successor_offset, start_id,
    log_objective, log_met, log_te, log_h_plus, log_h_minus,
):  # fmt: skip
    """Play ``n_episodes`` of each run r; log per episode objectives, outcome and mean TE.

    q, msum: (R, 2, ·) float64 Q-tables and their sums over opponent windows, updated in place.
    rng: (R,) uint64 stream states. kind, bonus, learns: (R, 2) ints; phi: (R, 2) float64.
    ε for episode e is max(1 − e / horizon, 0); horizon 0 means ε = 0 (evaluation).
    marginal_m: (TURNS,) the m P−'s sum is divided by per turn. flat_marginal: hold P− uniform
    in TE (reward and log) instead. sf_walls: the baselines' predicted columns are clamped at
    the walls (agents.baselines).
    """
    n_runs = q.shape[0]
    for r in range(n_runs):
        window = np.zeros(2, np.int64)
        column = np.zeros(2, np.int64)
        objective = np.zeros(2, np.int64)
        action = np.zeros(2, np.int64)
        row_start = np.zeros(2, np.int64)
        m_start = np.zeros(2, np.int64)
        extra = np.zeros(2)
        episode_phi = np.zeros(2)
        te_sum = np.zeros(2)
        hp_sum = np.zeros(2)
        hm_sum = np.zeros(2)
        for e in range(n_episodes):
            episode = first_episode + e
            eps = 0.0
            if horizon > 0:
                eps = max(1.0 - episode / horizon, 0.0)
            for i in range(2):
                objective[i] = 1 if uniform(rng, r) < 0.5 else 0
                column[i] = min(int(uniform(rng, r) * 5), 4)
                window[i] = start_id[column[i]]
                episode_phi[i] = phi[r, i]
                if bonus[r, i] == MIXED_TE_BONUS:
                    episode_phi[i] = MIXED_PHIS[min(int(uniform(rng, r) * 3), 2)]
                te_sum[i] = 0.0
                hp_sum[i] = 0.0
                hm_sum[i] = 0.0
            for t in range(TURNS):
                w = sizes[t]
                for i in range(2):
                    j = 1 - i
                    k = kind[r, i]
                    if k == LEARNER:
                        block = objective[i] * TURNS + t
                        start = q_offset[block] + (window[i] * w + window[j]) * 3
                        mstart = m_offset[block] + window[i] * 3
                        row = q[r, i, start : start + 3]
                        te, h_plus, h_minus = transfer_entropy(
                            row, msum[r, i, mstart : mstart + 3] / marginal_m[t]
                        )
                        if flat_marginal:
                            te, h_minus = LOG2_3 - h_plus, LOG2_3
                        if uniform(rng, r) < eps:
                            action[i] = min(int(uniform(rng, r) * 3), 2)
                        else:
                            top = row.max()
                            p = np.exp(row - top)
                            p /= p.sum()
                            action[i] = _sample(p, uniform(rng, r))
                        row_start[i] = start
                        m_start[i] = mstart
                        if bonus[r, i] == ENTROPY_PENALTY:
                            extra[i] = -episode_phi[i] * h_plus
                        else:
                            extra[i] = episode_phi[i] * te / LOG2_3
                        te_sum[i] += te
                        hp_sum[i] += h_plus
                        hm_sum[i] += h_minus
                    elif k == RANDOM:
                        action[i] = min(int(uniform(rng, r) * 3), 2)
                    elif k == PURE_SF:
                        action[i] = pure_sf(
                            column[i], column[j], objective[i], sf_walls, uniform(rng, r)
                        )
                    else:
                        knowledge = IPK_KNOWLEDGE if k == IPK_SF else 1.0
                        action[i] = informed_sf(
                            column[i], column[j], objective[i], objective[j], knowledge, sf_walls,
                            uniform(rng, r), uniform(rng, r), uniform(rng, r), uniform(rng, r),
                        )  # fmt: skip
                for i in range(2):
                    column[i] = next_column(column[i], action[i])
                last = t == TURNS - 1
                if not last:
                    for i in range(2):
                        window[i] = successor[successor_offset[t] + window[i], column[i]]
                did_meet = met(column[0], column[1])
                for i in range(2):
                    if kind[r, i] != LEARNER or learns[r, i] == 0:
                        continue
                    j = 1 - i
                    reward = extra[i]
                    target = reward
                    if last:
                        target += WIN_REWARD if succeeded(objective[i], did_meet) else -WIN_REWARD
                    else:
                        nxt = q_offset[objective[i] * TURNS + t + 1]
                        nxt += (window[i] * sizes[t + 1] + window[j]) * 3
                        target += gamma * q[r, i, nxt : nxt + 3].max()
                    a = action[i]
                    old = q[r, i, row_start[i] + a]
                    new = (1.0 - alpha) * old + alpha * target
                    q[r, i, row_start[i] + a] = new
                    msum[r, i, m_start[i] + a] += new - old
            for i in range(2):
                log_objective[r, e, i] = objective[i]
                log_te[r, e, i] = te_sum[i] / TURNS
                log_h_plus[r, e, i] = hp_sum[i] / TURNS
                log_h_minus[r, e, i] = hm_sum[i] / TURNS
            log_met[r, e] = did_meet
