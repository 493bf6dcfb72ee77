"""What the database driver alone costs a move: the move's transaction without the app.

A move is one transaction: BEGIN, two reads sent together (the participant with a row lock,
the latest rounds), an INSERT with RETURNING (the next turn), two UPDATEs, COMMIT
(``tests/server/test_rows.py`` holds that shape). This runs the same shape on small tables
straight through the drivers, with nothing of the server's:

- ``sqlite3``: a WAL file, synchronous=NORMAL, BEGIN IMMEDIATE, as ``server.db`` sets it up;
- ``psycopg``, one connection, one transaction after another;
- ``psycopg`` in 8 threads with a connection each, as the server's game threads
  (``server.db.GAME_THREADS``);
- ``psycopg``'s async API, 32 tasks on one uvloop event loop with a connection each: how the
  move would run on the event loop without threads.

A second part times one transaction after another, back to back and with the process asleep
``--idle-ms`` before each (a paced participant's server is woken for every move): sqlite3,
psycopg, and psycopg handed from the event loop to a worker thread as the server hands a move.

PostgreSQL is a throwaway cluster with its durable defaults (loopback TCP). Each figure is the
median of ``--repeats`` runs, the configurations interleaved. Writes results/driver.json and
results/driver.md.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import resource
import sqlite3
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from harness import (  # noqa: E402
    postgres,
    sized,
    tree_cpu_seconds,
    wait_until_quiet,
    write_json,
    write_markdown,
)

from server.db import GAME_THREADS  # noqa: E402
from tests.postgres import PostgresCluster  # noqa: E402

TRANSACTIONS = sized(3000, 40)
WARM_UP = 20  # transactions of a latency run left out (the first statements, caches)
#: A run of the latency part (with 50 ms gaps: half a minute).
IDLE_TRANSACTIONS = sized(600, WARM_UP + 10)
PARTICIPANTS = sized(1000, 100)
SCHEMA = [
    "CREATE TABLE participants (id INTEGER PRIMARY KEY, moves INTEGER NOT NULL)",
    "CREATE TABLE turns (id {serial}, participant_id INTEGER NOT NULL, opened_at TEXT, "
    "action TEXT)",
    "CREATE INDEX turns_of_participant ON turns (participant_id, id)",
]
READ_PARTICIPANT = "SELECT id, moves FROM participants WHERE id = {p}{lock}"
READ_TURNS = (
    "SELECT id, opened_at, action FROM turns WHERE participant_id = {p} ORDER BY id DESC LIMIT 4"
)
INSERT_TURN = "INSERT INTO turns (participant_id, opened_at) VALUES ({p}, 'now') RETURNING id"
UPDATE_TURN = "UPDATE turns SET action = 'left' WHERE id = {p}"
UPDATE_PARTICIPANT = "UPDATE participants SET moves = moves + 1 WHERE id = {p}"


def _sql(statement: str, marker: str, lock: str = "") -> str:
    return statement.format(p=marker, lock=lock)


def _cpu() -> float:
    used = resource.getrusage(resource.RUSAGE_SELF)
    return used.ru_utime + used.ru_stime


@contextmanager
def _timed(transactions: int, database_pid: int | None = None) -> Iterator[dict]:
    """Per transaction of the ``with`` block: throughput, the client's CPU ms and (PostgreSQL)
    the database's, put into the dict it yields as the block ends."""
    found: dict = {}
    database = tree_cpu_seconds(database_pid) if database_pid else 0.0
    cpu, start = _cpu(), time.perf_counter()
    yield found
    wall, cpu = time.perf_counter() - start, _cpu() - cpu
    found["transactions_per_s"] = round(transactions / wall)
    found["client_cpu_ms"] = round(cpu / transactions * 1e3, 3)
    if database_pid:
        used = tree_cpu_seconds(database_pid) - database
        found["database_cpu_ms"] = round(used / transactions * 1e3, 3)


# -- SQLite -------------------------------------------------------------------------------


def _sqlite_db(folder: Path) -> sqlite3.Connection:
    """A fresh WAL file with the tables, as ``server.db`` sets SQLite up."""
    path = folder / "driver.sqlite"
    path.unlink(missing_ok=True)
    db = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    for pragma in ("journal_mode=WAL", "synchronous=NORMAL", "foreign_keys=ON"):
        db.execute(f"PRAGMA {pragma}")
    for statement in SCHEMA:
        db.execute(statement.format(serial="INTEGER PRIMARY KEY"))
    db.executemany("INSERT INTO participants VALUES (?, 0)", [(i,) for i in range(PARTICIPANTS)])
    return db


