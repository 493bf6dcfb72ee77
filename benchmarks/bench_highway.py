"""Wall time of the default `corridor reproduce highway` sweep, with the load it ran under.

Runs the real command in a fresh process (into --out, by default a temporary folder, so every
run is trained), samples the load average every 30 s, and writes results/highway.json and
results/highway.md. The sweep takes about an hour: run it under `nice -n 19` on a shared
machine. Needs the deep-RL extra (`make drl`); without it, says so and exits.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).parent
ROOT = HERE.parent


def sample_load(samples: list, stop: threading.Event, every: float = 30.0) -> None:
    while not stop.wait(every):
        samples.append(os.getloadavg()[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="sweep folder (default: a temporary one)")
    args = parser.parse_args()
    if importlib.util.find_spec("jax") is None:
        print("bench_highway: skipped, the deep-RL extra is not installed (make drl)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        before = sorted(p.name for p in (out / "highway-runs").glob("*.json"))
        command = [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())",
                   "reproduce", "highway", "--out", str(out)]  # fmt: skip
        loads, stop = [os.getloadavg()[0]], threading.Event()
        sampler = threading.Thread(target=sample_load, args=(loads, stop), daemon=True)
        sampler.start()
        start = time.perf_counter()
        subprocess.run(command, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        stop.set()
        loads.append(os.getloadavg()[0])
        result = json.loads((out / "highway.json").read_text())
    runs = result["runs"]
    config = result["config"]
    steps = config["steps"] * len(runs)
    results = {
        "machine": {"cores": os.cpu_count(), "python": platform.python_version()},
        "niceness": os.nice(0),
        "command": "corridor reproduce highway (defaults)",
        "config": config,
        "runs": len(runs),
        "runs_already_there": len(before),
        "wall_seconds": round(wall, 1),
        "run_seconds": [r["wall_seconds"] for r in runs],
        "training_steps_per_second_all_workers": round(steps / wall, 1) if not before else None,
        "load_average_1min": {
            "min": min(loads),
            "mean": round(sum(loads) / len(loads), 2),
            "max": max(loads),
        },
    }
    (HERE / "results" / "highway.json").write_text(json.dumps(results, indent=2) + "\n")
    seconds = results["run_seconds"]
    load = results["load_average_1min"]
    lines = [
        "# `corridor reproduce highway`: the default sweep",
        "",
        f"{len(runs)} runs ({len(config['d_values'])} values of d x {config['seeds']} seeds) on "
        f"{config['env_id']}, {config['steps']} training steps + {config['eval_episodes']} "
        f"evaluation episodes each, 2 worker processes, niceness {results['niceness']}, "
        f"{results['machine']['cores']} cores shared with other work.",
        "",
        "| measure | value |",
        "|---|---|",
        f"| wall time of the command | {wall / 60:.1f} min |",
        f"| runs already finished when it started (not retrained) | {len(before)} |",
        f"| one run (train + evaluate), min / mean / max | {min(seconds):.0f} / "
        f"{sum(seconds) / len(seconds):.0f} / {max(seconds):.0f} s |",
        f"| training steps per second, both workers together | "
        f"{results['training_steps_per_second_all_workers']} |",
        f"| 1-min load average during the run, min / mean / max | {load['min']:.1f} / "
        f"{load['mean']:.1f} / {load['max']:.1f} |",
        "",
        "The load average counts other engineers' jobs on the same 2 cores; at niceness 19 the "
        "sweep yields to them, so its wall time says as much about the machine as about the code.",
        "",
    ]  # fmt: skip
    (HERE / "results" / "highway.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
