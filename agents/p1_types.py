"""P1 (participant-seat) policies of each agent type against each shipped opponent (issue 32).

The manifest ships only Non-TE P1 agents (the partners co-trained with each opponent). To ask
"which type does a participant play like", every type needs a P1 policy against the very
opponent the participant faced: Pos-TE and Neg-TE P1 agents are trained here against each
shipped P2 artefact held frozen (30000 episodes, the opponent's seed, the shipped training
settings). Non-TE is the shipped partner; ``random`` is uniform play. ``build`` regenerates the
files bit for bit; their hashes are in ``agents/pretrained_p1/manifest.json``.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np

from agents import shipped
from agents.metrics import pair_metrics
from agents.opponent import ArtefactInfo, QTableOpponent, shipped_artefacts
from agents.qtable import as_stored, layout, load_artefact, save_artefact
from agents.selfplay import AgentSpec, TrainConfig, _Batch, _empty_logs, _logs_of
from agents.training import json_safe

#: The types inferred, in the order tables list them.
TYPES = ("non_te", "pos_te", "neg_te", "random")
TRAINED_TYPES = ("pos_te", "neg_te")
DIRECTORY = Path(__file__).parent / "pretrained_p1"
MANIFEST_NAME = "manifest.json"
CHECK_EPISODES = 5_000


def train_against(
    opponent: ArtefactInfo, agent_type: str, config: TrainConfig, seed: int | None = None
) -> tuple:
    """A P1 table of ``agent_type`` trained against ``opponent`` (frozen), and its evaluation;
    seeded by the opponent's seed unless ``seed`` is given (a held-out agent)."""
    seed = opponent.seed if seed is None else seed
    q_opponent, meta = load_artefact(opponent.path)
    lay = layout(meta["history"])
    seats = [(AgentSpec(agent_type), AgentSpec(opponent.agent_type, learns=False))]
    q = np.zeros((1, 2, lay.q_size))
    q[0, 1] = q_opponent
    batch = _Batch(seats, [seed], lay, q)
    training = _empty_logs(1, config.episodes)
    batch.play(0, config.episodes, config.episodes, config, training, True, None)
    q1 = as_stored(batch.q[0, 0])
    check = _Batch(seats, [seed], lay, np.stack([[q1, q_opponent]]))
    logs = _empty_logs(1, CHECK_EPISODES)
    check.play(0, CHECK_EPISODES, 0, config, logs, False, None)
    return batch.q[0, 0], json_safe(pair_metrics(_logs_of(logs, 0)))


def build(out: Path = DIRECTORY, config: TrainConfig = TrainConfig()) -> dict:
    """Train and store the Pos-TE and Neg-TE P1 agents of every shipped opponent."""
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for opponent in shipped_artefacts():
        for agent_type in TRAINED_TYPES:
            q, metrics = train_against(opponent, agent_type, config)
            spec = AgentSpec(agent_type)
            meta = {
                "agent_type": agent_type,
                "phi": spec.effective_phi,
                "history": config.history,
                "seed": opponent.seed,
                "episodes": config.episodes,
                "role": "p1",
                "opponent_sha256": opponent.sha256,
            }
            name = f"{agent_type}_vs_{opponent.pair}_seed{opponent.seed}_p2.npz"
            sha = save_artefact(out / name, q, meta)
            entries.append({**meta, "file": name, "sha256": sha, "metrics": metrics})
    manifest = {
        "description": "Pos-TE and Neg-TE P1 agents trained against each shipped P2 opponent "
        f"held frozen; `metrics` over {CHECK_EPISODES} evaluation episodes (ε = 0). Regenerate "
        "with `corridor opponents build-p1-types`.",
        "artefacts": entries,
    }
    (out / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def verify(directory: Path = DIRECTORY) -> list[str]:
    """Missing files or hashes differing from the manifest (empty if none): the shipped
    opponents' check, the manifests having one format."""
    return shipped.verify(directory)


@cache
def _entries() -> tuple[dict, ...]:
    path = DIRECTORY / MANIFEST_NAME
    if not path.exists():
        return ()
    return tuple(json.loads(path.read_text())["artefacts"])


@cache
def _load(path: str) -> QTableOpponent:
    return QTableOpponent(Path(path))


@cache
def p1_policy(agent_type: str, opponent_sha256: str) -> QTableOpponent:
    """The P1 agent of ``agent_type`` (non_te, pos_te, neg_te) for a shipped opponent."""
    if agent_type == "non_te":
        from agents.participants import partner_of

        return _load(str(partner_of(opponent_sha256).path))
    if agent_type not in TRAINED_TYPES:
        raise ValueError(f"no P1 table for type {agent_type!r}")
    for entry in _entries():
        if entry["agent_type"] == agent_type and entry["opponent_sha256"] == opponent_sha256:
            return _load(str(DIRECTORY / entry["file"]))
    raise LookupError(
        f"no {agent_type} P1 agent for opponent {opponent_sha256[:12]}: only the shipped "
        "opponents have one (`corridor opponents build-p1-types`)"
    )


@cache
def load_p1_artefact(path: str) -> QTableOpponent:
    """Any P1 artefact file (a trained Q-table), to play or to score moves with."""
    return _load(str(Path(path).resolve()))
