"""Transfer entropy from a Q-table (SPEC §2) on hand-computed cases."""

import math

import numpy as np
import pytest

from agents.te import LOG2_3, entropy_bits, softmax, transfer_entropy

BIG = 60.0  # softmax of (BIG, 0, 0) is one-hot to double precision


def test_uniform_policy_has_log2_3_bits():
    assert entropy_bits(softmax(np.zeros(3))) == pytest.approx(math.log2(3))


def test_opponent_history_deciding_the_action_gives_log2_3():
    # Three opponent histories, each making a different action certain: P+ is one-hot
    # (H = 0); averaged over them, Q is flat, so P− is uniform (H = log2 3).
    rows = BIG * np.eye(3)
    marginal = rows.mean(axis=0)
    for row in rows:
        te, h_plus, _h_minus = transfer_entropy(row, marginal)
        assert te == pytest.approx(LOG2_3, abs=1e-9)
        assert h_plus == pytest.approx(0.0, abs=1e-9)


def test_opponent_history_irrelevant_gives_zero():
    row = np.array([1.0, -2.0, 0.5])
    rows = np.tile(row, (4, 1))  # the same Q whatever the opponent did
    te, h_plus, h_minus = transfer_entropy(rows[0], rows.mean(axis=0))
    assert te == pytest.approx(0.0, abs=1e-12)
    assert h_plus == pytest.approx(h_minus)


def test_a_hand_computed_partial_case():
    # Q+ = (ln 2, 0, 0): P+ = (1/2, 1/4, 1/4), H+ = 1.5 bits; marginal flat: H− = log2 3.
    te, h_plus, _h_minus = transfer_entropy(np.array([math.log(2), 0.0, 0.0]), np.zeros(3))
    assert h_plus == pytest.approx(1.5)
    assert te == pytest.approx(math.log2(3) - 1.5)


def test_softmax_is_stable_for_large_values():
    p = softmax(np.array([1000.0, 999.0, -1000.0]))
    assert np.isfinite(p).all()
    assert p.sum() == pytest.approx(1.0)


def test_entropy_skips_impossible_actions():
    """0 · log 0 counts as 0 (an action with probability exactly 0 adds no uncertainty)."""
    assert entropy_bits(np.array([0.5, 0.5, 0.0])) == pytest.approx(1.0)
    assert entropy_bits(np.array([1.0, 0.0, 0.0])) == 0.0
