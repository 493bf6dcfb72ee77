"""Scale-out: one uvicorn worker on SQLite against several workers on PostgreSQL, in one run.

Each configuration serves ``corridor serve`` in a child process (the shipped opponents, a short
protocol with no waits) and the same simulated participants play it through over HTTP as fast
as the server answers (``time_scale`` 0: the server is the bottleneck). PostgreSQL is a
throwaway cluster of Debian's binaries (tests/postgres.py). The machine is small (see
``machine``), so the worker count that pays is bounded by its cores.

Writes results/scaleout.json and results/scaleout.md.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent))

from agents.participants import Timing  # noqa: E402
from bots import sim_study  # noqa: E402
from bots.driver import Simulation, policy_named, simulate  # noqa: E402
from bots.local import LocalServer  # noqa: E402
from tests.postgres import PostgresCluster, binaries  # noqa: E402

PARTICIPANTS = 24
ROUNDS = 10  # per block; 3 blocks, no practice: 150 moves per participant
#: Leaves no turn to time out: a deliberate timeout waits out the 30 s turn and measured the
#: wait, not the server (the first runs' few turns/s).
EAGER = replace(policy_named("non_te_one"), timing=Timing(timeout_share=0.0))
CONFIGS = (("sqlite", 1), ("postgresql", 1), ("postgresql", 2))  # 2 cores: 2 workers


def run_one(folder: Path, url: str | None, workers: int) -> dict:
    os.environ["CORRIDOR_WORKERS"] = str(workers)  # read by the server's Settings
    protocol = sim_study.sim_protocol(ROUNDS, practice=0, turn_seconds=30.0)
    with LocalServer(folder, protocol, database_url=url) as server:
        sim = Simulation(
            server.base_url, server.study, PARTICIPANTS, EAGER,
            concurrency=PARTICIPANTS, seed=1, time_scale=0.0, admin_token=server.admin_token,
        )  # fmt: skip
        _records, tally = simulate(sim)
    summary = tally.summary()
    assert summary["finished"] == PARTICIPANTS and summary["errors"] == 0, summary
    return summary


def main() -> None:
    bin_dir = binaries()
    if bin_dir is None:
        sys.exit("PostgreSQL is not installed (make postgres)")
    load_before = os.getloadavg()
    cluster = PostgresCluster(bin_dir).start()
    results = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k, (backend, workers) in enumerate(CONFIGS):
                url = cluster.new_database() if backend == "postgresql" else None
                started = time.perf_counter()
                summary = run_one(Path(tmp) / f"run-{k}", url, workers)
                row = {"backend": backend, "workers": workers, **summary}
                row["run_seconds"] = time.perf_counter() - started
                results.append(row)
                print(
                    f"{backend} x{workers}: {summary['turns_per_second']:.0f} turns/s, "
                    f"p50 {summary['turn_latency_ms']['p50']:.1f} ms, "
                    f"p95 {summary['turn_latency_ms']['p95']:.1f} ms",
                    flush=True,
                )
    finally:
        os.environ.pop("CORRIDOR_WORKERS", None)
        cluster.stop()
    out = {
        "participants": PARTICIPANTS,
        "rounds_per_block": ROUNDS,
        "moves_per_participant": 3 * ROUNDS * 5,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_average_before": load_before,
            "load_average": os.getloadavg(),
        },
        "results": results,
    }
    (HERE / "results" / "scaleout.json").write_text(json.dumps(out, indent=2) + "\n")
    lines = [
        "# Scale-out: SQLite, one worker, against PostgreSQL, several workers",
        "",
        f"{PARTICIPANTS} simulated participants at once, each playing 3 blocks of {ROUNDS} "
        "rounds as fast as the server answers (benchmarks/bench_scaleout.py, one run). "
        f"Machine: {os.cpu_count()} CPUs; load average {load_before[0]:.1f} before the run "
        f"(1 min), {out['machine']['load_average'][0]:.1f} at the end (the run's own work).",
        "",
        "| back end | workers | turns/s | requests/s | move p50 ms | move p95 ms | move p99 ms |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        q = r["turn_latency_ms"]
        lines.append(
            f"| {r['backend']} | {r['workers']} | {r['turns_per_second']:.0f} | "
            f"{r['requests_per_second']:.0f} | {q['p50']:.1f} | {q['p95']:.1f} | {q['p99']:.1f} |"
        )
    if load_before[0] > 1:
        lines += [
            "",
            "The machine was busy with other work when this run began (load average above 1), "
            "so these figures understate what each configuration does on its own; compare the "
            "rows with one another, not with other runs.",
        ]
    (HERE / "results" / "scaleout.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
