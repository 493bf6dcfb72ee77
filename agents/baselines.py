"""Social-force baselines (paper §4.1, eqs. pureSF and IPKSF), as jitable integer functions.

Each takes the uniform draws it needs as arguments, so the same source serves the compiled
kernel and plain Python. Ties between actions are broken uniformly at random.
"""

from __future__ import annotations

from numba.extending import register_jitable

from agents.rules import LEFT, MEET, RIGHT, next_column

#: Chance per step that IPK-SF is told its opponent's objective (otherwise it guesses).
IPK_KNOWLEDGE = 0.8


def _toward(own_x, target_x, objective, u):
    """Action minimising (meet) or maximising (pass) |x_self(t+1) − target|, ties at random."""
    sign = -1 if objective == MEET else 1
    best = -1000
    n_best = 0
    for a in range(3):
        score = sign * abs(next_column(own_x, a) - target_x)
        if score > best:
            best = score
            n_best = 1
        elif score == best:
            n_best += 1
    pick = min(int(u * n_best), n_best - 1)
    for a in range(3):
        if sign * abs(next_column(own_x, a) - target_x) == best:
            if pick == 0:
                return a
            pick -= 1
    return 1


def pure_sf(own_x, other_x, objective, u_tie):
    """Pure-SF: react to where the opponent is now."""
    return _toward(own_x, other_x, objective, u_tie)


def informed_sf(
    own_x, other_x, objective, other_objective, knowledge, u_know, u_guess, u_other, u_tie
):
    """IPK-SF (knowledge 0.8) and PK-SF (knowledge 1): predict the opponent's next column.

    Told the opponent's objective, it assumes the opponent plays Pure-SF; otherwise it guesses
    the opponent's next column uniformly among those it can reach (two beside a wall, else
    three: SPEC's "uniform guess of that column"). It then meets or avoids that column.
    """
    if u_know < knowledge:
        predicted = next_column(other_x, pure_sf(other_x, own_x, other_objective, u_other))
    else:
        lowest = next_column(other_x, LEFT)
        reachable = next_column(other_x, RIGHT) - lowest + 1
        predicted = lowest + min(int(u_guess * reachable), reachable - 1)
    return _toward(own_x, predicted, objective, u_tie)


# Registered with numba by a call rather than the decorator: mutmut skips decorated functions,
# and these are the ones worth mutating (docs/testing.md).
register_jitable(_toward)
register_jitable(pure_sf)
register_jitable(informed_sf)
