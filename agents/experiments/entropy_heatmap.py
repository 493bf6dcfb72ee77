"""`fig:entropy_analysis` (Appendix E): H(P+) and H(P−) of each agent of the self-play pairs.

P+ is the policy given the opponent's history, P− the same policy averaged over every opponent
history (TE = H(P−) − H(P+)); both are averaged over the turns of the evaluation episodes.

The figure prints no values, but the paper states H(P−) = 1.585 for every agent, so its TE
column (`tab:additional`) gives its H(P+) = log2 3 − TE. Its claims about H(P+) are judged
on like pairs (a type against itself, both seats): by the mean over every seat a type holds,
the paper's own numbers fail "resisting influence increases this entropy" (Neg-TE 0.99 <
Non-TE 1.01 bits). That reading is shown beside.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.experiments.common import (
    NAMES,
    SELFPLAY_PAIRS,
    Claim,
    PairRow,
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
TYPES = ("non_te", "pos_te", "neg_te")
#: The least H(P−) the paper's "always at its maximum (i.e., 1.585)" allows at its 3 decimals.
H_MINUS_MAX = 1.5845


def h_plus_readings(rows: Sequence[PairRow]) -> dict[str, dict[str, dict]]:
    """H(P+) of each TE type, ours (mean over seeds, and per seed) and the paper's, read two ways.

    "like pairs": both seats of the type's pair with itself; "every seat": every seat the type
    holds in the six pairs. The paper's H(P+) is log2 3 − its TE (it reports H(P−) = log2 3).
    """
    paper = paper_values("tab:additional")["rows"]
    by_pair = {r.pair: r for r in rows}
    out = {}
    for reading in ("like pairs", "every seat"):
        out[reading] = {}
        for t in TYPES:
            seats = [(f"{a}-{b}", s) for a, b in SELFPLAY_PAIRS
                     for s, held in enumerate((a, b), start=1)
                     if held == t and (reading == "every seat" or a == b)]  # fmt: skip
            per_seed = [float(np.mean([by_pair[p].per_seed[k][f"h_plus_p{s}"] for p, s in seats]))
                        for k in range(len(rows[0].per_seed))]  # fmt: skip
            out[reading][t] = {
                "seats": [f"{p} P{s}" for p, s in seats],
                "ours": float(np.mean(per_seed)),
                "per_seed": per_seed,
                "paper": float(np.mean([LOG2_3 - paper[p][f"te_p{s}"] for p, s in seats])),
            }
    return out


def h_plus_claim(text: str, readings: dict, agent_type: str, sign: int) -> Claim:
    """The paper's claim ``text`` that the type's H(P+) lies below (sign −1) or above (+1)
    Non-TE's, judged on like pairs; the every-seat reading is quoted beside it."""
    like, every = readings["like pairs"], readings["every seat"]
    ours, base = like[agent_type], like["non_te"]
    seeds = sum(sign * (a - b) > 0 for a, b in zip(ours["per_seed"], base["per_seed"],
                                                  strict=True))  # fmt: skip
    name, word = NAMES[agent_type], "lower" if sign < 0 else "higher"
    return Claim(
        text,
        sign * (ours["ours"] - base["ours"]) > 0,
        f"like pairs: {name} vs. {name} {ours['ours']:.3f}, Non-TE vs. Non-TE "
        f"{base['ours']:.3f} bits ({word} in {seeds}/{len(ours['per_seed'])} seeds; the "
        f"paper's {ours['paper']:.3f} vs. {base['paper']:.3f}). Every seat a type holds: "
        f"{name} {every[agent_type]['ours']:.3f}, Non-TE {every['non_te']['ours']:.3f} (the "
        f"paper's {every[agent_type]['paper']:.3f} vs. {every['non_te']['paper']:.3f})",
    )


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    pairs = [seats_of(a, b) for a, b in SELFPLAY_PAIRS]
    with Stopwatch() as clock:
        rows = selfplay_rows(pairs, selfplay(pairs, seeds, config, "entropy heat map"))
    grid = np.array([[r.mean[k] for k, _ in COLUMNS] for r in rows])
    spread = np.array([[r.std[k] for k, _ in COLUMNS] for r in rows])
    labels = [r.label for r in rows]

    h_minus = grid[:, [1, 3]]
    readings = h_plus_readings(rows)
    like, every = readings["like pairs"], readings["every seat"]
    claims = paper_values("fig:entropy_analysis")["claims"]

    checked = [
        h_plus_claim(claims["pos_lowers_h_plus"], readings, "pos_te", -1),
        h_plus_claim(claims["neg_raises_h_plus"], readings, "neg_te", +1),
        Claim(
            claims["h_minus_max"],
            bool(h_minus.min() >= H_MINUS_MAX),
            f"H(P−) from {h_minus.min():.5f} to {h_minus.max():.5f} bits (max log2 3 = "
            f"{LOG2_3:.5f}; the paper's 1.585 needs ≥ {H_MINUS_MAX})",
        ),
    ]
    lines = [
        "H(P+) (bits) of each TE type by both readings of the paper's claims, ours beside the "
        "paper's (log2 3 − its TE column of `tab:additional`, as its H(P−) is 1.585):",
        "",
        "| Agent | like pairs: ours | paper | every seat: ours | paper |",
        "|---|---|---|---|---|",
    ]
    for t in TYPES:
        lines.append(f"| {NAMES[t]} | {like[t]['ours']:.3f} | {like[t]['paper']:.3f} | "
                     f"{every[t]['ours']:.3f} | {every[t]['paper']:.3f} |")  # fmt: skip
    lines.append("")
    lines += ["| Pair | " + " | ".join(name for _, name in COLUMNS) + " |", "|---" * 5 + "|"]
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
        data={
            "rows": [r.to_json() for r in rows],
            "columns": [k for k, _ in COLUMNS],
            "h_plus_readings": readings,
        },
        plots={"entropy-heatmap.png": draw},
    )
