"""The corridor dilemma's rules (SPEC §1): pure functions, no I/O, no randomness.

Everything that needs a rule calls this module: the environment, the compiled training kernel
(the integer functions are registered with numba, so it inlines the same source) and the server.

Coordinates: columns x = 0..4 (left = toward x = 0), rows y = 0..10. P1 (the participant, blue)
starts on row 10 and moves up the screen (y − 1); P2 (the opponent, purple) starts on row 0.
"""

from __future__ import annotations

from dataclasses import dataclass

from numba.extending import register_jitable

ROWS = 11
COLUMNS = 5
TURNS = 5
MIDDLE_ROW = 5
START_ROW = {"p1": ROWS - 1, "p2": 0}
FORWARD = {"p1": -1, "p2": +1}

ACTIONS = ("left", "straight", "right")  # index = lateral move + 1
LEFT, STRAIGHT, RIGHT = 0, 1, 2
OBJECTIVES = ("pass", "meet")
PASS, MEET = 0, 1
OUTCOMES = ("pass", "meet")
CONDITIONS = ("collaboration", "competition")

#: Chance that two players who move at random meet (BSRM); passing is 1 − BSRM (BSRP).
RANDOM_MEET_RATE = 0.2


def next_column(x, action):
    """Column after a lateral move; a move into a wall is clamped (the player still moves on)."""
    return min(max(x + action - 1, 0), COLUMNS - 1)


def met(x1, x2):
    """Outcome on the middle row: True for meet (same column), False for pass."""
    return x1 == x2


def succeeded(objective, did_meet):
    """A player succeeds when the outcome equals its objective."""
    return (objective == MEET) == did_meet


# Registered with numba by a call rather than the decorator: mutmut skips decorated functions,
# and these are the ones worth mutating (docs/testing.md).
register_jitable(next_column)
register_jitable(met)
register_jitable(succeeded)


def action_index(action: str) -> int:
    try:
        return ACTIONS.index(action)
    except ValueError:
        raise ValueError(f"unknown action {action!r}; expected one of {ACTIONS}") from None


def objective_index(objective: str) -> int:
    try:
        return OBJECTIVES.index(objective)
    except ValueError:
        raise ValueError(f"unknown objective {objective!r}; expected one of {OBJECTIVES}") from None


def condition(objective_p1: str, objective_p2: str) -> str:
    """Same objectives make a collaboration round, different ones a competition round."""
    return "collaboration" if objective_p1 == objective_p2 else "competition"


@dataclass(frozen=True)
class Position:
    x: int
    y: int


def start_position(player: str, column: int) -> Position:
    if not 0 <= column < COLUMNS:
        raise ValueError(f"start column {column} outside 0..{COLUMNS - 1}")
    return Position(column, START_ROW[player])


def move(player: str, position: Position, action: str) -> Position:
    """One turn for one player: one row toward the middle and the (clamped) lateral move."""
    if position.y == MIDDLE_ROW:
        raise ValueError("the round is over: both players are on the middle row")
    return Position(next_column(position.x, action_index(action)), position.y + FORWARD[player])


def outcome(p1: Position, p2: Position) -> str:
    if p1.y != MIDDLE_ROW or p2.y != MIDDLE_ROW:
        raise ValueError("the outcome is decided only on the middle row")
    return "meet" if met(p1.x, p2.x) else "pass"


def success(objective: str, round_outcome: str) -> bool:
    return objective == round_outcome
