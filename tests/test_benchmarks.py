"""Every benchmark script runs: each at a tiny size (``CORRIDOR_BENCH_SMOKE``, benchmarks/
harness.py), writing its results to a temporary folder, never to benchmarks/results/."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"

#: script: the result files it writes.
SMOKED = {
    "bench_make_test.py": ["make_test.json", "make_test.md"],
    "bench_opponent.py": ["opponent.json", "opponent.md"],
    "bench_pairs_study.py": ["pairs_study.json", "pairs_study.md"],
    "bench_report.py": ["report.json", "report.md"],
    "bench_robot.py": ["robot.json", "robot.md"],
    "bench_types_populations.py": ["types_populations.json", "types_populations.md"],
    "bench_types_live.py": ["types_live.json", "types_live.md"],
}
#: The server and training benchmarks, not yet given a smoke size (issue 27).
PENDING = {
    "bench_types.py",  # a real server and HTTP bots: 47 s even at its smoke size (issue 32)
    "bench_highway_parts.py",  # Highway's steps/s per part: a deep-RL run (issue 33)
    "bench_glmm.py",  # issue 29's cases (slopes, pairs of 100) take minutes even without R
    "bench_power.py",  # its searches: a minute of fits even at their smallest (issue 29)
    "bench_clmm.py",  # the CLMM fits at paper and 300-participant size, with R beside
    "bench_admin_under_load.py", "bench_console.py", "bench_driver.py", "bench_first_moves.py",
    "bench_highway.py", "bench_load.py", "bench_move_in_process.py", "bench_reproduce_all.py",
    "bench_scaleout.py", "bench_training.py", "bench_turn_latency.py", "bench_withdrawal.py",
}  # fmt: skip


def test_every_benchmark_script_is_smoked_or_named_as_pending():
    scripts = {path.name for path in BENCHMARKS.glob("bench_*.py")}
    assert scripts == set(SMOKED) | PENDING
    assert not set(SMOKED) & PENDING


def _results_state() -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (BENCHMARKS / "results").iterdir()}


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SMOKED))
def test_the_benchmark_runs_at_a_tiny_size(script, tmp_path):
    before = _results_state()
    env = {**os.environ, "CORRIDOR_BENCH_SMOKE": str(tmp_path), "PYTHONPATH": str(ROOT)}
    run = subprocess.run(
        [sys.executable, str(BENCHMARKS / script)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    for name in SMOKED[script]:
        assert (tmp_path / name).stat().st_size > 0, name
    assert _results_state() == before  # benchmarks/results/ untouched
