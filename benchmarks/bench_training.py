"""Training speed: episodes per second, and `corridor reproduce table1 --seeds 6` wall time.

All figures come from one run on one machine, so their ratios are comparable; absolute
seconds move with the machine's load. Writes results/training.json and results/training.md.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from harness import sized, smoke, write_json, write_markdown  # noqa: E402

from agents.selfplay import AgentSpec, TrainConfig, _stream_seed, train_runs  # noqa: E402
from tests.agents.reference import self_play  # noqa: E402

EPISODES = sized(30_000, 200)
BATCH_RUNS = sized(36, 2)
REPEATS = sized(3, 1)
#: A smoke run's Table I: one seed of few episodes (and no compile from an empty cache).
TABLE1_SMOKE = ["--seeds", "1", "--episodes", "200", "--eval-episodes", "20"]
PAIR = (AgentSpec("non_te"), AgentSpec("pos_te"))


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def plain_python_seconds_per_episode(episodes: int = sized(300, 20)) -> float:
    """The plain dict-based reading of the method (tests/agents/reference.py)."""
    kinds = [s.kind for s in PAIR]
    bonuses = [s.bonus for s in PAIR]
    phis = [s.effective_phi for s in PAIR]
    # training only (no evaluation), on the ε schedule of an EPISODES-long run
    seconds = _timed(
        lambda: self_play(kinds, bonuses, phis, _stream_seed(0), episodes, 0, horizon=EPISODES)
    )
    return seconds / episodes


def kernel_episodes_per_second(runs: int) -> float:
    config = TrainConfig(episodes=EPISODES, eval_episodes=1)
    seats, seeds = [PAIR] * runs, list(range(runs))
    train_runs(seats[:1], seeds[:1], TrainConfig(episodes=10, eval_episodes=1))  # compile/load
    seconds = min(_timed(lambda: train_runs(seats, seeds, config)) for _ in range(REPEATS))
    return runs * EPISODES / seconds


def table1_wall_seconds(cold: bool) -> float:
    """The real command in a fresh process; cold = with an empty numba cache (compiles)."""
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as tmp:
        if cold:
            env["NUMBA_CACHE_DIR"] = tmp
        command = [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())",
                   "reproduce", "table1", "--seeds", "6", "--out", tmp,
                   *sized([], TABLE1_SMOKE)]  # fmt: skip
        start = time.perf_counter()
        subprocess.run(command, check=True, env=env, cwd=ROOT, capture_output=True)
        return time.perf_counter() - start


def main() -> None:
    plain = plain_python_seconds_per_episode()
    one = kernel_episodes_per_second(1)
    batch = kernel_episodes_per_second(BATCH_RUNS)
    warm = min(table1_wall_seconds(cold=False) for _ in range(REPEATS))
    # A smoke run does not compile from an empty cache (a minute): the warm figure stands in.
    cold = warm if smoke() else table1_wall_seconds(cold=True)
    results = {
        "machine": {"cores": os.cpu_count(), "python": platform.python_version()},
        "plain_python_seconds_per_30000_episode_run": round(plain * EPISODES, 1),
        "kernel_episodes_per_second_one_run": round(one),
        "kernel_episodes_per_second_36_runs": round(batch),
        "table1_wall_seconds_warm_cache": round(warm, 2),
        "table1_wall_seconds_cold_compile": round(cold, 2),
        "speedup_36_runs_vs_plain_python": round(batch * plain),
        "goal": "corridor reproduce table1 --seeds 6 under 20 s wall time",
    }
    write_json("training", results)
    plain_run = results["plain_python_seconds_per_30000_episode_run"]
    speedup = results["speedup_36_runs_vs_plain_python"]
    lines = [
        "# Training speed",
        "",
        "Self-play Non-TE vs Pos-TE, n = 5, one run of `benchmarks/bench_training.py` "
        f"on {results['machine']['cores']} cores.",
        "",
        "| measure | value |",
        "|---|---|",
        f"| plain Python (dict tables, tests/agents/reference.py), one 30000-episode run "
        f"(extrapolated from 300 episodes) | {plain_run} s |",
        f"| compiled kernel, one run | {one:,.0f} episodes/s |",
        f"| compiled kernel, 36 runs threaded over the cores | {batch:,.0f} episodes/s |",
        f"| `corridor reproduce table1 --seeds 6` (36 x 30000 episodes + evaluation), "
        f"numba cache warm | {warm:.2f} s |",
        f"| the same with an empty numba cache (compiles first; `make install` does that once) "
        f"| {cold:.2f} s |",
        f"| speed-up of the 36-run batch over plain Python | {speedup:,}x |",
        "",
        "Goal: Table I in under 20 s of wall time.",
        "",
    ]  # fmt: skip
    write_markdown("training", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
