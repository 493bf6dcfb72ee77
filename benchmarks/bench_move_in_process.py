"""The app's own time per move, in process: no network, no other participant.

One participant plays blocks of the shipped opponents as fast as the app answers, through raw
ASGI calls to ``create_app()`` (the whole middleware stack and route, as uvicorn would call it),
on a SQLite file and on a throwaway PostgreSQL cluster with its durable defaults (loopback
TCP). What a move costs the app itself, to compare versions step by step; the over-HTTP
figures are bench_turn_latency's. ``--before REF`` runs commit REF's app too, in the same run.
``--idle-ms`` also runs it with the event loop asleep that long before each move, as between a
paced participant's moves: the same work on a process woken from idle.
Writes results/move_in_process.json and results/move_in_process.md.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import os
import platform
import secrets
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

from harness import (  # noqa: E402
    postgres,
    served_versions,
    sized,
    tree_cpu_seconds,
    wait_until_quiet,
    write_json,
    write_markdown,
)

WARM_UP = sized(50, 5)  # moves left out of the percentiles (first queries, numba, caches)
MOVES = sized(3000, WARM_UP + 20)
IDLE_MOVES = sized(600, WARM_UP + 20)  # moves of a run with idle gaps (50 ms each: half a minute)
#: Plain Python work timed back to back and after idle, each of these many times.
IDLE_REPEATS = sized(200, 5)
PROTOCOL = {
    "name": "bench",
    "blocks": {"rounds": 100},
    "practice": {"rounds": 0},
    "timing": {"outcome_seconds": 0.0, "turn_seconds": 30.0},
}
BACKENDS = {"sqlite": "SQLite (WAL)", "postgresql": "PostgreSQL, durable, loopback TCP"}


async def _call(app, method: str, path: str, body=None, token=None):
    """One request as uvicorn hands it to the app; (status, JSON answer)."""
    raw = json.dumps(body).encode() if body is not None else b""
    headers = [(b"host", b"bench"), (b"content-type", b"application/json"),
               (b"content-length", str(len(raw)).encode())]  # fmt: skip
    if token:
        headers.append((b"authorization", b"Bearer " + token.encode()))
    scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": method,
        "scheme": "http", "path": path, "raw_path": path.encode(), "query_string": b"",
        "root_path": "", "headers": headers, "client": ("127.0.0.1", 5000),
        "server": ("bench", 80),
    }  # fmt: skip
    messages = [{"type": "http.request", "body": raw, "more_body": False}]

    async def receive():
        if messages:
            return messages.pop()
        await asyncio.Event().wait()  # the client never goes away

    answer = {"status": 0, "body": b""}

    async def send(message):
        if message["type"] == "http.response.start":
            answer["status"] = message["status"]
        else:
            answer["body"] += message.get("body", b"")

    await app(scope, receive, send)
    return answer["status"], json.loads(answer["body"]) if answer["body"] else None


#: The experimenter token (long enough for the servers that check its length).
TOKEN = "bench-experimenter-token"


def _consent() -> dict:
    """A new person's enrolment, with the ids that the default protocol requires (older
    checkouts, which need none, ignore them)."""
    ids = {"PROLIFIC_PID": secrets.token_hex(12), "SESSION_ID": secrets.token_hex(8)}
    return {"consent": True, "url_params": ids}


async def _measure(database_url: str, moves: int, idle: float) -> list[float]:
    """Seconds per move of one participant after another, until ``moves`` were made, the
    event loop asleep for ``idle`` seconds before each."""
    from server.app import create_app
    from server.settings import Settings

    app = create_app(Settings(database_url=database_url, admin_token=TOKEN, move_rate_limit=10**9))
    status, study = await _call(app, "POST", "/api/admin/studies", {"protocol": PROTOCOL}, TOKEN)
    assert status == 201, study
    times: list[float] = []
    while len(times) < moves:
        _, enrolled = await _call(app, "POST", f"/api/studies/{study['code']}/participants",
                                  _consent())  # fmt: skip
        token = enrolled["token"]
        await _call(
            app, "POST", "/api/participant/demographics", {"age": 30, "gender": "Male"}, token
        )
        await _call(app, "POST", "/api/participant/instructions", None, token)
        _, state = await _call(app, "POST", "/api/game/start", None, token)
        k = 0
        while len(times) < moves and state["game"] and state["game"]["turn"] is not None:
            game = state["game"]
            move = {"block": game["block"], "round": game["round"]["index"], "turn": game["turn"],
                    "action": ("left", "straight", "right")[k % 3]}  # fmt: skip
            if idle:
                await asyncio.sleep(idle)
            start = time.perf_counter()
            status, answer = await _call(app, "POST", "/api/game/moves", move, token)
            times.append(time.perf_counter() - start)
            assert status == 200, answer
            state, k = answer["state"], k + 1
    return times


def machine_after_idle(idle: float = 0.05, repeats: int = IDLE_REPEATS) -> dict[str, list[float]]:
    """How much slower plain Python work runs after the process slept ``idle`` seconds:
    {"compute": [p50 ms back to back, p50 ms after idle], "memory": [...]}. Compute: a loop
    on one integer; memory: reads spread over ~20 MB of lists, as a request's objects are."""
    lists = [list(range(100)) for _ in range(20_000)]

    def compute():
        total = 0
        for i in range(20_000):
            total += i * i

    def memory():
        total = 0
        for i in range(0, len(lists), 7):
            total += lists[i][i % 100]

    found = {}
    for name, work in (("compute", compute), ("memory", memory)):
        found[name] = []
        for gap in (0.0, idle):
            seconds = []
            for _ in range(repeats):
                if gap:
                    time.sleep(gap)
                start = time.perf_counter()
                work()
                seconds.append(time.perf_counter() - start)
            found[name].append(round(sorted(seconds)[repeats // 2] * 1e3, 3))
    return found


def _one(database_url: str | None, cluster_pid: int | None, moves: int, idle_ms: float) -> dict:
    """Run in the child of one version: its figures as a dict."""
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        url = database_url or f"sqlite:///{folder / 'study.sqlite'}"
        db_cpu = tree_cpu_seconds(cluster_pid) if cluster_pid else 0.0
        seconds = asyncio.run(_measure(url, moves, idle_ms / 1e3))
        db_cpu = tree_cpu_seconds(cluster_pid) - db_cpu if cluster_pid else None
    ms = np.array(seconds[WARM_UP:]) * 1e3
    return {
        "idle_ms": idle_ms,
        "moves": len(ms),
        **{f"p{q}_ms": round(float(np.percentile(ms, q)), 3) for q in (50, 90, 99)},
        "mean_ms": round(float(ms.mean()), 3),
        "database_cpu_ms_per_move": round(db_cpu / len(seconds) * 1e3, 3) if db_cpu else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", metavar="REF", help="also run commit REF's app, in this run")
    # a smoke run: the child of one version on PostgreSQL, with a gap
    parser.add_argument("--backends", default=sized("sqlite,postgresql", "postgresql"))
    parser.add_argument("--moves", type=int, default=MOVES)
    parser.add_argument(
        "--idle-ms", default=sized("0,50", "1"), help="idle gaps to run with (default 0,50)"
    )
    parser.add_argument("--idle-moves", type=int, default=IDLE_MOVES)
    parser.add_argument(
        "--child", nargs=4, metavar=("BACKEND", "URL", "PID", "IDLE"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.child:
        _backend, url, pid, idle = args.child
        row = _one(None if url == "-" else url, int(pid) or None, args.moves, float(idle))
        print(json.dumps(row))
        return
    sys.path.insert(0, str(HERE.parent))
    versions = served_versions(args.before, HERE.parent)
    backends = args.backends.split(",")
    idles = [float(ms) for ms in args.idle_ms.split(",")]
    cluster = None
    if "postgresql" in backends:
        cluster = postgres()
    runs = []
    wait_until_quiet()
    after_idle = machine_after_idle()
    try:
        for backend, idle in itertools.product(backends, idles):
            for version, source in versions:
                machine = wait_until_quiet()
                url = cluster.new_database() if backend == "postgresql" else "-"
                pid = str(cluster.pid) if backend == "postgresql" else "0"
                moves = args.idle_moves if idle else args.moves
                child = subprocess.run(
                    [sys.executable, str(Path(__file__).resolve()), "--moves", str(moves),
                     "--child", backend, url, pid, str(idle)],
                    cwd=source, env={**os.environ, "PYTHONPATH": str(source)},
                    capture_output=True, text=True, check=True,
                )  # fmt: skip
                row = {"backend": backend, "version": version,
                       **json.loads(child.stdout.splitlines()[-1]), **machine}  # fmt: skip
                print(json.dumps(row), flush=True)
                runs.append(row)
    finally:
        if cluster is not None:
            cluster.stop()
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}",
        "moves": args.moves,
        "idle_moves": args.idle_moves,
        "machine_after_idle": after_idle,
        "runs": runs,
    }
    write_json("move_in_process", results)
    write_markdown("move_in_process", markdown(results))
    print(markdown(results))


def markdown(results: dict) -> str:
    compute, memory = results["machine_after_idle"].values()
    lines = [
        "# A move's time in the app, in process",
        "",
        f"One participant moving as fast as the app answers, {results['moves']} moves (the first "
        f"{WARM_UP} left out), raw ASGI calls to `create_app()`: the middleware and the route as "
        "uvicorn calls them, no network, no other participant "
        f"(benchmarks/bench_move_in_process.py, one run). {results['machine']}. With an idle "
        f"gap: the event loop asleep that long before each move ({results['idle_moves']} moves).",
        "",
        "| back end | idle gap (ms) | version | p50 (ms) | p90 (ms) | p99 (ms) | mean (ms) "
        "| database CPU per move (ms) | load avg |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results["runs"]:
        db = r["database_cpu_ms_per_move"]
        lines.append(
            f"| {BACKENDS[r['backend']]} | {r['idle_ms']:g} | {r['version']} | {r['p50_ms']} | "
            f"{r['p90_ms']} | "
            f"{r['p99_ms']} | {r['mean_ms']} | {'–' if db is None else db} | "
            f"{r['load_average']:.1f} |"
        )
    lines += [
        "",
        "The same work after an idle gap takes longer: the process (its caches, the core it "
        "runs on) has gone cold meanwhile, with nothing else of ours running. That is the "
        "server time of a paced participant over HTTP (turn_latency.md); on PostgreSQL a "
        "worker thread and the database's backend are woken too.",
        "",
        "The machine does that to any Python work (p50 back to back → after 50 ms asleep): "
        f"a loop on one integer {compute[0]} → {compute[1]} ms, reads spread over 20 MB of "
        f"lists {memory[0]} → {memory[1]} ms: the same slowing with none of the server's code, "
        "so it is the machine's (a virtual one, its cores and caches shared with the host's "
        "other work).",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
