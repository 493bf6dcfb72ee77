"""The corridor dilemma as a two-player environment in PettingZoo's parallel style.

``reset(seed)`` draws both objectives and start columns; ``step({"p1": a1, "p2": a2})`` moves
both players at once and returns per-player observations, rewards, terminations, truncations
and infos. Observations are written from each player's own point of view (own path first).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agents import rules

PLAYERS = ("p1", "p2")


@dataclass
class _Round:
    objectives: dict[str, str]
    paths: dict[str, list[int]]
    positions: dict[str, rules.Position]
    turn: int = 0
    actions: list[dict[str, str]] = field(default_factory=list)


class CorridorEnv:
    """One round (5 turns) per episode; game reward ±10 on the last turn (SPEC §2)."""

    possible_agents = PLAYERS

    def __init__(self):
        self._rng = np.random.default_rng()
        self._round: _Round | None = None

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start a round; ``options`` may fix ``objectives`` and ``start_columns`` per player."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = options or {}
        objectives = options.get("objectives") or {
            p: rules.OBJECTIVES[int(self._rng.integers(2))] for p in PLAYERS
        }
        starts = options.get("start_columns") or {
            p: int(self._rng.integers(rules.COLUMNS)) for p in PLAYERS
        }
        for p in PLAYERS:
            rules.objective_index(objectives[p])
        positions = {p: rules.start_position(p, starts[p]) for p in PLAYERS}
        self._round = _Round(objectives, {p: [starts[p]] for p in PLAYERS}, positions)
        return self._observations(), {p: {} for p in PLAYERS}

    @property
    def agents(self) -> tuple[str, ...]:
        """Players still acting (none once the round is over)."""
        return PLAYERS if self._round and self._round.turn < rules.TURNS else ()

    def step(self, actions: dict[str, str | int]):
        game = self._round
        if game is None or game.turn >= rules.TURNS:
            raise RuntimeError("call reset() before step(): the round is over")
        if set(actions) != set(PLAYERS):
            raise ValueError(f"need one action per player {PLAYERS}, got {sorted(actions)}")
        named = {p: a if isinstance(a, str) else rules.ACTIONS[a] for p, a in actions.items()}
        for p in PLAYERS:
            game.positions[p] = rules.move(p, game.positions[p], named[p])
            game.paths[p].append(game.positions[p].x)
        game.actions.append(named)
        game.turn += 1
        done = game.turn == rules.TURNS
        rewards = {p: 0.0 for p in PLAYERS}
        infos = {p: {} for p in PLAYERS}
        if done:
            outcome = rules.outcome(game.positions["p1"], game.positions["p2"])
            condition = rules.condition(game.objectives["p1"], game.objectives["p2"])
            for p in PLAYERS:
                won = rules.success(game.objectives[p], outcome)
                rewards[p] = 10.0 if won else -10.0
                infos[p] = {"outcome": outcome, "success": won, "condition": condition}
        flags = {p: done for p in PLAYERS}
        return self._observations(), rewards, flags, {p: False for p in PLAYERS}, infos

    def _observations(self) -> dict[str, dict]:
        game = self._round
        other = {"p1": "p2", "p2": "p1"}
        return {
            p: {
                "turn": game.turn,
                "objective": game.objectives[p],
                "own_path": tuple(game.paths[p]),
                "other_path": tuple(game.paths[other[p]]),
            }
            for p in PLAYERS
        }
