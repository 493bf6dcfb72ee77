"""Admin work under load: live participants' moves with and without an export and the monitor.

Writes benchmarks/results/admin_under_load.json and .md. Run from the repository root:
``.venv/bin/python benchmarks/bench_admin_under_load.py [--participants 100] [--seeded 300]
[--seconds 90] [--processes 2]``. Each phase gets a fresh server (SQLite file, default
protocol: 5 s turns, 100-round blocks) whose study already holds ``--seeded`` finished
participants' data (300: about 456,000 turns, written by ``bots.seed``). Then
``--participants`` simulated participants arrive over 30 s and play in real time (non_te_one
policy, ex-Gaussian reaction times), in ``--processes`` processes beside the server on the
same cores; the experimenter is a process of its own (an experimenter's browser is another
machine, not a thread of the bots).

- without: participants only;
- with: the same, plus one turns.csv export (started 20 s in, read to the end) and the monitor
  polled every 3 s throughout, as an experimenter's browser does.

Goal: move p99 < 50 ms with the admin work, and no move sent in time refused as timed out.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx
import numpy as np
from harness import sized, write_json, write_markdown

from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer
from bots.seed import seed_finished_participants

ROOT = Path(__file__).resolve().parents[1]
GOAL_P99_MS = 50.0
EXPORT_AFTER_SECONDS = sized(20.0, 0.0)
MONITOR_EVERY_SECONDS = sized(3.0, 0.5)
ARRIVAL_SECONDS = sized(30.0, 0.0)
#: A smoke run: only the phase with the admin work (it runs everything the other does).
PHASES = sized((False, True), (True,))


class Experimenter(multiprocessing.Process):
    """Polls the monitor every 3 s and runs one turns export, timing each.

    A process of its own, as an experimenter's browser is another machine: in the bots'
    process, reading 117 MB of CSV would hold their GIL and show up in their latencies. For the
    same reason it runs at ``nice`` 19 (``--experimenter-nice``): its download is the remote
    browser's work, not the server's, and on these two cores it competed with the bots.
    ``time.perf_counter`` is the system's monotonic clock, shared with the bots' processes.
    """

    def __init__(self, base_url: str, study: str, admin_token: str, nice: int):
        super().__init__(daemon=True)
        self.niceness = nice
        self.base = f"{base_url}/api/admin/studies/{study}"
        self.headers = {"Authorization": f"Bearer {admin_token}"}
        self.stop = multiprocessing.Event()
        self.results = multiprocessing.Queue()

    def run(self) -> None:
        os.nice(self.niceness)
        started = time.perf_counter()
        out: dict = {"monitor_ms": [], "export_window": None, "export_bytes": 0}
        exporter = threading.Thread(target=self.run_export, args=(out,), daemon=True)
        with httpx.Client(headers=self.headers, timeout=60) as client:
            while not self.stop.wait(MONITOR_EVERY_SECONDS):
                due = time.perf_counter() - started >= EXPORT_AFTER_SECONDS
                if due and exporter.ident is None:
                    exporter.start()
                t = time.perf_counter()
                client.get(f"{self.base}/monitor").raise_for_status()
                out["monitor_ms"].append((time.perf_counter() - t) * 1000)
        if exporter.ident is not None:
            exporter.join(600)
        self.results.put(out)

    def run_export(self, out: dict) -> None:
        start = time.perf_counter()
        url = f"{self.base}/export/turns.csv"
        with httpx.stream("GET", url, headers=self.headers, timeout=600) as r:
            r.raise_for_status()
            for chunk in r.iter_bytes():
                out["export_bytes"] += len(chunk)
        out["export_window"] = (start, time.perf_counter())


def run_phase(args, with_admin: bool) -> dict:
    load_before = os.getloadavg()[0]
    with (
        tempfile.TemporaryDirectory(prefix="corridor-admin-") as tmp,
        LocalServer(Path(tmp), {"name": "admin-under-load"}) as server,
    ):
        t = time.perf_counter()
        seeded = seed_finished_participants(server.database_url, server.study, args.seeded)
        seed_seconds = time.perf_counter() - t
        if with_admin:
            experimenter = Experimenter(
                server.base_url, server.study, server.admin_token, args.experimenter_nice
            )
            experimenter.start()
        sim = Simulation(
            server.base_url,
            server.study,
            participants=args.participants,
            policy=policy_named("non_te_one"),
            concurrency=args.participants,
            seed=1,
            time_scale=1.0,
            max_seconds=args.seconds,
            arrival_seconds=ARRIVAL_SECONDS,
            processes=args.processes,
            simulated=False,
        )
        _records, tally = simulate(sim)
        admin = {"monitor_ms": [], "export_window": None, "export_bytes": 0}
        if with_admin:
            experimenter.stop.set()
            admin = experimenter.results.get(timeout=600)
            experimenter.join(60)
    summary = tally.summary()
    latencies, sent = np.array(tally.latencies), np.array(tally.sent_at)
    during = None
    if admin["export_window"] is not None:
        start, end = admin["export_window"]
        inside = latencies[(sent >= start) & (sent <= end)] * 1000
        during = {
            "seconds": end - start,
            "bytes": admin["export_bytes"],
            "moves": int(inside.size),
            "p50": float(np.percentile(inside, 50)) if inside.size else None,
            "p99": float(np.percentile(inside, 99)) if inside.size else None,
        }
    return {
        "with_admin": with_admin,
        "load_average_before": load_before,
        "seeded_turns": seeded,
        "seed_seconds": seed_seconds,
        "moves": len(tally.latencies),
        "turn_latency_ms": summary["turn_latency_ms"],
        "server_time_ms": summary["server_time_ms"],
        "timeouts": summary["timeouts"],
        "refused_late": summary["refused_late"],
        "errors": summary["errors"],
        "monitor_ms": {
            "polls": len(admin["monitor_ms"]),
            "p50": float(np.percentile(admin["monitor_ms"], 50)) if admin["monitor_ms"] else None,
            "max": max(admin["monitor_ms"], default=None),
        },
        "export": during,
    }


def markdown(result: dict) -> str:
    lines = [
        "# Admin work under load",
        "",
        f"Measured {result['measured_at']} on {result['machine']}. {result['participants']} live "
        f"participants (arrivals over {ARRIVAL_SECONDS:.0f} s, real-time reaction times, "
        f"{result['seconds']:.0f} s per phase) against a study already holding "
        f"{result['seeded']} finished participants' data; fresh SQLite server per phase; the "
        f"bots ({result['processes']} processes), the experimenter (a process of its own, nice "
        f"{result['experimenter_nice']}: a remote "
        "browser's download) and the server share the cores. Goal: move p99 < "
        f"{GOAL_P99_MS:.0f} ms with the admin work, and no move sent in time refused as late.",
        "",
        "| phase | moves | p50 (ms) | p95 (ms) | p99 (ms) | server p50 | server p99 "
        "| refused as late | timeouts | errors | monitor p50 / max (ms) | load avg before |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["phases"]:
        q, s, m = r["turn_latency_ms"], r["server_time_ms"], r["monitor_ms"]
        monitor = f"{m['p50']:.0f} / {m['max']:.0f}" if m["polls"] else "–"
        lines.append(
            f"| {'with export + monitor' if r['with_admin'] else 'without'} | {r['moves']} | "
            f"{q['p50']:.1f} | {q['p95']:.1f} | {q['p99']:.1f} | {s['p50']:.1f} | "
            f"{s['p99']:.1f} | {r['refused_late']} | {r['timeouts']} | {r['errors']} | "
            f"{monitor} | {r['load_average_before']:.1f} |"
        )
    export = next((r["export"] for r in result["phases"] if r["export"]), None)
    if export:
        lines += [
            "",
            f"The export: {export['bytes'] / 1e6:.0f} MB of turns.csv in "
            f"{export['seconds']:.1f} s (its child process is niced below the server); "
            f"{export['moves']} moves were sent while it ran, p50 {export['p50']:.1f} ms, "
            f"p99 {export['p99']:.1f} ms.",
        ]
    lines += [
        "",
        "Timeouts: turns the bots chose to leave (1 % of turns) plus any refused as late. "
        "Refused as late: moves the bots sent in time that the server had already timed out.",
        f"Load average (1 min) at the end: {result['load_average']:.2f}.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=sized(100, 2))
    parser.add_argument("--seeded", type=int, default=sized(300, 2))
    parser.add_argument("--seconds", type=float, default=sized(90.0, 6.0))
    parser.add_argument(
        "--processes", type=int, default=sized(2, 1), help="bot processes (default 2)"
    )
    parser.add_argument(
        "--experimenter-nice", type=int, default=19,
        help="niceness of the experimenter's process (default 19; 0: as the bots)",
    )  # fmt: skip
    args = parser.parse_args()
    result = {
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        "participants": args.participants,
        "seeded": args.seeded,
        "seconds": args.seconds,
        "processes": args.processes,
        "experimenter_nice": args.experimenter_nice,
        "phases": [],
    }
    for with_admin in PHASES:
        print(f"== {'with' if with_admin else 'without'} the export and monitor", flush=True)
        phase = run_phase(args, with_admin)
        print(json.dumps(phase, default=float), flush=True)
        result["phases"].append(phase)
    result["load_average"] = os.getloadavg()[0]
    write_json("admin_under_load", result)
    write_markdown("admin_under_load", markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
