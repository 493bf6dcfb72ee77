"""`tab:entropy_albation_cc` and `tab:entropy_ablation`: reward −φ·H(P+) instead of φ·TE.

Non-H is the Non-TE agent (φ = 0, nothing to add); Pos-H (φ = 10) is rewarded for a confident
policy given the other's moves, Neg-H (φ = −10) for an uncertain one (Appendix E).
"""

from __future__ import annotations

from agents.experiments.common import (
    CPS,
    H_PLUS,
    SRCL,
    SRCP,
    SRM,
    SRP,
    Result,
    Stopwatch,
    Table,
    random_row,
    seats_of,
    selfplay,
    selfplay_rows,
)
from agents.selfplay import TrainConfig

PAIRS = (
    ("non_te", "non_te"),
    ("non_te", "pos_h"),
    ("non_te", "neg_h"),
    ("pos_h", "pos_h"),
    ("pos_h", "neg_h"),
    ("neg_h", "neg_h"),
)
NAMES = {"non_te": "Non-H"}


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    pairs = [seats_of(a, b) for a, b in PAIRS]
    with Stopwatch() as clock:
        runs = selfplay(pairs, seeds, config, "entropy ablation")
        rows = [random_row(seeds, config), *selfplay_rows(pairs, runs, NAMES)]
    return Result(
        "entropy-ablation",
        "Entropy-only ablation (Appendix E)",
        seeds,
        config,
        clock.seconds,
        tables=[
            Table("tab:entropy_albation_cc", "SRCP and SRCL (%)", (SRCP, SRCL), rows),
            Table(
                "tab:entropy_ablation",
                "SRP, SRM (%), averaged H(P+) (bits) and CPS",
                (SRP, SRM, H_PLUS, CPS),
                rows,
            ),
        ],
        notes=[
            "Non-H vs. Non-H is the Non-TE pair of Table I (the same runs when run with `all`); "
            "the paper trained it anew, so its numbers differ from its own Table I."
        ],
    )
