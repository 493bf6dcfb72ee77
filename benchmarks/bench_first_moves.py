"""A study's first moves against each opponent: do they wait for its artefact to load?

Serves ``corridor serve`` (SQLite, one worker, the shipped opponents: three artefacts of each
kind) and, a few seconds after it is up, lets simulated participants play one after another,
each three blocks of two rounds at machine speed. Each block's first move is the first against
that block's opponent; until the nine artefacts are loaded some of them load the artefact
first, on the event loop. Reports the server's own time (Server-Timing) of the blocks' first
moves and of the other moves. ``--before REF`` serves commit REF too, in the same run.

Writes results/first_moves.json and results/first_moves.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from harness import served_versions, sized, wait_until_quiet, write_json, write_markdown  # noqa: E402

from agents.participants import Timing  # noqa: E402
from bots import sim_study  # noqa: E402
from bots.driver import Simulation, policy_named, simulate  # noqa: E402
from bots.local import LocalServer  # noqa: E402

PARTICIPANTS = sized(12, 1)
ROUNDS = 2  # per block, 3 blocks, no practice: 30 moves a participant
MOVES = 3 * ROUNDS * 5
#: After the server is up: a study's first participant rarely arrives in its first second.
SETTLE_SECONDS = sized(3.0, 0.0)
EAGER = replace(policy_named("non_te_one"), timing=Timing(timeout_share=0.0))


def run(folder: Path, source: Path | None) -> dict:
    protocol = sim_study.sim_protocol(ROUNDS, practice=0, turn_seconds=30.0)
    with LocalServer(folder, protocol, None, 1, source) as server:
        time.sleep(SETTLE_SECONDS)
        sim = Simulation(
            server.base_url, server.study, PARTICIPANTS, EAGER, concurrency=1, seed=1,
            time_scale=0.0, admin_token=server.admin_token, processes=1, simulated=False
        )  # fmt: skip
        _records, tally = simulate(sim)
    ms = np.array(tally.server_latencies) * 1000
    assert len(ms) == PARTICIPANTS * MOVES, len(ms)  # one at a time: in the order played
    first = np.zeros(len(ms), dtype=bool)
    first[:: ROUNDS * 5] = True  # each block's first move
    return {
        "first_moves_ms": [round(float(x), 2) for x in ms[first]],
        "first_move_max_ms": float(ms[first].max()),
        "first_moves_over_10_ms": int((ms[first] > 10).sum()),
        "other_moves_p50_ms": float(np.percentile(ms[~first], 50)),
        "other_moves_max_ms": float(ms[~first].max()),
    }


def markdown(out: dict) -> str:
    runs = out["runs"]
    lines = [
        "# A study's first moves against each opponent",
        "",
        "`corridor serve` (SQLite, one worker, the nine shipped artefacts), "
        f"{SETTLE_SECONDS:.0f} s after it is up: {PARTICIPANTS} simulated participants one after "
        f"another, each {MOVES} moves at machine speed (`benchmarks/bench_first_moves.py`, one "
        "run). A block's first move is the first against its opponent. Server time "
        "(Server-Timing).",
        "",
        f"Load average before: {out['load_average']:.2f}.",
        "",
        "| measure | " + " | ".join(runs) + " |",
        "|---|" + "---:|" * len(runs),
    ]
    rows = (
        ("blocks' first moves, slowest (ms)", "first_move_max_ms", "{:.1f}"),
        (f"blocks' first moves over 10 ms (of {3 * PARTICIPANTS})", "first_moves_over_10_ms", "{}"),
        ("other moves, p50 (ms)", "other_moves_p50_ms", "{:.2f}"),
        ("other moves, slowest (ms)", "other_moves_max_ms", "{:.1f}"),
    )
    for label, key, form in rows:
        cells = " | ".join(form.format(r[key]) for r in runs.values())
        lines.append(f"| {label} | {cells} |")
    lines += ["", "Blocks' first moves in the order played (ms):", ""]
    for version, r in runs.items():
        lines.append(f"- {version}: " + ", ".join(f"{x:.1f}" for x in r["first_moves_ms"]))
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", metavar="REF", help="also serve commit REF, in this run")
    args = parser.parse_args()
    versions = served_versions(args.before)
    machine = wait_until_quiet()
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k, (version, source) in enumerate(versions):
            runs[version] = run(Path(tmp) / f"run-{k}", source)
            print(version, json.dumps(runs[version]), flush=True)
    out = {"load_average": machine["load_average"], "runs": runs}
    write_json("first_moves", out)
    write_markdown("first_moves", markdown(out))
    print(markdown(out))


if __name__ == "__main__":
    main()