SQLITE_SQL = [_sql(s, "?") for s in (READ_PARTICIPANT, READ_TURNS, INSERT_TURN, UPDATE_TURN,
                                      UPDATE_PARTICIPANT)]  # fmt: skip


def sqlite_move(db: sqlite3.Connection, p: int) -> None:
    db.execute("BEGIN IMMEDIATE")
    db.execute(SQLITE_SQL[0], (p,)).fetchall()
    db.execute(SQLITE_SQL[1], (p,)).fetchall()
    (turn,) = db.execute(SQLITE_SQL[2], (p,)).fetchone()
    db.execute(SQLITE_SQL[3], (turn,))
    db.execute(SQLITE_SQL[4], (p,))
    db.execute("COMMIT")


def sqlite_serial(folder: Path, transactions: int) -> dict:
    db = _sqlite_db(folder)
    try:
        with _timed(transactions) as found:
            for k in range(transactions):
                sqlite_move(db, k % PARTICIPANTS)
        return found
    finally:
        db.close()


# -- PostgreSQL ---------------------------------------------------------------------------

PG_SQL = [
    _sql(READ_PARTICIPANT, "%s", " FOR UPDATE"),
    *(_sql(s, "%s") for s in (READ_TURNS, INSERT_TURN, UPDATE_TURN, UPDATE_PARTICIPANT)),
]


def _fresh_database(cluster: PostgresCluster) -> str:
    """A new database on the cluster with the tables, as :func:`_sqlite_db` makes them: its
    URL."""
    import psycopg

    url = cluster.new_database()
    with psycopg.connect(url) as db:
        for statement in SCHEMA:
            db.execute(statement.format(serial="SERIAL PRIMARY KEY"))
        with db.cursor() as cursor:
            cursor.executemany(
                "INSERT INTO participants VALUES (%s, 0)", [(i,) for i in range(PARTICIPANTS)]
            )
    return url


def pg_move(db, p: int) -> None:
    """The move's round trips as the server makes them (``server.play.store.Store``'s
    ``participant`` and ``write``): the BEGIN, both reads in one pipeline, the INSERT, both UPDATEs
    in one pipeline, the COMMIT."""
    with db.pipeline():
        first, second = db.cursor(), db.cursor()
        first.execute(PG_SQL[0], (p,))
        second.execute(PG_SQL[1], (p,))
    first.fetchall()
    second.fetchall()
    (turn,) = db.execute(PG_SQL[2], (p,)).fetchone()
    with db.pipeline():
        db.execute(PG_SQL[3], (turn,))
        db.execute(PG_SQL[4], (p,))
    db.commit()


async def pg_move_async(db, p: int) -> None:
    async with db.pipeline():
        first, second = db.cursor(), db.cursor()
        await first.execute(PG_SQL[0], (p,))
        await second.execute(PG_SQL[1], (p,))
    await first.fetchall()
    await second.fetchall()
    (turn,) = await (await db.execute(PG_SQL[2], (p,))).fetchone()
    async with db.pipeline():
        await db.execute(PG_SQL[3], (turn,))
        await db.execute(PG_SQL[4], (p,))
    await db.commit()


def pg_serial(url: str, pid: int, transactions: int) -> dict:
    import psycopg

    with psycopg.connect(url) as db, _timed(transactions, pid) as found:
        for k in range(transactions):
            pg_move(db, k % PARTICIPANTS)
    return found


def pg_threads(url: str, pid: int, transactions: int, threads: int = GAME_THREADS) -> dict:
    import psycopg

    connections = [psycopg.connect(url) for _ in range(threads)]
    free, lock = list(connections), threading.Lock()
    local = threading.local()

    def one(k: int) -> None:
        if not hasattr(local, "db"):
            with lock:
                local.db = free.pop()
        pg_move(local.db, k % PARTICIPANTS)

    try:
        with _timed(transactions, pid) as found, ThreadPoolExecutor(threads) as pool:
            list(pool.map(one, range(transactions)))
        return found
    finally:
        for db in connections:
            db.close()


