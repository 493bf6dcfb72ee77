"""Wall time of the default `corridor reproduce highway` sweep, with the load it ran under.

Runs the real command in a fresh process (into --out, by default a temporary folder, so every
run is trained), samples the load average every 30 s, and writes results/highway.json and
results/highway.md. The sweep takes about an hour on 2 quiet cores: run it under `nice -n 19`
on a shared machine. `--from-runs DIR` instead summarises the run files of a sweep that was
stopped early (each holds its own wall time and the load at its start and end). Needs the
deep-RL extra (`make drl`); without it, says so and exits.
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


def measure(out: Path) -> tuple[float, list[float], int]:
    """(wall seconds, 1-min load averages seen, runs already there) of the whole command."""
    before = len(list((out / "highway-runs").glob("*.json")))
    command = [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())",
               "reproduce", "highway", "--out", str(out)]  # fmt: skip
    loads, stop = [os.getloadavg()[0]], threading.Event()
    threading.Thread(target=sample_load, args=(loads, stop), daemon=True).start()
    start = time.perf_counter()
    subprocess.run(command, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    stop.set()
    return wall, [*loads, os.getloadavg()[0]], before


def from_runs(out: Path) -> tuple[float, list[float], list[dict]]:
    """(span from the first run's start to the last one's end, loads at their ends, runs)."""
    paths = sorted((out / "highway-runs").glob("*.json"))
    runs = [json.loads(p.read_text()) for p in paths]
    ends = [p.stat().st_mtime for p in paths]
    span = max(ends) - min(e - r["wall_seconds"] for e, r in zip(ends, runs, strict=True))
    loads = [r["load_average"][when][0] for r in runs for when in ("start", "end")]
    return span, loads, runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="sweep folder (default: a temporary one)")
    parser.add_argument("--from-runs", type=Path, metavar="DIR",
                        help="summarise DIR/highway-runs/ instead of running")  # fmt: skip
    args = parser.parse_args()
    if importlib.util.find_spec("jax") is None:
        print("bench_highway: skipped, the deep-RL extra is not installed (make drl)")
        return
    from agents.experiments.highway import SweepConfig

    config = SweepConfig()
    if args.from_runs:
        wall, loads, runs = from_runs(args.from_runs)
        how, before = f"stopped after {len(runs)} of {config.seeds * len(config.d_values)} runs", 0
    else:
        with tempfile.TemporaryDirectory() as tmp:
            out = args.out or Path(tmp)
            wall, loads, before = measure(out)
            runs = json.loads((out / "highway.json").read_text())["runs"]
        how = "the whole default sweep"
    seconds = [r["wall_seconds"] for r in runs]
    trained = len(runs) - before
    results = {
        "machine": {"cores": os.cpu_count(), "python": platform.python_version()},
        "command": "corridor reproduce highway (defaults), 2 worker processes, nice -n 19",
        "what": how,
        "config": {
            "d_values": config.d_values,
            "seeds": config.seeds,
            "steps": config.steps,
            "eval_episodes": config.eval_episodes,
            "env_id": config.env_id,
        },
        "runs": len(runs),
        "runs_already_there": before,
        "wall_seconds": round(wall, 1),
        "run_seconds": seconds,
        "training_steps_per_second_all_workers": round(trained * config.steps / wall, 1),
        "load_average_1min": {
            "min": min(loads),
            "mean": round(sum(loads) / len(loads), 2),
            "max": max(loads),
        },
    }
    (HERE / "results" / "highway.json").write_text(json.dumps(results, indent=2) + "\n")
    load = results["load_average_1min"]
    lines = [
        "# `corridor reproduce highway`: wall time of the default sweep",
        "",
        f"{how.capitalize()}: {len(config.d_values)} values of d x {config.seeds} seeds on "
        f"{config.env_id}, {config.steps} training steps + {config.eval_episodes} evaluation "
        f"episodes per run, 2 worker processes at niceness 19, "
        f"{results['machine']['cores']} cores shared with other engineers' jobs.",
        "",
        "| measure | value |",
        "|---|---|",
        f"| wall time ({'first run start to last run end' if args.from_runs else 'the command'})"
        f" | {wall / 60:.1f} min for {len(runs)} runs |",
        f"| one run (train + evaluate), min / mean / max | {min(seconds):.0f} / "
        f"{sum(seconds) / len(seconds):.0f} / {max(seconds):.0f} s |",
        f"| training steps per second, both workers together | "
        f"{results['training_steps_per_second_all_workers']} |",
        f"| 1-min load average during the sweep, min / mean / max | {load['min']:.1f} / "
        f"{load['mean']:.1f} / {load['max']:.1f} |",
        "",
        "The load average counts other engineers' jobs on the same 2 cores; at niceness 19 the "
        "sweep yields to them, so its wall time says as much about the machine as about the "
        "code. An estimate, not measured here: at the ~48 steps/s highway-fast-v0 makes on one "
        "quiet core, 21 runs of 6300 steps on 2 cores take about 25 minutes.",
        "",
    ]  # fmt: skip
    (HERE / "results" / "highway.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
