"""Table I (`tab:cc`): SRCP and SRCL of the six self-play pairs, 30000 episodes, 6 seeds."""

from __future__ import annotations

from agents.experiments.common import (
    CHANCE_ROW,
    SELFPLAY_PAIRS,
    SRCL,
    SRCP,
    Result,
    Stopwatch,
    Table,
    random_row,
    seats_of,
    selfplay,
    selfplay_rows,
)
from agents.selfplay import TrainConfig

LABEL = "tab:cc"
#: Columns of the flat ``rows`` other tools read from table1.json (in %, each with ``_std``).
COLUMNS = ("srcp_p1", "srcp_p2", "srcl")


def flat_rows(rows) -> list[dict]:
    """The six self-play pairs as ``{"pair", "srcp_p1", "srcp_p1_std", ...}`` (the CLI contract)."""
    out = []
    for row in rows:
        if row.pair == CHANCE_ROW:
            continue
        flat = {"pair": row.pair}
        for column in COLUMNS:
            flat[column] = row.mean[column]
            flat[column + "_std"] = row.std[column]
        out.append(flat)
    return out


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    """Train all six pairs x ``seeds`` seeds in one batch; evaluate the trained policies."""
    pairs = [seats_of(a, b) for a, b in SELFPLAY_PAIRS]
    with Stopwatch() as clock:
        runs = selfplay(pairs, seeds, config, "Table I")
        rows = [random_row(seeds, config), *selfplay_rows(pairs, runs)]
    table = Table(LABEL, "self-play success rates (%)", (SRCP, SRCL), rows)
    return Result(
        "table1",
        "Table I: SRCP and SRCL in self-play",
        seeds,
        config,
        clock.seconds,
        tables=[table],
        data={"rows": flat_rows(rows)},
        notes=[
            "Training-time averages (ε-greedy, still learning) are in the JSON as "
            "`training_mean`; the paper's numbers match the trained policies, not these.",
            "Our std is across seeds of the evaluated policies; with ~2500 rounds per condition "
            "and seed its sampling part is about 1 point. The paper's stds (4–11 points) are "
            "the size of the binomial spread of a window of ~100 rounds (50 per condition: "
            "sd ≈ 7 points at 50 %), so they may have been taken over such windows; the paper "
            "does not say.",
        ],
    )
