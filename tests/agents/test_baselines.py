"""Social-force baselines (paper eqs. pureSF, IPKSF) on hand-worked positions."""

import numpy as np
import pytest

from agents.baselines import IPK_KNOWLEDGE, informed_sf, pure_sf
from agents.rules import MEET, PASS

LEFT, STRAIGHT, RIGHT = 0, 1, 2
WALLS = True  # predicted columns clamped at the walls, as SPEC plays them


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
    assert _choices(pure_sf, own, other, objective, WALLS) == expected


def test_ties_are_broken_uniformly():
    rng = np.random.default_rng(0)
    picks = [pure_sf(2, 2, PASS, WALLS, rng.random()) for _ in range(4000)]
    assert np.mean(np.array(picks) == LEFT) == pytest.approx(0.5, abs=0.03)


def test_perfect_knowledge_predicts_a_pure_sf_opponent():
    # The opponent (at 3, wants to meet us at 1) will step left to 2; PK-SF meeting goes to 2.
    for draws in np.random.default_rng(1).random((50, 4)):
        assert informed_sf(1, 3, MEET, MEET, 1.0, WALLS, *draws) == RIGHT
    # Passing instead, PK-SF moves away from column 2.
    assert {
        informed_sf(1, 3, PASS, MEET, 1.0, WALLS, *d)
        for d in np.random.default_rng(2).random((50, 4))
    } == {LEFT}


@pytest.mark.parametrize(
    ("own", "other", "objective", "other_objective", "informed", "pure"),
    [
        # Both meet, a column apart: the opponent steps onto our column 1, so PK-SF stays;
        # Pure-SF steps to where the opponent is now.
        (1, 2, MEET, MEET, {STRAIGHT}, {RIGHT}),
        # The same at the right wall: PK-SF stays at 4 (straight, or right clamped).
        (4, 3, MEET, MEET, {STRAIGHT, RIGHT}, {LEFT}),
        # The opponent passes us on our column: it side-steps, left or right at random (its own
        # tie), and PK-SF meeting it follows the side it predicts; Pure-SF stays.
        (2, 2, MEET, PASS, {LEFT, RIGHT}, {STRAIGHT}),
        # Both pass on column 0: the opponent steps right to 1, so PK-SF keeps to 0 (left is
        # clamped); Pure-SF steps right, away from where the opponent is now.
        (0, 0, PASS, PASS, {LEFT, STRAIGHT}, {RIGHT}),
        # We pass an opponent at 3 that meets us at 4: it comes to 4, so PK-SF leaves for 3.
        (4, 3, PASS, MEET, {LEFT}, {STRAIGHT, RIGHT}),
    ],
)
def test_perfect_knowledge_acts_on_the_predicted_column(
    own, other, objective, other_objective, informed, pure
):
    told = {informed_sf(own, other, objective, other_objective, 1.0, WALLS, 0.0, *d)
            for d in np.random.default_rng(4).random((40, 3))}  # fmt: skip
    assert told == informed
    assert _choices(pure_sf, own, other, objective, WALLS) == pure


def _informed_choices(own, other, objective, other_objective, knowledge, walls=WALLS, n=20_000):
    rng = np.random.default_rng(5)
    return np.array([informed_sf(own, other, objective, other_objective, knowledge, walls, *u)
                     for u in rng.random((n, 4))])  # fmt: skip


def test_imperfect_knowledge_is_told_four_times_in_five():
    """At (1, 2), both meeting, a told IPK-SF stays (the opponent comes to 1). Guessing over
    columns 1, 2, 3, it stays only for a guess of 1. So P(straight) = 0.8 + 0.2 / 3."""
    actions = _informed_choices(1, 2, MEET, MEET, IPK_KNOWLEDGE)
    assert np.mean(actions == STRAIGHT) == pytest.approx(0.8 + 0.2 / 3, abs=0.01)  # 4 SE
    assert set(actions) == {STRAIGHT, RIGHT}


def test_the_guess_is_uniform_over_the_columns_the_opponent_can_reach():
    """Meeting an opponent on column 0, never told: it can reach 0 or 1, one time in two each.
    A guess of 1 sends IPK-SF right; a guess of 0 keeps it at 0. P(right) = 1/2, where a move
    drawn uniformly and clamped at the wall would predict 0 two times in three (P = 1/3)."""
    actions = _informed_choices(0, 0, MEET, PASS, 0.0)
    assert np.mean(actions == RIGHT) == pytest.approx(0.5, abs=0.014)  # 4 SE
    assert set(actions) == {LEFT, STRAIGHT, RIGHT}


@pytest.mark.parametrize(
    ("own", "other", "objective", "walls", "expected"),
    [
        # Passing an opponent on our wall column: clamped, left keeps us on it (distance 0), so
        # only right gets away; read literally, left "leads" to −1, as far as right's 1: a tie.
        (0, 0, PASS, True, {RIGHT}),
        (0, 0, PASS, False, {LEFT, RIGHT}),
        (4, 4, PASS, False, {LEFT, RIGHT}),
        # Meeting beside the wall: clamped, left and straight both stay on 0; literally only
        # straight does (left would be −1).
        (0, 0, MEET, True, {LEFT, STRAIGHT}),
        (0, 0, MEET, False, {STRAIGHT}),
        # Away from the walls both readings agree.
        (2, 2, PASS, False, {LEFT, RIGHT}),
        (1, 3, MEET, False, {RIGHT}),
    ],
)
def test_pure_sf_read_literally_predicts_its_column_through_the_wall(
    own, other, objective, walls, expected
):
    assert _choices(pure_sf, own, other, objective, walls) == expected


def test_the_literal_guess_is_one_of_the_three_moves_unclamped():
    """Meeting an opponent on column 0, never told, read literally: it guesses −1, 0 or 1, one
    time in three each, and its own moves "lead" to −1, 0, 1, so each guess has its own move:
    left, straight, right a third each. Clamped, the guess is 0 or 1 (test above)."""
    actions = _informed_choices(0, 0, MEET, PASS, 0.0, walls=False)
    assert np.mean(actions == RIGHT) == pytest.approx(1 / 3, abs=0.014)  # 4 SE
    assert np.mean(actions == LEFT) == pytest.approx(1 / 3, abs=0.014)