def pg_async(url: str, pid: int, transactions: int, tasks: int = 32) -> dict:
    import psycopg
    import uvloop

    async def main() -> dict:
        connections = [await psycopg.AsyncConnection.connect(url) for _ in range(tasks)]
        todo = iter(range(transactions))

        async def worker(db) -> None:
            for k in todo:
                await pg_move_async(db, k % PARTICIPANTS)

        try:
            with _timed(transactions, pid) as found:
                await asyncio.gather(*(worker(db) for db in connections))
            return found
        finally:
            for db in connections:
                await db.close()

    return uvloop.run(main())


# -- After an idle gap --------------------------------------------------------------------


def _latencies(move: Callable[[int], None], transactions: int, idle: float) -> list[float]:
    """Seconds each ``move(participant)`` took, one after another, asleep ``idle`` s before
    each, as between a paced participant's moves."""
    seconds = []
    for k in range(transactions):
        if idle:
            time.sleep(idle)
        start = time.perf_counter()
        move(k % PARTICIPANTS)
        seconds.append(time.perf_counter() - start)
    return seconds


def sqlite_latency(folder: Path, transactions: int, idle: float) -> list[float]:
    db = _sqlite_db(folder)
    try:
        return _latencies(lambda p: sqlite_move(db, p), transactions, idle)
    finally:
        db.close()


def pg_latency(url: str, transactions: int, idle: float) -> list[float]:
    import psycopg

    with psycopg.connect(url) as db:
        return _latencies(lambda p: pg_move(db, p), transactions, idle)


def pg_latency_handed_over(url: str, transactions: int, idle: float) -> list[float]:
    """As the server runs a move on PostgreSQL: the event loop (uvloop) hands it to a worker
    thread (``anyio.to_thread``, at most ``GAME_THREADS``) and awaits the answer."""
    import anyio.to_thread
    import psycopg
    import uvloop

    async def main() -> list[float]:
        limiter = anyio.CapacityLimiter(GAME_THREADS)
        seconds = []
        with psycopg.connect(url) as db:
            for k in range(transactions):
                if idle:
                    await asyncio.sleep(idle)
                start = time.perf_counter()
                await anyio.to_thread.run_sync(pg_move, db, k % PARTICIPANTS, limiter=limiter)
                seconds.append(time.perf_counter() - start)
        return seconds

    return uvloop.run(main())


#: How long one transaction takes, back to back and after an idle gap (a paced participant's
#: server is woken for each move): the latency floor under the server's time per move.
LATENCY_CONFIGURATIONS = {
    "sqlite3": sqlite_latency,
    "psycopg, one connection": pg_latency,
    "psycopg, handed from uvloop to a worker thread (as the server)": pg_latency_handed_over,
}


CONFIGURATIONS = {
    "sqlite3, one transaction after another": sqlite_serial,
    "psycopg, one connection, one after another": pg_serial,
    f"psycopg, {GAME_THREADS} threads (the server's game threads)": pg_threads,
    "psycopg async, 32 tasks on one uvloop event loop": pg_async,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transactions", type=int, default=TRANSACTIONS)
    parser.add_argument("--repeats", type=int, default=sized(3, 1))
    parser.add_argument(
        "--idle-ms", default=sized("0,50", "0,1"), help="gaps for the latency part (ms)"
    )
    parser.add_argument("--idle-transactions", type=int, default=IDLE_TRANSACTIONS)
    args = parser.parse_args()
    if args.repeats < 1 or args.transactions < 1:
        parser.error("--repeats and --transactions must be at least 1")
    if args.idle_transactions <= WARM_UP:
        parser.error(f"--idle-transactions must be more than the {WARM_UP} left out")
    try:
        gaps = [float(ms) for ms in args.idle_ms.split(",")]
    except ValueError:
        gaps = []
    if not gaps or min(gaps) < 0:
        parser.error(f"--idle-ms takes milliseconds (0 or more) separated by commas, not "
                     f"{args.idle_ms!r}")  # fmt: skip
    cluster = postgres()
    found: dict[str, list[dict]] = {name: [] for name in CONFIGURATIONS}
    latency: dict[tuple[str, float], list[dict]] = {
        (name, gap): [] for gap in gaps for name in LATENCY_CONFIGURATIONS
    }
    machine = wait_until_quiet()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for repeat in range(args.repeats):
                for name, run in CONFIGURATIONS.items():
                    wait_until_quiet()
                    if run is sqlite_serial:
                        row = run(Path(tmp), args.transactions)
                    else:
                        row = run(_fresh_database(cluster), cluster.pid, args.transactions)
                    print(json.dumps({"configuration": name, "repeat": repeat, **row}), flush=True)
                    found[name].append(row)
                for (name, gap), rows in latency.items():
                    wait_until_quiet()
                    run = LATENCY_CONFIGURATIONS[name]
                    where = Path(tmp) if run is sqlite_latency else _fresh_database(cluster)
                    row = _percentiles(run(where, args.idle_transactions, gap / 1e3))
                    print(json.dumps({"latency": name, "idle_ms": gap, **row}), flush=True)
                    rows.append(row)
    finally:
        cluster.stop()
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}",
        "transactions": args.transactions,
        "repeats": args.repeats,
        "load_average": machine["load_average"],
        "configurations": [
            {"configuration": name, **_medians(rows), "runs": rows} for name, rows in found.items()
        ],
        "idle_transactions": args.idle_transactions,
        "latency": [
            {"configuration": name, "idle_ms": gap, **_medians(rows), "runs": rows}
            for (name, gap), rows in latency.items()
        ],
    }
    write_json("driver", results)
    write_markdown("driver", markdown(results))
    print(markdown(results))


