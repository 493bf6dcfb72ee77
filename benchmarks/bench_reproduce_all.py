"""Wall time of `corridor reproduce all` (6 seeds x 30000 episodes) for each TE reading.

Runs the real command in a fresh process with the numba cache warm (as a developer re-running
it would), all three readings of TE's P− side by side as docs/reproduction is made, and records
each reading's time inside the command and each experiment's share. The machine is shared: it
first waits for a quiet machine (harness.wait_until_quiet) and records the load before and
after, and the command's CPU seconds, which others' work inflates less than the wall time.
``--out DIR`` keeps the outputs (docs/reproduction is written this way, so the recorded times
are those of the committed pages); by default they go to a temporary folder. Writes
results/reproduce_all.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import sized, wait_until_quiet, write_json, write_markdown

HERE = Path(__file__).parent
ROOT = HERE.parent
READINGS = sized(("reachable", "all", "flat"), ("reachable",))
SEEDS = sized(6, 1)
#: The command's size: its defaults, or a smoke run's few episodes.
SIZE = ["--seeds", str(SEEDS), *sized([], ["--episodes", "100", "--eval-episodes", "10"])]
GOAL_SECONDS = 60  # per reading, on the 2 shared cores


def reproduce_all(out: Path) -> tuple[float, float, list[dict]]:
    """Wall and CPU seconds of the whole command, and each reading's all.json."""
    command = [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())",
               "reproduce", "all", *SIZE, "--te-marginal", *READINGS,
               "--out", str(out)]  # fmt: skip
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(command, check=True, cwd=ROOT, capture_output=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    folders = [out, *(out / r for r in READINGS[1:])]
    return wall, cpu, [json.loads((f / "all.json").read_text()) for f in folders]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, help="keep the outputs here (default: a temp folder)")
    args = parser.parse_args()
    machine_before = wait_until_quiet()
    with tempfile.TemporaryDirectory() as tmp:
        out = (args.out or Path(tmp)).resolve()
        wall, cpu, summaries = reproduce_all(out)
    results = {
        "machine": {"cores": os.cpu_count(), "python": platform.python_version()},
        "command": f"corridor reproduce all {' '.join(SIZE)} --te-marginal {' '.join(READINGS)} "
        "--out DIR",
        "niceness": os.nice(0),
        "episodes": summaries[0]["config"]["episodes"],
        "eval_episodes": summaries[0]["config"]["eval_episodes"],
        "machine_before": machine_before,
        "load_average_after": os.getloadavg()[0],
        "process_wall_seconds": round(wall, 2),
        "process_cpu_seconds": round(cpu, 2),
        "readings": {
            s["config"]["te_marginal"]: {
                "wall_seconds": s["wall_seconds"],
                "experiment_wall_seconds": {
                    k: v["wall_seconds"] for k, v in s["experiments"].items()
                },
            }
            for s in summaries
        },
        "goal_seconds_per_reading": GOAL_SECONDS,
        "meets_goal": all(s["wall_seconds"] < GOAL_SECONDS for s in summaries),
    }
    write_json("reproduce_all", results)
    readings = results["readings"]
    experiments = next(iter(readings.values()))["experiment_wall_seconds"]
    lines = [
        "# `corridor reproduce all`",
        "",
        f"{SEEDS} seeds x {results['episodes']} episodes, every experiment of the paper's "
        "simulation section, for each reading of TE's P− in one fresh process "
        f"(`{results['command']}`), on {results['machine']['cores']} cores, numba cache warm, "
        f"at niceness {results['niceness']}. The machine is shared: before the run others kept "
        f"{machine_before['others_busy']:.0%} of the cores busy (1-min load average "
        f"{machine_before['load_average']:.2f}), after it the load average was "
        f"{results['load_average_after']:.2f}.",
        "",
        "| measure (seconds) | " + " | ".join(f"`{r}`" for r in readings) + " |",
        "|---|" + "---|" * len(readings),
        "| whole reading, inside the command | "
        + " | ".join(str(v["wall_seconds"]) for v in readings.values())
        + " |",
        *(
            f"| {name} | "
            + " | ".join(str(v["experiment_wall_seconds"][name]) for v in readings.values())
            + " |"
            for name in experiments
        ),
        "",
        f"The whole command took {results['process_wall_seconds']} s in its fresh process "
        f"(start-up and all three readings), {results['process_cpu_seconds']} s of CPU. Pairs "
        "several experiments share (Table I's) are trained once per reading, by the first "
        f"that needs them. Goal: under {GOAL_SECONDS} s per reading.",
        "",
    ]
    write_markdown("reproduce_all", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
