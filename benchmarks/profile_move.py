"""Where a move's server time goes: py-spy samples of a running server under load, by part.

Serves ``corridor serve`` (one uvicorn process, SQLite, the shipped opponents) and lets
simulated participants play as fast as it answers (``time_scale`` 0, bots in two processes);
meanwhile ``py-spy record`` samples the server's Python stacks (``--format raw``). Each sample
is put in the part of the work its innermost recognised frame belongs to (HTTP and ASGI,
dependency resolution, pydantic, SQLAlchemy, SQLite's statements and fetches, the commit, the
opponent's decision, JSON, our own code, the checkpoint thread). ``--before REF`` profiles
commit REF's server too, in the same run. ``--backend postgresql`` serves from a throwaway
durable PostgreSQL cluster (tests/postgres.py) instead, where the game's work runs in the thread
pool, and writes profile_move_postgresql.*. There py-spy samples only the thread that holds the
GIL (``--gil``): the Python work, without the game threads' waits for PostgreSQL's answers
(inside psycopg, which py-spy counts as busy). ``--raw FILE`` keeps py-spy's stacks.
Needs py-spy (``.venv/bin/pip install -e '.[profile]'``; not part of ``make test``).

Writes results/profile_move.json and results/profile_move.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from harness import served_versions, wait_until_quiet, write_json, write_markdown  # noqa: E402

from agents.participants import Timing  # noqa: E402
from bots import sim_study  # noqa: E402
from bots.driver import Simulation, policy_named, simulate  # noqa: E402
from bots.local import LocalServer  # noqa: E402
from tests.postgres import PostgresCluster, binaries  # noqa: E402

PARTICIPANTS = 32
SECONDS = 20
RATE = 250  # samples per second
EAGER = replace(policy_named("non_te_one"), timing=Timing(timeout_share=0.0))

#: (part, test on one frame "function (file:line)"), innermost first wins; order matters.
PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("commit (SQLite's COMMIT, the WAL write)", ("do_commit", "_commit_impl")),
    # PostgreSQL's driver: its Python and C parts, under any of ours.
    ("psycopg (PostgreSQL's driver: send, wait, parse)",
     ("(psycopg/", "(psycopg_c", "(psycopg_binary")),
    # Through Core the driver's calls sit under do_execute; on the move's own path
    # (server.play.store.Statement, the BEGIN hook) under ours: py-spy gives C time to its
    # caller.
    ("SQL statements in SQLite (execute, fetch)",
     ("do_execute ", "do_executemany", "do_execute_no_params", "CursorFetchStrategy.fetch",
      "Statement.run (server/play/store.py", "Statement.rows_of (server/play/store.py",
      "_begin (server/db.py")),
    ("opponent's decision (agents/)", ("(agents/",)),
    ("JSON encoding", ("(json/", "orjson", "jsonable_encoder", "dump_json")),
    ("pydantic (validation, serialisation)", ("(pydantic/", "(pydantic_core")),
    ("SQLAlchemy (compile, execute, rows)", ("(sqlalchemy/",)),
    ("dependency resolution (FastAPI)", ("solve_dependencies", "(fastapi/dependencies")),
    ("our code (server/: routes, the state machine, the store)", ("(server/",)),
    # The hand-over of PostgreSQL's work to the thread pool and back (anyio, the worker loop).
    ("thread pool hand-over (anyio, threading)", ("(anyio/", "(threading.py", "(queue.py",
                                                   "(concurrent/")),
    ("HTTP and ASGI (uvicorn, starlette, fastapi)", ("(uvicorn/", "(h11/", "httptools",
                                                     "(starlette/", "(fastapi/")),
)  # fmt: skip
#: Samples of the thread that checkpoints SQLite's log: the process's work, not a move's.
CHECKPOINT = "the checkpoint thread (server.db.Checkpointer)"


def part_of(stack: list[str]) -> str:
    if any("Checkpointer" in frame for frame in stack):
        return CHECKPOINT
    for frame in reversed(stack):
        for part, needles in PARTS:
            if any(n in frame for n in needles):
                return part
    return "other (the event loop, interpreter, GC)"


def parse_raw(text: str) -> Counter:
    """Samples per part from py-spy's raw (collapsed) output: ``f1;f2;... count``."""
    parts: Counter = Counter()
    for line in text.splitlines():
        stack, _, count = line.rpartition(" ")
        if stack and count.isdigit():
            parts[part_of(stack.split(";"))] += int(count)
    return parts


