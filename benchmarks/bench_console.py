"""The experimenter's console on a 300-participant study: the live plot's aggregate, the report
page and the archive, as a real `corridor serve` answers them.

Writes benchmarks/results/console.json and console.md. Run from the repository root:
``.venv/bin/python benchmarks/bench_console.py [--seeded 300]``. The study (SQLite, default
protocol: 100-round blocks) holds ``--seeded`` finished participants written by ``bots.seed``
(300: 90,000 rounds, about 456,000 turns).

- success over rounds: the query itself (in this process, on a read-only engine, median of 5),
  and how long it keeps other Python threads from running: a thread that sleeps 1 ms in a loop
  records its longest wait while the query runs (the GIL's hold; compare with idle); then the
  endpoint over HTTP, uncached and cached;
- the monitor over HTTP, for comparison (it never reads rounds);
- report.html over HTTP: the first (the fork server starts and imports the analysis), then the
  median of 3;
- archive.zip over HTTP: seconds and bytes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx
from harness import sized, write_json, write_markdown
from sqlalchemy import select
from sqlalchemy.orm import Session

from bots.local import LocalServer
from bots.seed import seed_finished_participants
from server.db import make_engine
from server.models import Study
from server.services.progress import success_over_rounds

ROOT = Path(__file__).resolve().parents[1]
REPORTS = sized(3, 1)  # report.html after the first, for the median


class Ticker(threading.Thread):
    """Sleeps 1 ms at a time and notes the longest time between two wake-ups."""

    def __init__(self):
        super().__init__(daemon=True)
        self.stop, self.longest = threading.Event(), 0.0

    def run(self) -> None:
        last = time.perf_counter()
        while not self.stop.is_set():
            time.sleep(0.001)
            now = time.perf_counter()
            self.longest = max(self.longest, now - last)
            last = now


def longest_pause(work) -> tuple[float, float]:
    """(seconds ``work`` took, the ticker's longest wait meanwhile, in ms)."""
    ticker = Ticker()
    ticker.start()
    time.sleep(0.05)
    ticker.longest = 0.0
    start = time.perf_counter()
    work()
    took = time.perf_counter() - start
    ticker.stop.set()
    ticker.join()
    return took, ticker.longest * 1000


def timed(client: httpx.Client, path: str) -> tuple[float, httpx.Response]:
    start = time.perf_counter()
    response = client.get(path)
    response.raise_for_status()
    return time.perf_counter() - start, response


def plot_query(database_url: str, code: str) -> dict:
    engine = make_engine(database_url, read_only=True)
    try:
        with Session(engine) as session:
            study = session.scalars(select(Study).where(Study.code == code)).one()
            now = datetime.now(UTC)
            cells = len(success_over_rounds(session, study, now).cells)
            times = []
            for _ in range(5):
                start = time.perf_counter()
                success_over_rounds(session, study, now)
                times.append(time.perf_counter() - start)
            took, pause = longest_pause(lambda: success_over_rounds(session, study, now))
    finally:
        engine.dispose()
    _, idle = longest_pause(lambda: time.sleep(took))
    return {
        "cells": cells,
        "median_s": statistics.median(times),
        "longest_pause_ms": pause,
        "longest_pause_idle_ms": idle,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeded", type=int, default=sized(300, 2))
    args = parser.parse_args()
    with (
        tempfile.TemporaryDirectory(prefix="corridor-console-") as tmp,
        LocalServer(Path(tmp), {"name": "console"}) as server,
    ):
        start = time.perf_counter()
        turns = seed_finished_participants(server.database_url, server.study, args.seeded)
        seed_seconds = time.perf_counter() - start
        query = plot_query(server.database_url, server.study)
        print("plot query", json.dumps(query))
        base = f"/api/admin/studies/{server.study}"
        headers = {"Authorization": f"Bearer {server.admin_token}"}
        with httpx.Client(base_url=server.base_url, headers=headers, timeout=600) as client:
            plot_uncached, _ = timed(client, f"{base}/success-over-rounds")
            plot_cached, _ = timed(client, f"{base}/success-over-rounds")
            monitor = statistics.median(timed(client, f"{base}/monitor")[0] for _ in range(3))
            first_report, page = timed(client, f"{base}/report.html")
            reports = [timed(client, f"{base}/report.html")[0] for _ in range(REPORTS)]
            archive_s, archive = timed(client, f"{base}/archive.zip")
        machine = f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}"
        data = {
            "measured": datetime.now(UTC).isoformat(timespec="seconds"),
            "machine": machine,
            "load_average_1min_at_end": round(os.getloadavg()[0], 2),
            "participants": args.seeded,
            "rounds": args.seeded * 300,
            "turns": turns,
            "seed_s": seed_seconds,
            "plot_query": query,
            "plot_http_uncached_s": plot_uncached,
            "plot_http_cached_s": plot_cached,
            "monitor_http_s": monitor,
            "report_first_s": first_report,
            "report_median_s": statistics.median(reports),
            "report_times_s": reports,
            "report_bytes": len(page.content),
            "archive_s": archive_s,
            "archive_bytes": len(archive.content),
        }
    print(json.dumps(data, indent=2))
    write_json("console", data)
    q = data["plot_query"]
    write_markdown(
        "console",
        f"""# The experimenter's console on a {args.seeded}-participant study

Measured {data["measured"]} on {data["machine"]}; `corridor serve` on SQLite, default protocol,
{args.seeded} finished participants seeded ({data["rounds"]:,} rounds, {turns:,} turns).

| what | seconds |
|---|---|
| success over rounds: the aggregate ({q["cells"]} cells), median of 5 | {q["median_s"]:.3f} |
| success over rounds over HTTP, uncached | {plot_uncached:.3f} |
| success over rounds over HTTP, cached (kept 5 s) | {plot_cached:.3f} |
| monitor over HTTP (median of 3) | {monitor:.3f} |
| report.html, first (the fork server starts, imports the analysis) | {first_report:.2f} |
| report.html, median of {REPORTS} | {data["report_median_s"]:.2f} |
| archive.zip ({data["archive_bytes"] / 1e6:.1f} MB) | {archive_s:.2f} |

While the aggregate runs, another Python thread of the same process waits at most
{q["longest_pause_ms"]:.1f} ms for the GIL (idle: {q["longest_pause_idle_ms"]:.1f} ms): SQLite does
the scan with the GIL released. Report page: {data["report_bytes"] / 1e3:.0f} kB.

Load average (1 min) at the end of the run: {data["load_average_1min_at_end"]} (2 cores).
""",
    )


if __name__ == "__main__":
    main()
