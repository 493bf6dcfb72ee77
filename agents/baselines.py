"""Social-force baselines (paper §4.1, eqs. pureSF and IPKSF), as jitable integer functions.

Each takes the uniform draws it needs as arguments, so the same source serves the compiled
kernel and plain Python. Ties between actions are broken uniformly at random.

``walls``: a predicted column (the agent's own x_self(t+1), and IPK/PK-SF's x_op(t+1)) is where
the move would really lead, clamped at the walls (SPEC §2); or, False, x + move as the
equations read literally, which may lie off the corridor (−1 or 5). A move into a wall is
still clamped when it is played: only the prediction changes.
"""

from __future__ import annotations

from numba.extending import register_jitable

from agents.rules import LEFT, MEET, RIGHT, next_column

#: Chance per step that IPK-SF is told its opponent's objective (otherwise it guesses).
IPK_KNOWLEDGE = 0.8


def predicted_column(x, action, walls):
    """Where ``action`` from column x is predicted to lead: clamped at the walls, or not."""
    return next_column(x, action) if walls else x + action - 1


def _toward(own_x, target_x, objective, walls, u):
    """Action minimising (meet) or maximising (pass) |x_self(t+1) − target|, ties at random."""
    sign = -1 if objective == MEET else 1
    best = -1000
    n_best = 0
    for a in range(3):
        score = sign * abs(predicted_column(own_x, a, walls) - target_x)
        if score > best:
            best = score
            n_best = 1
        elif score == best:
            n_best += 1
    pick = min(int(u * n_best), n_best - 1)
    for a in range(3):
        if sign * abs(predicted_column(own_x, a, walls) - target_x) == best:
            if pick == 0:
                return a
            pick -= 1
    return 1


def pure_sf(own_x, other_x, objective, walls, u_tie):
    """Pure-SF: react to where the opponent is now."""
    return _toward(own_x, other_x, objective, walls, u_tie)


def informed_sf(
    own_x, other_x, objective, other_objective, knowledge, walls, u_know, u_guess, u_other, u_tie
):
    """IPK-SF (knowledge 0.8) and PK-SF (knowledge 1): predict the opponent's next column.

    Told the opponent's objective, it assumes the opponent plays Pure-SF; otherwise it guesses
    the opponent's next column uniformly among those it can reach (two beside a wall, else
    three: SPEC's "uniform guess of that column"; without walls, one of its three moves). It
    then meets or avoids that column.
    """
    if u_know < knowledge:
        move = pure_sf(other_x, own_x, other_objective, walls, u_other)
        predicted = predicted_column(other_x, move, walls)
    else:
        lowest = predicted_column(other_x, LEFT, walls)
        reachable = predicted_column(other_x, RIGHT, walls) - lowest + 1
        predicted = lowest + min(int(u_guess * reachable), reachable - 1)
    return _toward(own_x, predicted, objective, walls, u_tie)


# Registered with numba by a call rather than the decorator: mutmut skips decorated functions,
# and these are the ones worth mutating (docs/testing.md).
register_jitable(predicted_column)
register_jitable(_toward)
register_jitable(pure_sf)
register_jitable(informed_sf)
