"""Social-force baselines (paper eqs. pureSF, IPKSF) on hand-worked positions."""

import numpy as np
import pytest

from agents.baselines import informed_sf, pure_sf
from agents.rules import MEET, PASS, next_column

LEFT, STRAIGHT, RIGHT = 0, 1, 2


def _choices(fn, *args, draws=600):
    return {fn(*args, u) for u in np.linspace(0, 1, draws, endpoint=False)}


@pytest.mark.parametrize(
    ("own", "other", "objective", "expected"),
    [
        (0, 3, MEET, {RIGHT}),  # step toward the opponent's column
        (3, 0, MEET, {LEFT}),
        (2, 2, MEET, {STRAIGHT}),
        (2, 2, PASS, {LEFT, RIGHT}),  # both sides are as far: a tie, broken at random
        (1, 3, PASS, {LEFT}),
        (0, 3, PASS, {LEFT, STRAIGHT}),  # at the wall, left is clamped to straight
        (4, 4, MEET, {STRAIGHT, RIGHT}),
    ],
)
def test_pure_sf_meets_or_avoids_the_current_column(own, other, objective, expected):
    assert _choices(pure_sf, own, other, objective) == expected


def test_ties_are_broken_uniformly():
    rng = np.random.default_rng(0)
    picks = [pure_sf(2, 2, PASS, rng.random()) for _ in range(4000)]
    assert np.mean(np.array(picks) == LEFT) == pytest.approx(0.5, abs=0.03)


def test_perfect_knowledge_predicts_a_pure_sf_opponent():
    # The opponent (at 3, wants to meet us at 1) will step left to 2; PK-SF meeting goes to 2.
    for draws in np.random.default_rng(1).random((50, 4)):
        assert informed_sf(1, 3, MEET, MEET, 1.0, *draws) == RIGHT
    # Passing instead, PK-SF moves away from column 2.
    assert {
        informed_sf(1, 3, PASS, MEET, 1.0, *d) for d in np.random.default_rng(2).random((50, 4))
    } == {LEFT}


def test_imperfect_knowledge_guesses_one_time_in_five():
    # Opponent at 2 passing us at 2: Pure-SF would side-step; a guess is any of its 3 moves.
    rng = np.random.default_rng(3)
    told = guessed = 0
    for _ in range(5000):
        u_know, u_guess, u_other, u_tie = rng.random(4)
        informed = u_know < 0.8
        told += informed
        guessed += not informed
        a = informed_sf(0, 2, MEET, PASS, 0.8, u_know, u_guess, u_other, u_tie)
        if not informed:
            predicted = next_column(2, min(int(u_guess * 3), 2))
            assert abs(next_column(0, a) - predicted) == min(
                abs(next_column(0, b) - predicted) for b in range(3)
            )
    assert told / 5000 == pytest.approx(0.8, abs=0.02)
