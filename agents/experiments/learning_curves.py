"""Success over training: SRCL and P1's SRCP per bin of episodes, for the self-play pairs.

Training play is ε-greedy (ε falls linearly to 0 at the last episode), so the curves show the
exploration schedule as much as learning; the evaluation of the trained policies is the end point.
"""

from __future__ import annotations

import itertools

import numpy as np

from agents.experiments.common import (
    NAMES,
    SELFPLAY_PAIRS,
    Result,
    Stopwatch,
    figure,
    seats_of,
    selfplay,
)
from agents.metrics import pair_metrics
from agents.selfplay import Logs, TrainConfig

BINS = 30
SERIES = (("srcl", "SRCL"), ("srcp_p1", "SRCP P1"))


def binned(logs: Logs, bins: int) -> list[dict[str, float]]:
    """Metrics of consecutive, equal slices of a run's episodes."""
    edges = np.linspace(0, len(logs.met), bins + 1).astype(int)
    return [
        pair_metrics(Logs(*(getattr(logs, f)[a:b] for f in Logs.__dataclass_fields__)))
        for a, b in itertools.pairwise(edges)
    ]


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    pairs = [seats_of(a, b) for a, b in SELFPLAY_PAIRS]
    bins = min(BINS, config.episodes)
    with Stopwatch() as clock:
        runs = selfplay(pairs, seeds, config, "learning curves")
    edges = np.linspace(0, config.episodes, bins + 1)
    centres = ((edges[:-1] + edges[1:]) / 2).tolist()
    curves = {}
    for (a, b), pair_runs in zip(SELFPLAY_PAIRS, runs, strict=True):
        per_seed = [binned(r.training, bins) for r in pair_runs]
        final = [pair_metrics(r.evaluation) for r in pair_runs]
        curves[f"{a}-{b}"] = {
            key: {
                "mean": (100 * np.mean([[m[key] for m in s] for s in per_seed], 0)).tolist(),
                "std": (100 * np.std([[m[key] for m in s] for s in per_seed], 0)).tolist(),
                "evaluation": 100 * float(np.mean([m[key] for m in final])),
            }
            for key, _ in SERIES
        }
    lines = [
        "| Pair | "
        + " | ".join(f"{label} first bin | last bin | evaluation" for _, label in SERIES)
        + " |",
        "|---" * (1 + 3 * len(SERIES)) + "|",
    ]
    for pair, c in curves.items():
        cells = [
            f"{c[k]['mean'][0]:.1f} | {c[k]['mean'][-1]:.1f} | {c[k]['evaluation']:.1f}"
            for k, _ in SERIES
        ]
        lines.append(f"| {_label(pair)} | " + " | ".join(cells) + " |")

    def draw(path):
        plt = figure()
        fig, axes = plt.subplots(1, len(SERIES), figsize=(11, 4.2), dpi=120, sharey=True)
        for ax, (key, label) in zip(axes, SERIES, strict=True):
            for pair, c in curves.items():
                mean, std = np.array(c[key]["mean"]), np.array(c[key]["std"])
                (line,) = ax.plot(centres, mean, label=_label(pair))
                ax.fill_between(centres, mean - std, mean + std, alpha=0.15, color=line.get_color())
                ax.plot(
                    [config.episodes], [c[key]["evaluation"]], marker="o", color=line.get_color()
                )
            ax.set_title(f"{label} during training (dot: trained policy, ε = 0)", fontsize=10)
            ax.set_xlabel(
                f"training episode (bins of {config.episodes // bins}; band: ± std over seeds)"
            )
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("success rate (%)")
        axes[0].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)

    return Result(
        "learning-curves",
        "Learning curves: success over training episodes",
        seeds,
        config,
        clock.seconds,
        notes=[__doc__.split("\n\n")[1].replace("\n", " "), "\n".join(lines)],
        data={"episodes": centres, "curves": curves},
        plots={"learning-curves.png": draw},
    )


def _label(pair: str) -> str:
    a, b = pair.split("-")
    return f"{NAMES[a]} vs. {NAMES[b]}"
