"""`tab:cc_baseline`: trained agents, frozen, in the P1 seat against the social-force baselines.

The agent under test is the P2 agent of Non-TE (P1) vs. {Non-TE, Pos-TE, Neg-TE} (P2) — the same
agents the study serves as opponents. States are written from each player's own point of view,
so a table trained in the P2 seat plays unchanged in the P1 seat.
"""

from __future__ import annotations

import numpy as np

from agents.experiments.common import (
    SRCL,
    SRCP,
    Result,
    Stopwatch,
    Table,
    pair_row,
    seats_of,
    selfplay,
)
from agents.selfplay import AgentSpec, TrainConfig, evaluate

LABEL = "tab:cc_baseline"
AGENTS = ("non_te", "pos_te", "neg_te")
BASELINES = ("pure_sf", "ipk_sf", "pk_sf")


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    """Train the three Non-TE-partnered pairs, then test each P2 agent against each baseline."""
    trained_in = [seats_of("non_te", agent) for agent in AGENTS]
    with Stopwatch() as clock:
        runs = selfplay(trained_in, seeds, config, "baselines: training")
        tests = [(AgentSpec(a, learns=False), AgentSpec(b)) for a in AGENTS for b in BASELINES]
        tables, seed_list = [], []
        for agent_runs in runs:
            for _baseline in BASELINES:
                for run_ in agent_runs:
                    tables.append(np.stack([run_.q[1], np.zeros_like(run_.q[1])]))
                    seed_list.append(run_.seed)
        seats = [test for test in tests for _ in range(seeds)]
        logs = evaluate(seats, np.stack(tables), seed_list, config.eval_episodes, config.history,
                        config.te_marginal)  # fmt: skip
        rows = [pair_row(test, logs[k * seeds : (k + 1) * seeds]) for k, test in enumerate(tests)]
    return Result(
        "baselines",
        "Trained agents against social-force baselines",
        seeds,
        config,
        clock.seconds,
        tables=[Table(LABEL, "SRCP and SRCL (%) against baselines", (SRCP, SRCL), rows)],
        notes=[
            "P1 is the trained P2 agent of Non-TE vs. X (X = Non-TE, Pos-TE, Neg-TE), frozen, "
            f"ε = 0; {config.eval_episodes} test episodes per seed and baseline."
        ],
    )
