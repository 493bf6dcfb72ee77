"""Indexing of column histories, the part of the state each agent remembers (SPEC §2).

At turn t (0..4, before moving) an agent's history is its last n + 1 columns, left-padded with
the start column while the round is younger than n turns. Each reachable window gets a dense id
per turn, so a Q-table is a dense array indexed by (turn, own id, opponent id, action).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from agents.rules import COLUMNS, TURNS, next_column

MAX_HISTORY = TURNS  # n = 5 holds the whole path; longer windows add only padding


@dataclass(frozen=True, eq=False)
class HistoryIndex:
    """Windows reachable at each turn for history length ``n``, and how they follow each other."""

    n: int
    windows: tuple[tuple[tuple[int, ...], ...], ...]  # windows[t][id] -> columns, oldest first
    start: np.ndarray  # (COLUMNS,) id at t = 0 of a start column
    successor: tuple[np.ndarray, ...]  # successor[t][id, column] -> id at t + 1, t = 0..3
    lookup: tuple[dict[tuple[int, ...], int], ...]  # lookup[t][window] -> id

    @property
    def sizes(self) -> tuple[int, ...]:
        """Number of reachable windows per turn (the m of SPEC §2's marginal)."""
        return tuple(len(w) for w in self.windows)

    def marginal_counts(self, te_marginal: str) -> tuple[int, ...]:
        """Per turn, the m that P−'s sum over opponent windows is divided by.

        "reachable": the windows reachable at that turn (SPEC §2). "all": every window of
        n + 1 columns, 5^(n+1) whatever the turn (margin_Q's "m the number of possible
        observations"); the unreachable ones are never visited, so their 0 adds nothing to the
        sum. "flat" holds P− uniform and divides nothing; it gets the reachable counts.
        """
        if te_marginal == "all":
            return (COLUMNS ** (self.n + 1),) * TURNS
        return self.sizes

    def id_of(self, turn: int, columns: tuple[int, ...] | list[int]) -> int:
        """Id of the window of a path given as the columns visited so far (start first)."""
        path = tuple(columns)
        if len(path) != turn + 1:
            raise ValueError(f"at turn {turn} a path holds {turn + 1} columns, got {len(path)}")
        try:
            return self.lookup[turn][window_of(path, self.n)]
        except KeyError:
            raise ValueError(f"path {path} is not reachable under the rules") from None


def window_of(path: tuple[int, ...], n: int) -> tuple[int, ...]:
    """The last n + 1 columns of a path, left-padded with its start column."""
    padded = (path[0],) * max(0, n + 1 - len(path)) + path
    return padded[len(padded) - (n + 1) :]


@cache
def history_index(n: int = MAX_HISTORY) -> HistoryIndex:
    """The index for history length n, built once per process."""
    return build_history_index(n)


def build_history_index(n: int) -> HistoryIndex:
    """Enumerate the reachable windows of each turn and how they follow each other.

    Uncached, and what the tests call: mutation testing forks its workers from a process whose
    ``history_index`` cache is already filled, so only a direct call runs a mutant of this.
    """
    if not 1 <= n <= MAX_HISTORY:
        raise ValueError(f"history length must be 1..{MAX_HISTORY}, got {n}")
    paths = [[(c,) for c in range(COLUMNS)]]
    for _ in range(1, TURNS):
        paths.append(sorted({(*p, next_column(p[-1], a)) for p in paths[-1] for a in range(3)}))
    windows = tuple(tuple(sorted({window_of(p, n) for p in ps})) for ps in paths)
    lookup = [{w: i for i, w in enumerate(ws)} for ws in windows]
    successor = []
    for t in range(TURNS - 1):
        table = np.full((len(windows[t]), COLUMNS), -1, dtype=np.int32)
        for i, w in enumerate(windows[t]):
            for a in range(3):
                c = next_column(w[-1], a)
                table[i, c] = lookup[t + 1][window_of((*w, c), n)]
        successor.append(table)
    start = np.array([lookup[0][window_of((c,), n)] for c in range(COLUMNS)], dtype=np.int32)
    return HistoryIndex(n, windows, start, tuple(successor), tuple(lookup))
