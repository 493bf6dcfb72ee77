"""Exploratory (issue 32): do *populations* of agents recognise a type the single tables miss?

Per shipped opponent and type, K = 5 P1 agents trained against it from seeds 200..204 form the
type's hypothesis; held-out agents (seeds 900, 901) of each type play 50 rounds and are scored
with a mixture over the population, either one agent for the whole block (``block``) or a fresh
draw each round (``round``), against random keys. Writes benchmarks/results/types_populations.*.

    nice -n 19 python benchmarks/bench_types_populations.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from harness import sized, write_json, write_markdown

from agents.opponent import QTableOpponent, shipped_artefacts
from agents.p1_types import train_against
from agents.qtable import save_artefact
from agents.rules import ACTIONS, OBJECTIVES, TURNS, next_column
from agents.selfplay import TrainConfig
from analysis.types import RoundMoves, _logmeanexp, round_log_likelihood

TYPES = ("non_te", "pos_te", "neg_te")
K, ROUNDS, HELD_OUT = sized(5, 1), sized(50, 2), sized((900, 901), (900,))
EPISODES = sized(30_000, 300)


def table(folder: Path, opponent, agent_type: str, seed: int) -> QTableOpponent:
    path = folder / f"{agent_type}_{opponent.sha256[:12]}_{seed}.npz"
    if not path.exists():
        q, _ = train_against(opponent, agent_type, TrainConfig(episodes=EPISODES), seed=seed)
        save_artefact(path, q, {"agent_type": agent_type, "history": 5, "role": "p1"})
    return QTableOpponent(path)


def rounds_of(agent, opponent, n: int, rng) -> list[RoundMoves]:
    p2, out = opponent.load(), []
    for i in range(n):
        o1, o2 = (OBJECTIVES[int(rng.integers(2))] for _ in "ab")
        mine, theirs, a1s, a2s = [int(rng.integers(5))], [int(rng.integers(5))], [], []
        for _ in range(TURNS):
            a1 = agent.decide(o1, mine, theirs, rng).action
            a2 = p2.decide(o2, theirs, mine, rng).action
            a1s.append(a1)
            a2s.append(a2)
            mine.append(next_column(mine[-1], ACTIONS.index(a1)))
            theirs.append(next_column(theirs[-1], ACTIONS.index(a2)))
        out.append(RoundMoves("held-out", 1, opponent.agent_type, i, mine[:TURNS], theirs[:TURNS],
                              a1s, a2s, [False] * TURNS, o1, o2, opponent.sha256))  # fmt: skip
    return out


def main(folder: Path | None = None) -> dict:
    folder = folder or Path(tempfile.gettempdir()) / f"corridor-type-populations-{EPISODES}"
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    confusion = {m: {t: dict.fromkeys((*TYPES, "random"), 0) for t in TYPES}
                 for m in ("block", "round")}  # fmt: skip
    for opponent in sized(shipped_artefacts(), shipped_artefacts()[:1]):
        population = {t: [table(folder, opponent, t, 200 + s) for s in range(K)] for t in TYPES}
        for truth in TYPES:
            for seed in HELD_OUT:
                played = rounds_of(table(folder, opponent, truth, seed), opponent, ROUNDS, rng)
                per = {t: np.array([[round_log_likelihood(a, r) for a in population[t]]
                                    for r in played]) for t in TYPES}  # fmt: skip
                uniform = sum(round_log_likelihood(None, r) for r in played)
                for mode in ("block", "round"):
                    score = {"random": uniform}
                    for t, m in per.items():
                        score[t] = (_logmeanexp(m.sum(axis=0).tolist()) if mode == "block"
                                    else sum(_logmeanexp(row.tolist()) for row in m))  # fmt: skip
                    confusion[mode][truth][max(score, key=score.get)] += 1
    result = {"population_size": K, "rounds": ROUNDS, "held_out_seeds": HELD_OUT,
              "blocks_per_type": len(HELD_OUT) * len(shipped_artefacts()),
              "confusion": confusion}  # fmt: skip
    write_json("types_populations", result)
    lines = [
        "# Populations of agents as type hypotheses (exploratory)",
        "",
        f"{K} P1 agents per type and opponent as the hypothesis; held-out agents (seeds "
        f"{HELD_OUT}) of each type, {ROUNDS} rounds against each of the 9 shipped opponents "
        f"({result['blocks_per_type']} blocks per type). `benchmarks/bench_types_populations.py`.",
        "",
    ]
    for mode, label in (("block", "one agent of the population per block"),
                        ("round", "a fresh draw from the population each round")):  # fmt: skip
        header = "| played | " + " | ".join((*TYPES, "random")) + " |"
        lines += [f"Mixture, {label} (rows: played; columns: closest):", "", header,
                  "|---|---:|---:|---:|---:|"]  # fmt: skip
        for truth, row in confusion[mode].items():
            lines.append(f"| {truth} | " + " | ".join(str(v) for v in row.values()) + " |")
        lines.append("")
    write_markdown("types_populations", "\n".join(lines))
    print("\n".join(lines))
    return result


if __name__ == "__main__":
    main()
