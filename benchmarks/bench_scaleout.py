"""Scale-out: SQLite and PostgreSQL, one worker and two, and the CPU time a move costs the app
and the database apart, in one run.

Each configuration serves ``corridor serve`` in a child process (the shipped opponents, a short
protocol with no waits) and the same simulated participants play it through over HTTP as fast
as the server answers (``time_scale`` 0: the server is the bottleneck). PostgreSQL is a
throwaway cluster of Debian's binaries with its durable defaults (tests/postgres.py). The CPU
seconds of the server's process tree and of the PostgreSQL cluster's are read from /proc over
the run, and divided by the moves: the capacity per core of each follows, which this 2-core
machine (bots included) cannot show by adding workers. ``--before REF``: each configuration is
served by commit REF too.

Writes results/scaleout.json and results/scaleout.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from harness import (  # noqa: E402
    BUSY_LIMIT,
    postgres,
    served_versions,
    sized,
    tree_cpu_seconds,
    wait_until_quiet,
    write_json,
    write_markdown,
)

from agents.participants import Timing  # noqa: E402
from bots import sim_study  # noqa: E402
from bots.driver import Simulation, policy_named, simulate  # noqa: E402
from bots.local import LocalServer  # noqa: E402

PARTICIPANTS = sized(24, 2)
ROUNDS = sized(10, 2)  # per block; 3 blocks, no practice: 150 moves per participant
BOT_PROCESSES = sized(2, 1)
#: Leaves no turn to time out: a deliberate timeout waits out the 30 s turn and measured the
#: wait, not the server (the first runs' few turns/s).
EAGER = replace(policy_named("non_te_one"), timing=Timing(timeout_share=0.0))
CONFIGS = sized(
    (("sqlite", 1), ("sqlite", 2), ("postgresql", 1), ("postgresql", 2)),
    (("sqlite", 1), ("postgresql", 1)),  # a smoke run: each back end once
)


def run_one(folder: Path, url: str | None, workers: int, source, cluster) -> dict:
    protocol = sim_study.sim_protocol(ROUNDS, practice=0, turn_seconds=30.0)
    with LocalServer(folder, protocol, url, workers, source) as server:
        sim = Simulation(
            server.base_url, server.study, PARTICIPANTS, EAGER, concurrency=PARTICIPANTS,
            seed=1, time_scale=0.0, admin_token=server.admin_token, processes=BOT_PROCESSES,
            simulated=False
        )  # fmt: skip
        app0 = tree_cpu_seconds(server.pid)
        db0 = tree_cpu_seconds(cluster.pid) if url else 0.0
        _records, tally = simulate(sim)
        app_cpu = tree_cpu_seconds(server.pid) - app0
        db_cpu = tree_cpu_seconds(cluster.pid) - db0 if url else 0.0
    summary = tally.summary()
    assert summary["finished"] == PARTICIPANTS and summary["errors"] == 0, summary
    moves = len(tally.latencies)
    return {
        **summary,
        "moves": moves,
        "app_cpu_ms_per_move": app_cpu / moves * 1000,
        "database_cpu_ms_per_move": db_cpu / moves * 1000,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", metavar="REF", help="also serve commit REF, in this run")
    args = parser.parse_args()
    versions = served_versions(args.before)
    cluster = postgres()
    results = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k, (backend, workers) in enumerate(CONFIGS):
                for version, source in versions:
                    machine = wait_until_quiet()
                    url = cluster.new_database() if backend == "postgresql" else None
                    started = time.perf_counter()
                    folder = Path(tmp) / f"run-{k}-{len(results)}"
                    summary = run_one(folder, url, workers, source, cluster)
                    row = {"backend": backend, "workers": workers, "version": version}
                    row.update(summary, run_seconds=time.perf_counter() - started, **machine)
                    results.append(row)
                    print(
                        f"{version} {backend} x{workers}: {summary['turns_per_second']:.0f} "
                        f"turns/s, app {summary['app_cpu_ms_per_move']:.2f} ms CPU/move, "
                        f"database {summary['database_cpu_ms_per_move']:.2f}",
                        flush=True,
                    )
    finally:
        cluster.stop()
    out = {
        "participants": PARTICIPANTS,
        "rounds_per_block": ROUNDS,
        "moves_per_participant": 3 * ROUNDS * 5,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "results": results,
    }
    write_json("scaleout", out)
    write_markdown("scaleout", markdown(out))
    print(markdown(out))


def markdown(out: dict) -> str:
    results = out["results"]
    lines = [
        "# Scale-out: SQLite and PostgreSQL, one worker and two, and the CPU a move costs",
        "",
        f"{PARTICIPANTS} simulated participants at once (bots in {BOT_PROCESSES} processes), "
        "each playing 3 "
        f"blocks of {ROUNDS} rounds as fast as the server answers (benchmarks/bench_scaleout.py, "
        f"one run). Machine: {out['machine']['cpus']} CPUs shared by the server, PostgreSQL and "
        "the bots. PostgreSQL: a local cluster with its durable defaults (each commit waits "
        "for its log to reach the disk). CPU per move: the CPU seconds of the server's "
        "processes (uvicorn workers) and of PostgreSQL's over the run, per move.",
        "",
        "| back end | workers | version | turns/s | requests/s | move p50 ms | move p95 ms "
        "| move p99 ms | server p50 ms | app CPU ms/move | PostgreSQL CPU ms/move "
        "| bots' CPU | load avg | others' CPU |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        q = r["turn_latency_ms"]
        database = f"{r['database_cpu_ms_per_move']:.2f}" if r["backend"] == "postgresql" else "–"
        lines.append(
            f"| {r['backend']} | {r['workers']} | {r['version']} | {r['turns_per_second']:.0f} | "
            f"{r['requests_per_second']:.0f} | {q['p50']:.1f} | {q['p95']:.1f} | {q['p99']:.1f} "
            f"| {r['server_time_ms']['p50']:.2f} | {r['app_cpu_ms_per_move']:.2f} | {database} | "
            f"{r['client_cpu_share']:.0%} | {r['load_average']:.1f} | {r['others_busy']:.0%} |"
        )
    after = [r for r in results if r["version"] == "after"]
    pg = [r for r in after if r["backend"] == "postgresql"]
    if pg:
        app = min(r["app_cpu_ms_per_move"] for r in pg)
        database = min(r["database_cpu_ms_per_move"] for r in pg)
        sqlite_app = min(r["app_cpu_ms_per_move"] for r in after if r["backend"] == "sqlite")
        lines += [
            "",
            "## Capacity per core, on paper",
            "",
            f"On PostgreSQL a move costs the app {app:.2f} ms of CPU and PostgreSQL "
            f"{database:.2f} ms (the lower of the two worker counts): one core of app workers "
            f"serves about {1000 / app:.0f} moves/s and one core of PostgreSQL about "
            f"{1000 / database:.0f}. With the workers and the database on cores of their own "
            "(and the participants elsewhere), N cores split in that ratio serve about "
            f"{1000 / (app + database):.0f} x N moves/s: "
            + ", ".join(f"{n} cores ≈ {n * 1000 / (app + database):.0f}" for n in (2, 4, 8))
            + f" moves/s. On SQLite the database works inside the app's process: "
            f"{sqlite_app:.2f} ms per move, about {1000 / sqlite_app:.0f} moves/s per core, "
            "and SQLite's one writer at a time caps it near that however many workers there "
            "are. A participant moves about 0.7 times a second (real-time reaction times, "
            "load.md), so a core of app workers carries some "
            f"{1000 / app / 0.75:.0f} participants at once.",
        ]
    lines += [
        "",
        "On this 2-core machine the bots, the workers and PostgreSQL share the cores, so a "
        "second worker or PostgreSQL's own process cannot add a core that is not there; the "
        "CPU per move is what carries over to a bigger machine. Others' CPU: the share of the "
        "cores other work took in the 5 s before a run (niced work included); a run waits "
        f"while it is above {BUSY_LIMIT:.0%}.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
