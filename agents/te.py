"""Policies and transfer entropy from a Q-table row (SPEC §2; paper eqs. get_te, margin_Q).

These functions are registered with numba (``register_jitable``): the training kernel compiles
the very same source, and the server's opponent loader calls it as plain Python.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

LOG2_3 = math.log2(3.0)  # the largest possible TE with three actions, in bits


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

    ``q_row`` is Q(s_own, o_opp, ·), giving P+; ``q_marginal_row`` is the mean of Q(s_own, o, ·)
    over all reachable opponent histories o, giving P−.
    """
    h_plus = entropy_bits(softmax(q_row))
    h_minus = entropy_bits(softmax(q_marginal_row))
    return h_minus - h_plus, h_plus, h_minus


# Registered with numba by a call rather than the decorator: mutmut skips decorated functions,
# and these are the ones worth mutating (docs/testing.md).
register_jitable(softmax)
register_jitable(entropy_bits)
register_jitable(transfer_entropy)