def profile(folder: Path, source: Path | None, py_spy: str, url: str | None, raw_copy) -> dict:
    protocol = sim_study.sim_protocol(10, practice=0, turn_seconds=30.0)
    with LocalServer(folder, protocol, url, 1, source) as server:
        sim = Simulation(
            server.base_url, server.study, 10 * PARTICIPANTS, EAGER, concurrency=PARTICIPANTS,
            seed=1, time_scale=0.0, admin_token=server.admin_token, processes=2,
            max_seconds=SECONDS + 15, simulated=False
        )  # fmt: skip
        raw = folder / "profile.txt"
        command = [py_spy, "record", "--pid", str(server.pid), "--duration", str(SECONDS)]
        command += ["--rate", str(RATE), "--format", "raw", "--nonblocking", "-o", str(raw)]
        command += ["--gil"] if url else []
        spy: dict = {}

        def record() -> None:
            time.sleep(8)  # arrivals and the first blocks' warm-up
            spy["run"] = subprocess.run(command, capture_output=True, text=True)

        thread = threading.Thread(target=record)
        thread.start()
        _records, tally = simulate(sim)
        thread.join()
        if spy["run"].returncode != 0 or not raw.exists():
            sys.exit(f"py-spy failed: {spy['run'].stderr.strip()}")
        parts = parse_raw(raw.read_text())
        if raw_copy:
            shutil.copy(raw, raw_copy)
    summary = tally.summary()
    busy = sum(parts.values())
    return {
        "samples": busy,
        "parts": {p: n for p, n in parts.most_common()},
        "share_of_busy": {p: n / busy for p, n in parts.most_common()},
        "server_ms_p50": (summary.get("server_time_ms") or {}).get("p50"),
        "turns_per_second": summary.get("turns_per_second"),
    }


def markdown(out: dict) -> str:
    versions = list(out["runs"])
    backend = out.get("backend", "sqlite")
    database = "durable PostgreSQL" if backend == "postgresql" else "SQLite"
    lines = [
        f"# Where a move's server time goes ({database})",
        "",
        f"py-spy, {RATE} samples/s for {SECONDS} s of a `corridor serve` process ({database}, one "
        f"worker) while {PARTICIPANTS} simulated participants play as fast as it answers "
        "(`benchmarks/profile_move.py`, one run). A sample counts for the innermost frame that "
        "names a part (py-spy leaves out samples where every thread waits); the opponent's "
        "part includes its numpy calls."
        + (
            " Only the thread holding the GIL is sampled (`--gil`): the game's work runs in "
            "eight threads, whose waits for PostgreSQL's answers py-spy would count as busy."
            if backend == "postgresql"
            else ""
        ),
        "",
        f"Machine: {os.cpu_count()} CPUs; load average before: {out['load_average']:.2f}.",
        "",
        "| part | " + " | ".join(versions) + " |",
        "|---|" + "---:|" * len(versions),
    ]
    names = sorted(
        {p for run in out["runs"].values() for p in run["share_of_busy"]},
        key=lambda p: -out["runs"][versions[0]]["share_of_busy"].get(p, 0.0),
    )
    for name in names:
        cells = [f"{run['share_of_busy'].get(name, 0.0):.0%}" for run in out["runs"].values()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append(
        "| *server time per move, p50 (ms)* | "
        + " | ".join(
            f"{r['server_ms_p50']:.2f}" if r["server_ms_p50"] else "–" for r in out["runs"].values()
        )
        + " |"
    )
    runs = out["runs"].values()
    held = "the GIL held" if backend == "postgresql" else "a thread at work"
    lines.append(
        f"| *samples with {held}, share of the run's* | "
        + " | ".join(f"{r['samples'] / (SECONDS * RATE):.0%}" for r in runs)
        + " |"
    )
    lines.append(
        "| *moves per second* | "
        + " | ".join(f"{r['turns_per_second']:.0f}" if r["turns_per_second"] else "–" for r in runs)
        + " |"
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", metavar="REF", help="also profile commit REF, in this run")
    parser.add_argument("--backend", choices=("sqlite", "postgresql"), default="sqlite")
    parser.add_argument("--raw", metavar="FILE", help="keep py-spy's stacks (the last version's)")
    args = parser.parse_args()
    py_spy = shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")
    if not Path(py_spy).exists():
        sys.exit("py-spy is not installed: .venv/bin/pip install -e '.[profile]'")
    if args.backend == "postgresql" and binaries() is None:
        sys.exit("PostgreSQL is not installed (make postgres)")
    versions = served_versions(args.before)
    machine = wait_until_quiet()
    runs = {}
    cluster = None
    try:
        if args.backend == "postgresql":
            cluster = PostgresCluster(binaries(), durable=True).start()
        with tempfile.TemporaryDirectory() as tmp:
            for k, (version, source) in enumerate(versions):
                url = cluster.new_database() if cluster else None
                runs[version] = profile(Path(tmp) / f"run-{k}", source, py_spy, url, args.raw)
                print(version, json.dumps(runs[version]["share_of_busy"], indent=1), flush=True)
    finally:
        if cluster:
            cluster.stop()
    out = {"backend": args.backend, "load_average": machine["load_average"], "runs": runs}
    name = "profile_move" + ("_postgresql" if args.backend == "postgresql" else "")
    write_json(f"{name}", out)
    write_markdown(f"{name}", markdown(out))
    print(markdown(out))


if __name__ == "__main__":
    main()
