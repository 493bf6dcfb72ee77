"""`tab:additional`: SRP, SRM, averaged TE and CPS of the six self-play pairs (Appendix C)."""

from __future__ import annotations

from agents.experiments.common import (
    CPS,
    SELFPLAY_PAIRS,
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

LABEL = "tab:additional"


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    """The same trained pairs as Table I, measured by objective, TE and CPS."""
    pairs = [seats_of(a, b) for a, b in SELFPLAY_PAIRS]
    with Stopwatch() as clock:
        runs = selfplay(pairs, seeds, config, "additional metrics")
        rows = [random_row(seeds, config), *selfplay_rows(pairs, runs)]
    table = Table(
        LABEL, "SRP, SRM (%), averaged TE (bits) and CPS", (SRP, SRM, TE, TE_FLAT, CPS), rows
    )
    return Result(
        "additional",
        "Additional metrics (Appendix C): SRP, SRM, TE, CPS",
        seeds,
        config,
        clock.seconds,
        tables=[table],
        notes=[TE_NOTE],
    )
