"""Table I (`tab:cc`): SRCP and SRCL of the six self-play pairs, 30000 episodes, 6 seeds."""

from __future__ import annotations

import time
from dataclasses import dataclass

from agents.experiments.paper import paper_values
from agents.selfplay import AgentSpec, TrainConfig
from agents.training import summarise, train_with_progress

PAIRS = (
    ("non_te", "non_te"),
    ("non_te", "pos_te"),
    ("non_te", "neg_te"),
    ("pos_te", "pos_te"),
    ("pos_te", "neg_te"),
    ("neg_te", "neg_te"),
)
COLUMNS = ("srcp_p1", "srcp_p2", "srcl")
LABEL = "tab:cc"


@dataclass
class Result:
    rows: list[dict]  # per pair: mean and std (in %) of COLUMNS, plus training-time means
    seeds: int
    config: TrainConfig
    wall_seconds: float

    def to_json(self) -> dict:
        return {
            "label": LABEL,
            "seeds": self.seeds,
            "episodes": self.config.episodes,
            "eval_episodes": self.config.eval_episodes,
            "wall_seconds": round(self.wall_seconds, 2),
            "rows": self.rows,
        }

    def to_markdown(self) -> str:
        paper = paper_values(LABEL)["rows"]
        lines = [
            f"# Table I (`{LABEL}`): self-play success rates, ours beside the paper's",
            "",
            f"{self.seeds} seeds x {self.config.episodes} training episodes; trained policies "
            f"evaluated for {self.config.eval_episodes} episodes with ε = 0. Mean ± std across "
            "seeds, in %. Δ = ours − paper.",
            "",
            "| Pair (P1-P2) | SRCP P1 ours | paper | Δ | SRCP P2 ours | paper | Δ "
            "| SRCL ours | paper | Δ | SRCL training avg |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        worst = 0.0
        for row in self.rows:
            ref = paper.get(row["pair"], {})
            cells = [row["pair"]]
            for col in COLUMNS:
                ours = f"{row[col]:.2f} ± {row[col + '_std']:.2f}"
                if col in ref:
                    delta = row[col] - ref[col]
                    worst = max(worst, abs(delta))
                    cells += [ours, f"{ref[col]:.2f} ± {ref[col + '_std']:.2f}", f"{delta:+.2f}"]
                else:
                    cells += [ours, "–", "–"]
            cells.append(f"{row['training_srcl']:.2f}")
            lines.append("| " + " | ".join(cells) + " |")
        lines += [
            "",
            f"Largest gap to the paper in a mean: {worst:.2f} points. "
            f"Wall time: {self.wall_seconds:.1f} s.",
            "",
            "Our std is across seeds of the evaluated policies; with ~2500 rounds per condition "
            "and seed its sampling part is about 1 point. The paper's stds (4–11 points) are "
            "the size of the binomial spread of a window of ~100 rounds (50 per condition: "
            "sd ≈ 7 points at 50 %), so they may have been taken over such windows; the paper "
            "does not say.",
            "",
        ]
        return "\n".join(lines)


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    """Train all six pairs x ``seeds`` seeds in one vectorised batch."""
    seats = [(AgentSpec(a), AgentSpec(b)) for a, b in PAIRS for _ in range(seeds)]
    seed_list = [s for _ in PAIRS for s in range(seeds)]
    start = time.perf_counter()
    runs = train_with_progress(seats, seed_list, config, f"Table I ({len(seats)} runs)")
    wall = time.perf_counter() - start
    rows = []
    for k, (a, b) in enumerate(PAIRS):
        summary = summarise(runs[k * seeds : (k + 1) * seeds])
        row = {"pair": f"{a}-{b}"}
        for col in COLUMNS:
            row[col] = 100 * summary["mean"][col]
            row[col + "_std"] = 100 * summary["std"][col]
        row["training_srcl"] = 100 * summary["training_mean"]["srcl"]
        row["training_srcp_p1"] = 100 * summary["training_mean"]["srcp_p1"]
        rows.append(row)
    return Result(rows, seeds, config, wall)
