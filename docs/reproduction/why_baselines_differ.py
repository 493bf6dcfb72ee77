"""Why our Non-TE rows of `tab:cc_baseline` differ: trained agents against variants of Pure-SF.

A one-off check behind docs/reproduction.md, in plain Python (slow, ~1 min): the P2 agents of
Non-TE vs. {Non-TE, Pos-TE, Neg-TE} (6 seeds x 30000 episodes, as `corridor reproduce baselines`)
play 1500 rounds per seed against Pure-SF as SPEC §2 defines it, against Pure-SF with the
paper's formula read literally (no |·|: meet = always step left, pass = always right), and
against Pure-SF acting for the opposite of its objective; and the P1 Non-TE agent of
Non-TE vs. Non-TE against SPEC's Pure-SF (the other reading of "the Non-TE agent of the pair").

    .venv/bin/python docs/reproduction/why_baselines_differ.py
"""

from __future__ import annotations

import numpy as np

from agents.experiments.common import seats_of, selfplay
from agents.qtable import layout
from agents.rules import MEET, TURNS, next_column
from agents.selfplay import TrainConfig

ROUNDS = 1500
VARIANTS = ("SPEC §2", "literal, no abs", "objective flipped")


def pure_sf(own: int, other: int, objective: int, variant: str, rng) -> int:
    if variant == "objective flipped":
        objective = 1 - objective
    gaps = [next_column(own, a) - other for a in range(3)]
    if variant != "literal, no abs":
        gaps = [abs(g) for g in gaps]
    scores = [-g if objective == MEET else g for g in gaps]
    best = [a for a in range(3) if scores[a] == max(scores)]
    return best[rng.integers(len(best))]


def srcp_srcl(q: np.ndarray, variant: str, rng) -> tuple[float, float]:
    """The trained table plays P1 (ε = 0, softmax) against the variant in P2."""
    lay = layout(5)
    won, same = [], []
    for _ in range(ROUNDS):
        objective = rng.integers(2, size=2)
        paths = [[int(rng.integers(5))], [int(rng.integers(5))]]
        for t in range(TURNS):
            row = lay.block(q, objective[0], t)[
                lay.history.id_of(t, paths[0]), lay.history.id_of(t, paths[1])
            ]
            p = np.exp(row - row.max())
            a1 = rng.choice(3, p=p / p.sum())
            a2 = pure_sf(paths[1][-1], paths[0][-1], objective[1], variant, rng)
            paths[0].append(next_column(paths[0][-1], a1))
            paths[1].append(next_column(paths[1][-1], a2))
        met = paths[0][-1] == paths[1][-1]
        won.append((objective[0] == MEET) == met)
        same.append(objective[0] == objective[1])
    won, same = np.array(won), np.array(same)
    return 100 * won[~same].mean(), 100 * won[same].mean()


def main() -> None:
    agents = ("non_te", "pos_te", "neg_te")
    runs = selfplay([seats_of("non_te", a) for a in agents], 6, TrainConfig(), "agents")
    print("| P1 agent | Pure-SF variant | SRCP P1 (%) | SRCL (%) |\n|---|---|---|---|")
    for agent, agent_runs in zip(agents, runs, strict=True):
        for variant in VARIANTS:
            rates = [srcp_srcl(r.q[1], variant, np.random.default_rng(r.seed)) for r in agent_runs]
            srcp, srcl = np.mean(rates, axis=0)
            print(f"| {agent} (P2 of Non-TE vs. it) | {variant} | {srcp:.1f} | {srcl:.1f} |")
    rates = [srcp_srcl(r.q[0], VARIANTS[0], np.random.default_rng(r.seed)) for r in runs[0]]
    srcp, srcl = np.mean(rates, axis=0)
    print(f"| non_te (P1 of Non-TE vs. Non-TE) | {VARIANTS[0]} | {srcp:.1f} | {srcl:.1f} |")


if __name__ == "__main__":
    main()
