"""Table-driven tests of the corridor dilemma's rules (SPEC §1)."""

import itertools
import re

import pytest

from agents import rules
from agents.rules import Position


@pytest.mark.parametrize(
    ("x", "action", "expected"),
    [
        (0, "left", 0),  # clamped at the left wall
        (0, "straight", 0),
        (0, "right", 1),
        (2, "left", 1),
        (2, "straight", 2),
        (2, "right", 3),
        (4, "right", 4),  # clamped at the right wall
        (4, "left", 3),
    ],
)
def test_lateral_move_and_wall_clamping(x, action, expected):
    assert rules.next_column(x, rules.action_index(action)) == expected


@pytest.mark.parametrize(
    ("player", "start", "action", "expected"),
    [
        ("p1", Position(0, 10), "left", Position(0, 9)),  # still moves forward at a wall
        ("p1", Position(3, 10), "right", Position(4, 9)),
        ("p2", Position(4, 0), "right", Position(4, 1)),
        ("p2", Position(2, 4), "left", Position(1, 5)),
    ],
)
def test_each_turn_moves_one_row_toward_the_middle(player, start, action, expected):
    assert rules.move(player, start, action) == expected


def test_no_move_after_the_middle_row():
    with pytest.raises(
        ValueError, match=r"^the round is over: both players are on the middle row$"
    ):
        rules.move("p1", Position(2, rules.MIDDLE_ROW), "left")


@pytest.mark.parametrize(("player", "column"), [("p1", 0), ("p1", 4), ("p2", 4)])
def test_start_positions_are_on_the_own_edge_row(player, column):
    assert rules.start_position(player, column) == Position(column, 10 if player == "p1" else 0)


@pytest.mark.parametrize("column", [-1, 5])
def test_a_start_column_off_the_grid_is_refused_naming_the_range(column):
    with pytest.raises(ValueError, match=rf"^start column {column} outside 0\.\.4$"):
        rules.start_position("p1", column)


@pytest.mark.parametrize(
    ("x1", "x2", "outcome"), [(0, 0, "meet"), (4, 4, "meet"), (0, 1, "pass"), (3, 1, "pass")]
)
def test_meet_or_pass_on_the_middle_row(x1, x2, outcome):
    assert rules.outcome(Position(x1, 5), Position(x2, 5)) == outcome


@pytest.mark.parametrize(("p1", "p2"), [(Position(1, 6), Position(1, 5)),
                                        (Position(1, 5), Position(1, 4))])  # fmt: skip
def test_outcome_needs_both_on_the_middle_row(p1, p2):
    with pytest.raises(ValueError, match=r"^the outcome is decided only on the middle row$"):
        rules.outcome(p1, p2)


@pytest.mark.parametrize(
    ("objective", "outcome", "won"),
    [
        ("meet", "meet", True),
        ("meet", "pass", False),
        ("pass", "pass", True),
        ("pass", "meet", False),
    ],
)
def test_success_per_objective(objective, outcome, won):
    assert rules.success(objective, outcome) is won
    did_meet = outcome == "meet"
    assert rules.succeeded(rules.objective_index(objective), did_meet) is won


@pytest.mark.parametrize(
    ("o1", "o2", "condition"),
    [
        ("meet", "meet", "collaboration"),
        ("pass", "pass", "collaboration"),
        ("meet", "pass", "competition"),
        ("pass", "meet", "competition"),
    ],
)
def test_collaboration_and_competition(o1, o2, condition):
    assert rules.condition(o1, o2) == condition
    for outcome in rules.OUTCOMES:
        s1, s2 = rules.success(o1, outcome), rules.success(o2, outcome)
        if condition == "collaboration":
            assert s1 == s2  # both succeed or both fail
        else:
            assert s1 != s2  # exactly one succeeds


def test_simultaneous_moves_do_not_block_each_other():
    # Both step into the same column at once: nothing stops either; they meet on row 5.
    p1, p2 = Position(2, 10), Position(2, 0)
    for _ in range(rules.TURNS):
        p1, p2 = rules.move("p1", p1, "straight"), rules.move("p2", p2, "straight")
    assert (p1, p2) == (Position(2, 5), Position(2, 5))
    assert rules.outcome(p1, p2) == "meet"


def test_exact_random_meet_rate_is_one_fifth():
    # Enumerate every start and every action sequence of both players: P(meet) = 0.2 exactly.
    meets = total = 0
    for s1, s2 in itertools.product(range(rules.COLUMNS), repeat=2):
        ends1 = _end_columns(s1)
        ends2 = _end_columns(s2)
        for x1, c1 in ends1.items():
            for x2, c2 in ends2.items():
                total += c1 * c2
                meets += c1 * c2 * rules.met(x1, x2)
    assert meets / total == pytest.approx(rules.RANDOM_MEET_RATE, abs=1e-12)


def _end_columns(start: int) -> dict[int, int]:
    counts = {start: 1}
    for _ in range(rules.TURNS):
        nxt: dict[int, int] = {}
        for x, c in counts.items():
            for a in range(3):
                y = rules.next_column(x, a)
                nxt[y] = nxt.get(y, 0) + c
        counts = nxt
    return counts


@pytest.mark.parametrize("bad", ["up", "LEFT", ""])
def test_unknown_action_is_a_clear_error(bad):
    expected = f"unknown action {bad!r}; expected one of ('left', 'straight', 'right')"
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        rules.action_index(bad)


def test_unknown_objective_is_a_clear_error():
    expected = "unknown objective 'win'; expected one of ('pass', 'meet')"
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        rules.objective_index("win")
    assert [rules.objective_index(o) for o in ("pass", "meet")] == [rules.PASS, rules.MEET]
