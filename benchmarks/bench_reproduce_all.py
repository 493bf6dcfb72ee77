"""Wall time of `corridor reproduce all` (6 seeds x 30000 episodes), the whole simulation section.

Runs the real command in a fresh process with the numba cache warm (as a developer re-running
it would) and records the total and each experiment's share. ``--out DIR`` keeps the outputs
(docs/reproduction is written this way, so the recorded time is that of the committed outputs);
by default they go to a temporary folder. Writes results/reproduce_all.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
ROOT = HERE.parent
GOAL_SECONDS = 300  # "finishes in minutes, not hours"


def reproduce_all(out: Path) -> tuple[float, dict]:
    command = [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())",
               "reproduce", "all", "--seeds", "6", "--out", str(out)]  # fmt: skip
    start = time.perf_counter()
    subprocess.run(command, check=True, cwd=ROOT, capture_output=True)
    wall = time.perf_counter() - start
    return wall, json.loads((out / "all.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, help="keep the outputs here (default: a temp folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = (args.out or Path(tmp)).resolve()
        wall, summary = reproduce_all(out)
    results = {
        "machine": {"cores": os.cpu_count(), "python": platform.python_version()},
        "command": "corridor reproduce all --seeds 6 --out DIR",
        "episodes": summary["config"]["episodes"],
        "eval_episodes": summary["config"]["eval_episodes"],
        "process_wall_seconds": round(wall, 2),
        "inside_command_wall_seconds": summary["wall_seconds"],
        "experiment_wall_seconds": {
            k: v["wall_seconds"] for k, v in summary["experiments"].items()
        },
        "goal_seconds": GOAL_SECONDS,
        "meets_goal": wall < GOAL_SECONDS,
    }
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "reproduce_all.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = [
        "# `corridor reproduce all`",
        "",
        f"6 seeds x {results['episodes']} episodes, every experiment of the paper's simulation "
        f"section, on {results['machine']['cores']} cores, numba cache warm.",
        "",
        "| measure | seconds |",
        "|---|---|",
        f"| whole command, fresh process | {results['process_wall_seconds']} |",
        *(f"| {name} | {s} |" for name, s in results["experiment_wall_seconds"].items()),
        "",
        "Pairs several experiments share (Table I's) are trained once, by the first that needs "
        f"them. Goal: under {GOAL_SECONDS} s.",
        "",
    ]
    (HERE / "results" / "reproduce_all.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
