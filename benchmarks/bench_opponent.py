"""Opponent decision latency as the server sees it: a state in, probabilities, TE, action out.

Writes results/opponent.json and results/opponent.md.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent))

from harness import sized, write_json, write_markdown  # noqa: E402

from agents.opponent import shipped_artefacts  # noqa: E402
from agents.rules import OBJECTIVES, TURNS, next_column  # noqa: E402

DECISIONS = sized(20_000, 200)


def random_states(rng: np.random.Generator, n: int):
    """Reachable (objective, own path, other path) at uniformly drawn turns."""
    states = []
    for _ in range(n):
        turn = int(rng.integers(TURNS))
        paths = []
        for _seat in range(2):
            path = [int(rng.integers(5))]
            for _ in range(turn):
                path.append(next_column(path[-1], int(rng.integers(3))))
            paths.append(path)
        states.append((OBJECTIVES[int(rng.integers(2))], *paths))
    return states


def main() -> None:
    rng = np.random.default_rng(0)
    infos = shipped_artefacts()
    start = time.perf_counter()
    opponents = [info.load() for info in infos]
    load_ms = (time.perf_counter() - start) / len(infos) * 1e3
    states = random_states(rng, DECISIONS)
    latencies = np.empty(DECISIONS)
    for k, (objective, own, other) in enumerate(states):
        opponent = opponents[k % len(opponents)]
        t0 = time.perf_counter()
        opponent.decide(objective, own, other, rng)
        latencies[k] = time.perf_counter() - t0
    us = latencies * 1e6
    results = {
        "artefacts": len(infos),
        "load_ms_per_artefact": round(load_ms, 2),
        "decisions": DECISIONS,
        "decide_us_p50": round(float(np.percentile(us, 50)), 1),
        "decide_us_p99": round(float(np.percentile(us, 99)), 1),
        "decide_us_max": round(float(us.max()), 1),
    }
    write_json("opponent", results)
    lines = [
        "# Opponent decision latency",
        "",
        f"{DECISIONS} decisions at random reachable states over the {len(infos)} shipped "
        "opponents (`QTableOpponent.decide`: probabilities, TE and a sampled action).",
        "",
        "| measure | value |",
        "|---|---|",
        f"| load one artefact | {load_ms:.1f} ms |",
        f"| decide, p50 | {results['decide_us_p50']} µs |",
        f"| decide, p99 | {results['decide_us_p99']} µs |",
        f"| decide, max | {results['decide_us_max']} µs |",
        "",
    ]
    write_markdown("opponent", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
