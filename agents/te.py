"""Policies and transfer entropy from a Q-table row (SPEC §2; paper eqs. get_te, margin_Q).

These functions are registered with numba (``register_jitable``): the training kernel compiles
the very same source, and the server's opponent loader calls it as plain Python.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

LOG2_3 = math.log2(3.0)  # the largest possible TE with three actions, in bits
#: Readings of P−, the policy without the opponent (`--te-marginal`, docs/reproduction.md):
#: "reachable" (SPEC §2): Q averaged over the opponent histories reachable at that turn;
#: "all" (the paper's eq. margin_Q read literally): the sum over them divided by m = every
#: possible observation of n + 1 columns, 5^(n+1), unreachable ones counting as 0 as in a
#: sparse table; "flat": P− uniform, TE = log2 3 − H(P+).
TE_MARGINALS = ("reachable", "all", "flat")


def softmax(q):
    """Action probabilities of the softmax policy (temperature 1)."""
    top = q.max()
    e = np.exp(q - top)
    return e / e.sum()


def entropy_bits(p):
    h = 0.0
    for v in p:
        if v > 0.0:
            h -= v * math.log2(v)
    return h


def transfer_entropy(q_row, q_marginal_row):
    """TE = H(P−) − H(P+) in bits, and both entropies.

    ``q_row`` is Q(s_own, o_opp, ·), giving P+; ``q_marginal_row`` is Q(s_own, o, ·) summed
    over the opponent histories o and divided by their number m (``HistoryIndex.marginal_counts``),
    giving P−.
    """
    h_plus = entropy_bits(softmax(q_row))
    h_minus = entropy_bits(softmax(q_marginal_row))
    return h_minus - h_plus, h_plus, h_minus


# Registered with numba by a call rather than the decorator: mutmut skips decorated functions,
# and these are the ones worth mutating (docs/testing.md).
register_jitable(softmax)
register_jitable(entropy_bits)
register_jitable(transfer_entropy)
