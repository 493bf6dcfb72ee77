"""Wall time of `corridor reproduce highway`: the default sweep's, and the paper's protocol's.

Default: runs the real command in a fresh process (into --out, by default a temporary folder, so
every run is trained) and times it. The default sweep takes hours on 2 shared cores: run it
under `nice -n 19`. `--from-runs DIR` instead reads the run files of a sweep, finished or
stopped early (each holds its own wall time and the load average at its start and end), and
scales the measured rate up to the whole default sweep and to the paper's protocol
(11 values of d x 30 seeds). Both write results/highway.json and results/highway.md, next to
the per-part CPU times of bench_highway_parts.py. Needs the deep-RL extra (`make drl`).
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
import time
from pathlib import Path

from harness import sized, write_json, write_markdown

HERE = Path(__file__).parent
ROOT = HERE.parent
PAPER_D = "-10,-8,-6,-4,-2,0,2,4,6,8,10"
PAPER_SEEDS = 30
#: A smoke run's sweep: one run of a few dozen steps (SweepConfig's fields; {}: its defaults).
SWEEP = sized({}, {"d_values": (2.0,), "seeds": 1, "steps": 30, "eval_episodes": 1,
                   "curve_every": 30})  # fmt: skip
#: The command's options for SWEEP.
SWEEP_OPTIONS = sized([], ["--d", "2", "--seeds", "1", "--steps", "30", "--eval-episodes", "1",
                           "--curve-every", "30", "--workers", "1"])  # fmt: skip


def measure(out: Path) -> float:
    """Wall seconds of the whole default command."""
    command = [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())",
               "reproduce", "highway", "--out", str(out), *SWEEP_OPTIONS]  # fmt: skip
    start = time.perf_counter()
    subprocess.run(command, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="sweep folder (default: a temporary one)")
    parser.add_argument("--from-runs", type=Path, metavar="DIR",
                        help="read DIR/highway-runs/ instead of running")  # fmt: skip
    parser.add_argument("--conditions", default="2 worker processes at niceness 19",
                        help="how the measured sweep ran (workers, niceness)")  # fmt: skip
    args = parser.parse_args()
    if importlib.util.find_spec("jax") is None:
        print("bench_highway: skipped, the deep-RL extra is not installed (make drl)")
        return
    from agents.experiments.highway import SweepConfig

    config = SweepConfig(**SWEEP)
    if args.from_runs:
        wall = None
        paths = sorted((args.from_runs / "highway-runs").glob("d*-seed*.json"))
        runs = [json.loads(p.read_text()) for p in paths]
        runs = [r for r in runs if r["config"] == config.run_config()]
    else:
        with tempfile.TemporaryDirectory() as tmp:
            out = args.out or Path(tmp)
            wall = measure(out)
            runs = json.loads((out / "highway.json").read_text())["runs"]
    if not runs:
        sys.exit(f"bench_highway: no runs of the default configuration in {args.from_runs}")
    seconds = [r["wall_seconds"] for r in runs]
    loads = [r["load_average"][when][0] for r in runs for when in ("start", "end")]
    mean_run = sum(seconds) / len(seconds)
    per_sweep = len(config.d_values) * config.seeds
    parts = json.loads((HERE / "results" / "highway_parts.json").read_text())
    quiet_ms = parts["training_step_ms"]["after"]
    eval_steps = config.eval_episodes * 25 * config.evaluations()
    quiet_run = (config.steps + eval_steps) * quiet_ms / 1e3
    paper_runs = len(PAPER_D.split(",")) * PAPER_SEEDS
    results = {
        "machine": {"cores": os.cpu_count(), "python": platform.python_version()},
        "config": {
            "d_values": config.d_values,
            "seeds": config.seeds,
            "steps": config.steps,
            "eval_episodes": config.eval_episodes,
            "curve_every": config.curve_every,
            "env_id": config.env_id,
        },
        "what": "the whole default sweep" if wall else f"{len(runs)} of its {per_sweep} runs",
        "wall_seconds": wall,
        "runs": len(runs),
        "run_seconds": seconds,
        "conditions": args.conditions,
        "run_steps_per_second": config.steps / mean_run,
        "load_average_1min": {
            "min": min(loads),
            "mean": sum(loads) / len(loads),
            "max": max(loads),
        },
        "default_sweep_hours_1_worker_at_measured_rate": per_sweep * mean_run / 3600,
        "quiet_core_run_seconds": quiet_run,
        "paper_protocol_core_hours_quiet": paper_runs * quiet_run / 3600,
        "paper_protocol_core_hours_measured": paper_runs * mean_run / 3600,
    }
    write_json("highway", results)
    load = results["load_average_1min"]
    lines = [
        "# `corridor reproduce highway`: where the time goes, and how long a sweep takes",
        "",
        "## A training step, part by part (bench_highway_parts.py)",
        "",
        *(HERE / "results" / "highway_parts.md").read_text().splitlines()[2:],
        "",
        "## The sweep (bench_highway.py)",
        "",
        f"Default sweep: {len(config.d_values)} values of d x {config.seeds} seeds on "
        f"{config.env_id}, {config.steps} training steps per run, a greedy evaluation on "
        f"{config.eval_episodes} common episodes every {config.curve_every} steps and at the end. "
        f"Measured: {results['what']}, {args.conditions} on {os.cpu_count()} cores shared "
        "with other engineers' jobs; each run's wall time as its run file records it.",
        "",
        "| measure | value |",
        "|---|---|",
        *([f"| wall time of the command | {wall / 60:.1f} min |"] if wall else []),
        f"| one run (train + evaluate), min / mean / max | {min(seconds) / 60:.0f} / "
        f"{mean_run / 60:.0f} / {max(seconds) / 60:.0f} min |",
        f"| training steps per second of a run (its steps over its wall time, evaluations "
        f"included) | {results['run_steps_per_second']:.1f} |",
        f"| 1-min load average at the runs' starts and ends, min / mean / max | "
        f"{load['min']:.1f} / {load['mean']:.1f} / {load['max']:.1f} |",
        f"| the whole default sweep ({per_sweep} runs) at that rate, one run at a time | "
        f"{results['default_sweep_hours_1_worker_at_measured_rate']:.1f} h |",
        f"| one run on a quiet core, from the per-part CPU times above | "
        f"{quiet_run / 60:.0f} min |",
        f"| the paper's protocol ({paper_runs} runs), core-hours on quiet cores | "
        f"{results['paper_protocol_core_hours_quiet']:.0f} |",
        f"| the paper's protocol, core-hours at this machine's measured rate | "
        f"{results['paper_protocol_core_hours_measured']:.0f} |",
        "",
        "The load average counts other engineers' jobs on the same 2 cores; at niceness 19 the "
        "sweep yields to them, so the measured rate says as much about the machine as about "
        "the code. The paper's protocol, on one machine of N cores (wall time about the "
        "core-hours above / N), or on M machines of N cores each, then gathered:",
        "",
        "```sh",
        f"corridor reproduce highway --d={PAPER_D} --seeds {PAPER_SEEDS} --workers N --out OUT",
        f"corridor reproduce highway --d={PAPER_D} --seeds {PAPER_SEEDS} --workers N "
        "--shard i/M --out OUT-i   # on machine i",
        f"corridor reproduce highway --d={PAPER_D} --seeds {PAPER_SEEDS} --merge OUT-1 ... OUT-M "
        "--out OUT",
        "```",
        "",
    ]  # fmt: skip
    write_markdown("highway", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
