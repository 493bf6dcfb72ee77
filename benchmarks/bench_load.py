"""Load on one study server: C simulated participants at once, for a bounded time, on loopback.

Writes benchmarks/results/load.json and load.md. Run from the repository root:
``.venv/bin/python benchmarks/bench_load.py [--seconds 90] [--arrival-seconds 30]
[--concurrency 25,100,250]``. The participants of a level arrive evenly over the first
``--arrival-seconds`` (as a recruitment wave does, not all in one second), then all play.
Each level gets a fresh server (SQLite file) with the default protocol (5 s turns, 2 s
outcome); participants keep real-time reaction times (ex-Gaussian, mean ~0.7 s) and play from
consent on. The bots run in one process beside the server on the same cores. Afterwards the
export is checked against the bots' record: lost and duplicated turns must be 0.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
from datetime import UTC, datetime
from pathlib import Path

from bots.check import check_export, read_csv
from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
#: The goal of the issue: p99 move latency under this at 100 participants.
GOAL_P99_MS = 50.0


def run_level(
    concurrency: int, seconds: float, database_url: str | None, arrival_seconds: float
) -> dict:
    load_before = os.getloadavg()[0]
    with (
        tempfile.TemporaryDirectory(prefix="corridor-load-") as tmp,
        LocalServer(Path(tmp), {"name": "load"}, database_url) as server,
    ):
        sim = Simulation(
            server.base_url,
            server.study,
            participants=concurrency,
            policy=policy_named("non_te_one"),
            concurrency=concurrency,
            seed=concurrency,
            time_scale=1.0,
            max_seconds=seconds,
            arrival_seconds=arrival_seconds,
        )
        records, tally = simulate(sim)
        check = check_export(
            records, read_csv(server.export("rounds")), read_csv(server.export("turns"))
        )
    summary = tally.summary()
    return {
        "concurrency": concurrency,
        "seconds": seconds,
        "arrival_seconds": arrival_seconds,
        "load_average_before": load_before,
        "backend": "sqlite" if database_url is None else database_url.split(":")[0],
        "moves": len(tally.latencies),
        "moves_per_second": len(tally.latencies) / summary["wall_seconds"],
        "requests_per_second": summary["requests_per_second"],
        "turn_latency_ms": summary["turn_latency_ms"],
        "server_time_ms": summary["server_time_ms"],
        "timeouts": summary["timeouts"],
        "errors": summary["errors"],
        "lost_turns": check.lost_turns,
        "duplicated_turns": check.duplicated_turns,
        "mismatches": len(check.mismatches),
        "turns_checked": check.turns_checked,
    }


def markdown(result: dict) -> str:
    lines = [
        "# Load: simulated participants against one server",
        "",
        f"Measured {result['measured_at']} on {result['machine']}; each level "
        f"{result['seconds']:.0f} s on loopback (arrivals spread over the first "
        f"{result['arrival_seconds']:.0f} s), fresh SQLite database, default protocol, "
        "real-time reaction times; bots and server share the cores. Goal: p99 < "
        f"{GOAL_P99_MS:.0f} ms at 100 participants.",
        "",
        "| participants | moves/s | requests/s | p50 (ms) | p95 (ms) | p99 (ms) | server p50 "
        "| server p99 | timeouts | errors | lost turns | duplicated turns | turns checked "
        "| load avg before |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["levels"]:
        q, server = r["turn_latency_ms"], r["server_time_ms"]
        lines.append(
            f"| {r['concurrency']} | {r['moves_per_second']:.1f} | "
            f"{r['requests_per_second']:.1f} | {q['p50']:.1f} | {q['p95']:.1f} | "
            f"{q['p99']:.1f} | {server['p50']:.1f} | {server['p99']:.1f} | "
            f"{r['timeouts']} | {r['errors']} | {r['lost_turns']} | "
            f"{r['duplicated_turns']} | {r['turns_checked']} | {r['load_average_before']:.1f} |"
        )
    lines += [
        "",
        "p50–p99: a move's latency as the bots see it (sent → answer read). Server p50/p99: "
        "the server's own time for the move (its Server-Timing header: from the request "
        "reaching the app to the answer), which leaves out queueing before the app, the "
        "network and the bots' own event loop.",
        "",
        f"Load average (1 min) at the end: {result['load_average']:.2f}. The machine is shared: a "
        "load average above 2 before a level means other work took the cores, and the figures "
        "of that level say more about the machine than about the server.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=90.0)
    parser.add_argument("--concurrency", default="25,100,250")
    parser.add_argument("--db", help="database URL (default: a SQLite file per level)")
    parser.add_argument("--arrival-seconds", type=float, default=30.0,
                        help="arrivals spread evenly over this long (default 30)")  # fmt: skip
    args = parser.parse_args()
    levels = [int(c) for c in args.concurrency.split(",")]
    if args.seconds <= 0 or args.seconds > 600 or any(not 1 <= c <= 1000 for c in levels):
        parser.error("--seconds must be in (0, 600] and each level in 1..1000")
    result = {
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        "seconds": args.seconds,
        "arrival_seconds": args.arrival_seconds,
        "levels": [],
    }
    for c in levels:
        print(f"== {c} participants for {args.seconds:.0f} s", flush=True)
        level = run_level(c, args.seconds, args.db, args.arrival_seconds)
        print(json.dumps(level, default=float), flush=True)
        result["levels"].append(level)
    result["load_average"] = os.getloadavg()[0]
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "load.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    (RESULTS / "load.md").write_text(markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