def _percentiles(seconds: list[float]) -> dict:
    ms = sorted(x * 1e3 for x in seconds[WARM_UP:])
    return {f"p{q}_ms": round(ms[int(len(ms) * q / 100)], 3) for q in (50, 90)}


def _medians(rows: list[dict]) -> dict:
    return {key: statistics.median(row[key] for row in rows) for key in rows[0]}


def markdown(results: dict) -> str:
    lines = [
        "# The database driver's own cost per move",
        "",
        f"The move's transaction (BEGIN, two reads sent together, an INSERT with RETURNING, two "
        f"UPDATEs, COMMIT) on small tables, straight through the driver, without the app "
        f"(benchmarks/bench_driver.py): {results['transactions']} transactions a run, the median "
        f"of {results['repeats']} runs. PostgreSQL: a local cluster with its durable defaults, "
        f"loopback TCP. {results['machine']}; load average before: "
        f"{results['load_average']:.1f}.",
        "",
        "| driver, how | transactions/s | client's CPU per move (ms) | database's CPU per move "
        "(ms) |",
        "|---|---:|---:|---:|",
    ]
    for c in results["configurations"]:
        database = c.get("database_cpu_ms")
        lines.append(
            f"| {c['configuration']} | {c['transactions_per_s']:.0f} | {c['client_cpu_ms']:.3f} "
            f"| {'in the client' if database is None else f'{database:.3f}'} |"
        )
    lines += [
        "",
        "Client's CPU: what the process running the transactions used, per transaction (with "
        "SQLite that includes the database's own work, which runs inside it). Database's CPU: "
        "PostgreSQL's processes, per transaction, from their clock ticks: each process's count "
        "is whole hundredths of a second, so with many connections, each busy for a few tens "
        "of milliseconds, it can read low (a 200-transaction check run read 0 for 32).",
        "",
    ]
    if results.get("latency"):
        lines += _latency_markdown(results)
    return "\n".join(lines)


def _latency_markdown(results: dict) -> list[str]:
    lines = [
        "## How long one transaction takes, back to back and after an idle gap",
        "",
        f"The same transaction, one after another ({results['idle_transactions']} a run, the "
        f"first {WARM_UP} left out), the process asleep for the gap before each, as a paced "
        "participant's server is between moves: the wall time of the transaction alone, the "
        f"median over {results['repeats']} runs of each run's percentile.",
        "",
        "| driver, how | idle gap (ms) | p50 (ms) | p90 (ms) |",
        "|---|---:|---:|---:|",
    ]
    for c in results["latency"]:
        lines.append(
            f"| {c['configuration']} | {c['idle_ms']:g} | {c['p50_ms']:.3f} | {c['p90_ms']:.3f} |"
        )
    lines += [
        "",
        "With a gap the database's process (PostgreSQL's backend) and the client's thread are "
        "woken for every round trip, on cores that went cold meanwhile: that is the floor "
        "under a paced participant's server time per move, before any of the app's work.",
        "",
    ]
    return lines


if __name__ == "__main__":
    main()
