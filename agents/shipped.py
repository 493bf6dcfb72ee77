"""The study's opponents as shipped: trained from fixed seeds, frozen, hashed in a manifest.

The P2 agents of Non-TE (P1) vs {Non-TE, Pos-TE, Neg-TE} (P2) serve as study opponents
(paper §4.2); their co-trained Non-TE P1 partners ship too, for simulated participants.
``build`` regenerates every file bit for bit from its seed; ``verify`` checks the hashes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from agents.metrics import pair_metrics
from agents.opponent import MANIFEST, PRETRAINED
from agents.qtable import as_stored, save_artefact, sha256_of
from agents.selfplay import AgentSpec, TrainConfig, evaluate
from agents.training import agent_meta, json_safe, train_with_progress, training_metrics

OPPONENT_TYPES = ("non_te", "pos_te", "neg_te")
SEEDS = (0, 1, 2)
CHECK_EPISODES = 10_000  # evaluation of the stored (float32) tables recorded in the manifest


def build(out: Path = PRETRAINED, seeds=SEEDS, config: TrainConfig = TrainConfig()) -> dict:
    """Train, store and evaluate the shipped agents; writes ``out/manifest.json``."""
    out.mkdir(parents=True, exist_ok=True)
    seats = [(AgentSpec("non_te"), AgentSpec(t)) for t in OPPONENT_TYPES for _ in seeds]
    seed_list = [s for _ in OPPONENT_TYPES for s in seeds]
    runs = train_with_progress(seats, seed_list, config, "shipped opponents")
    stored = np.stack([[as_stored(q) for q in run.q] for run in runs])
    checks = evaluate(seats, stored, seed_list, CHECK_EPISODES, config.history)
    entries = []
    for run, check in zip(runs, checks, strict=True):
        metrics = json_safe(pair_metrics(check))
        during_training = json_safe(training_metrics(run))
        for seat, role in enumerate(("p1", "p2")):
            meta = agent_meta(run, seat)
            name = f"{run.pair}_seed{run.seed}_{role}.npz"
            sha = save_artefact(out / name, run.q[seat], meta)
            entries.append(
                {
                    **meta,
                    "sha256": sha,
                    "file": name,
                    "metrics": metrics,
                    "training_metrics": during_training,
                }
            )
    manifest = {
        "description": "P2 opponents of Non-TE(P1) vs {Non-TE, Pos-TE, Neg-TE}(P2) and their "
        "P1 partners. Regenerate with `corridor opponents build`. `metrics` are of the stored "
        f"tables over {CHECK_EPISODES} evaluation episodes (ε = 0); `training_metrics` "
        "average the training episodes (ε-greedy, still learning).",
        "training": {
            "episodes": config.episodes,
            "history": config.history,
            "alpha": config.alpha,
            "gamma": config.gamma,
        },
        "artefacts": entries,
    }
    (out / MANIFEST.name).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def verify(directory: Path = PRETRAINED) -> list[str]:
    """Problems found: missing files or hashes that differ from the manifest (empty if none)."""
    manifest = json.loads((directory / MANIFEST.name).read_text())
    problems = []
    for entry in manifest["artefacts"]:
        path = directory / entry["file"]
        if not path.exists():
            problems.append(f"{entry['file']}: missing")
        elif sha256_of(path) != entry["sha256"]:
            problems.append(f"{entry['file']}: sha256 differs from the manifest")
    return problems
