"""`tab:mixed_result`: a Mixed-TE P1 (φ drawn from {0, 10, −10} per episode) in self-play."""

from __future__ import annotations

from agents.experiments.common import (
    CPS,
    SRM,
    SRP,
    TE,
    TE_FLAT,
    TE_NOTE,
    Result,
    Stopwatch,
    Table,
    random_row,
    seats_of,
    selfplay,
    selfplay_rows,
)
from agents.selfplay import TrainConfig

LABEL = "tab:mixed_result"
PAIRS = (("mixed_te", "non_te"), ("mixed_te", "pos_te"), ("mixed_te", "neg_te"))


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    pairs = [seats_of(a, b) for a, b in PAIRS]
    with Stopwatch() as clock:
        runs = selfplay(pairs, seeds, config, "Mixed-TE")
        rows = [random_row(seeds, config), *selfplay_rows(pairs, runs)]
    return Result(
        "mixed",
        "Mixed-TE agents (Appendix D)",
        seeds,
        config,
        clock.seconds,
        tables=[
            Table(
                LABEL,
                "SRP, SRM (%), averaged TE (bits) and CPS",
                (SRP, SRM, TE, TE_FLAT, CPS),
                rows,
            )
        ],
        notes=[
            "A Mixed-TE agent's TE bonus uses the φ drawn for the episode; its logged TE is "
            "measured the same way as every other agent's. SRCP and SRCL of these runs are in "
            "the JSON (`mean`).",
            TE_NOTE,
        ],
    )
