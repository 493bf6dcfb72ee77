"""`fig:entropy_analysis` (Appendix E): H(P+) and H(P−) of each agent of the self-play pairs.

P+ is the policy given the opponent's history, P− the same policy averaged over every opponent
history (TE = H(P−) − H(P+)); both are averaged over the turns of the evaluation episodes.
"""

from __future__ import annotations

import numpy as np

from agents.experiments.common import (
    SELFPLAY_PAIRS,
    Claim,
    Result,
    Stopwatch,
    figure,
    seats_of,
    selfplay,
    selfplay_rows,
)
from agents.experiments.paper import paper_values
from agents.selfplay import TrainConfig
from agents.te import LOG2_3

COLUMNS = (
    ("h_plus_p1", "P1 H(P+)"),
    ("h_minus_p1", "P1 H(P−)"),
    ("h_plus_p2", "P2 H(P+)"),
    ("h_minus_p2", "P2 H(P−)"),
)


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    pairs = [seats_of(a, b) for a, b in SELFPLAY_PAIRS]
    with Stopwatch() as clock:
        rows = selfplay_rows(pairs, selfplay(pairs, seeds, config, "entropy heat map"))
    grid = np.array([[r.mean[k] for k, _ in COLUMNS] for r in rows])
    spread = np.array([[r.std[k] for k, _ in COLUMNS] for r in rows])
    labels = [r.label for r in rows]

    def h_plus_of(agent_type: str) -> float:
        """Mean H(P+) over every seat an agent type holds."""
        values = [
            r.mean[f"h_plus_p{seat + 1}"]
            for (a, b), r in zip(SELFPLAY_PAIRS, rows, strict=True)
            for seat, t in enumerate((a, b))
            if t == agent_type
        ]
        return float(np.mean(values))

    h = {t: h_plus_of(t) for t in ("non_te", "pos_te", "neg_te")}
    h_minus = grid[:, [1, 3]]
    claims = paper_values("fig:entropy_analysis")["claims"]
    checked = [
        Claim(
            claims["pos_lowers_h_plus"],
            h["pos_te"] < h["non_te"],
            f"mean H(P+): Pos-TE {h['pos_te']:.3f}, Non-TE {h['non_te']:.3f} bits",
        ),
        Claim(
            claims["neg_raises_h_plus"],
            h["neg_te"] > h["non_te"],
            f"mean H(P+): Neg-TE {h['neg_te']:.3f}, Non-TE {h['non_te']:.3f} bits",
        ),
        Claim(
            claims["h_minus_max"],
            bool(h_minus.min() > LOG2_3 - 0.05),
            f"H(P−) from {h_minus.min():.3f} to {h_minus.max():.3f} bits (max {LOG2_3:.3f})",
        ),
    ]
    lines = ["| Pair | " + " | ".join(name for _, name in COLUMNS) + " |", "|---" * 5 + "|"]
    for label, values, stds in zip(labels, grid, spread, strict=True):
        cells = [f"{v:.3f} ± {s:.3f}" for v, s in zip(values, stds, strict=True)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    def draw(path):
        plt = figure()
        fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
        image = ax.imshow(grid, cmap="viridis", vmin=0, vmax=LOG2_3, aspect="auto")
        for (i, j), value in np.ndenumerate(grid):
            ax.text(
                j,
                i,
                f"{value:.3f}",
                ha="center",
                va="center",
                fontsize=9,
                color="black" if value > 0.9 else "white",
            )
        ax.set_xticks(range(len(COLUMNS)), [name for _, name in COLUMNS])
        ax.set_yticks(range(len(labels)), labels)
        ax.axvline(1.5, color="white", linewidth=2)
        fig.colorbar(image, ax=ax, label="entropy (bits)")
        ax.set_title("Entropy of the trained policies (evaluation, mean over seeds)", fontsize=10)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)

    return Result(
        "entropy-heatmap",
        "Entropy heat map: H(P+) and H(P−) per agent",
        seeds,
        config,
        clock.seconds,
        claims=checked,
        notes=["\n".join(lines)],
        data={"rows": [r.to_json() for r in rows], "columns": [k for k, _ in COLUMNS]},
        plots={"entropy-heatmap.png": draw},
    )
