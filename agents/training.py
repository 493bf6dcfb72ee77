"""`corridor train`: train seeds of one pair, evaluate them, write the agents and a summary."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

from tqdm import tqdm

from agents.metrics import mean_std, pair_metrics
from agents.qtable import save_artefact
from agents.selfplay import AgentSpec, Run, TrainConfig, train_runs


@contextmanager
def progress_bar(total: int, description: str):
    """A tqdm bar on a terminal (silent when output is not a TTY); yields its update callback."""
    with tqdm(total=total, desc=description, unit="ep", disable=None, smoothing=0.1) as bar:
        yield bar.update


def train_with_progress(
    seats: Sequence[tuple[AgentSpec, AgentSpec]],
    seeds: Sequence[int],
    config: TrainConfig,
    description: str,
) -> list[Run]:
    """Train runs in one batch, showing episodes done per run (training, then evaluation)."""
    with progress_bar(config.episodes + config.eval_episodes, description) as update:
        return train_runs(seats, seeds, config, progress=update)


def run_metrics(run: Run) -> dict[str, float]:
    """Metrics of the trained policies (evaluation phase), SPEC §2's reported figures."""
    return pair_metrics(run.evaluation, learners=(run.p1.has_q_table, run.p2.has_q_table))


def training_metrics(run: Run) -> dict[str, float]:
    """The same metrics averaged over the training episodes (ε-greedy, still learning)."""
    return pair_metrics(run.training, learners=(run.p1.has_q_table, run.p2.has_q_table))


def json_safe(value):
    """NaN (a metric that does not apply, e.g. TE of a baseline) becomes null."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def agent_meta(run: Run, seat: int) -> dict:
    spec = (run.p1, run.p2)[seat]
    return {
        "agent_type": spec.agent_type,
        "phi": spec.effective_phi,
        "history": run.config.history,
        "seed": run.seed,
        "episodes": run.config.episodes,
        "role": ("p1", "p2")[seat],
        "pair": run.pair,
        # only when not SPEC's default, so the shipped opponents keep their bytes
        **({"te_marginal": m} if (m := run.config.te_marginal) != "reachable" else {}),
    }


def summarise(runs: list[Run]) -> dict:
    """Per-seed rows and mean/std across seeds, for one pair."""
    rows = [{"seed": r.seed, **run_metrics(r)} for r in runs]
    training_rows = [training_metrics(r) for r in runs]
    mean, std = mean_std([{k: v for k, v in row.items() if k != "seed"} for row in rows])
    training_mean, _ = mean_std(training_rows)
    first = runs[0]
    return json_safe(
        {
            "pair": first.pair,
            "p1": asdict(first.p1) | {"phi": first.p1.effective_phi},
            "p2": asdict(first.p2) | {"phi": first.p2.effective_phi},
            "config": asdict(first.config),
            "seeds": rows,
            "mean": mean,
            "std": std,
            "training_mean": training_mean,
        }
    )


def train_command(
    p1: AgentSpec, p2: AgentSpec, seeds: Sequence[int], config: TrainConfig, out: Path
) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    runs = train_with_progress(
        [(p1, p2)] * len(seeds), seeds, config, f"{p1.agent_type}-{p2.agent_type}"
    )
    for run in runs:
        for seat, spec in enumerate((run.p1, run.p2)):
            if spec.has_q_table:
                name = f"seed{run.seed}_{('p1', 'p2')[seat]}_{spec.agent_type}.npz"
                save_artefact(out / name, run.q[seat], agent_meta(run, seat))
    summary = summarise(runs)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
