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
    "bench_admin_under_load.py": ["admin_under_load.json", "admin_under_load.md"],
    "bench_clmm.py": ["clmm.json", "clmm.md"],
    "bench_console.py": ["console.json", "console.md"],
    "bench_driver.py": ["driver.json", "driver.md"],
    "bench_first_moves.py": ["first_moves.json", "first_moves.md"],
    "bench_glmm.py": ["glmm.json", "glmm.md"],
    "bench_highway.py": ["highway.json", "highway.md"],
    "bench_highway_parts.py": ["highway_parts.json", "highway_parts.md"],
    "bench_load.py": ["load.json", "load.md"],
    "bench_move_in_process.py": ["move_in_process.json", "move_in_process.md"],
    "bench_make_test.py": ["make_test.json", "make_test.md"],
    "bench_opponent.py": ["opponent.json", "opponent.md"],
    "bench_pairs_study.py": ["pairs_study.json", "pairs_study.md"],
    "bench_power.py": ["power.json", "power.md", "power.png"],
    "bench_report.py": ["report.json", "report.md"],
    "bench_reproduce_all.py": ["reproduce_all.json", "reproduce_all.md"],
    "bench_robot.py": ["robot.json", "robot.md"],
    "bench_scaleout.py": ["scaleout.json", "scaleout.md"],
    "bench_training.py": ["training.json", "training.md"],
    "bench_turn_latency.py": ["turn_latency.json", "turn_latency.md"],
    "bench_types.py": ["types.json", "types.md"],
    "bench_types_live.py": ["types_live.json", "types_live.md"],
    "bench_types_populations.py": ["types_populations.json", "types_populations.md"],
    "bench_withdrawal.py": ["withdrawal.json", "withdrawal.md"],
}

#: The scripts on PostgreSQL: they share the session's cluster (harness.postgres), instead of
#: each starting one (initdb and start: seconds each).
POSTGRES = {"bench_driver.py", "bench_move_in_process.py", "bench_scaleout.py",
            "bench_turn_latency.py", "bench_withdrawal.py"}  # fmt: skip


def test_every_benchmark_script_is_smoked():
    assert {path.name for path in BENCHMARKS.glob("bench_*.py")} == set(SMOKED)


def _results_state() -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (BENCHMARKS / "results").iterdir()}


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SMOKED))
def test_the_benchmark_runs_at_a_tiny_size(script, tmp_path, request):
    before = _results_state()
    results, cwd = tmp_path / "results", tmp_path / "cwd"
    cwd.mkdir()
    env = {**os.environ, "CORRIDOR_BENCH_SMOKE": str(results), "PYTHONPATH": str(ROOT)}
    if script in POSTGRES:
        env["CORRIDOR_BENCH_POSTGRES"] = str(request.getfixturevalue("postgres").folder)
    run = subprocess.run(
        [sys.executable, str(BENCHMARKS / script)],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    for name in SMOKED[script]:
        assert (results / name).stat().st_size > 0, name
    assert _results_state() == before  # benchmarks/results/ untouched
    assert not list(cwd.iterdir())  # nothing left in the folder it ran in
