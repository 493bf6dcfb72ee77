"""Where a robot decision's server time goes, in process: no network, no other robot.

One robot session of a robot study on a SQLite file runs trials back to back through raw ASGI
calls to ``create_app()`` (the middleware stack and the routes, as uvicorn calls them): the
tablet's set-up, start, end and one poll of the session's state over HTTP, and the robot's
five decisions per trial over the WebSocket (``/stream``, an ASGI websocket) and, in a second
run, over POST .../decisions. Per request: the wall time, the event loop thread's CPU time
(SQLite's work runs there), and how long it held the writers' turn (SQLite's write lock,
which every robot's decision waits for).
The WebSocket decisions are also profiled (cProfile) and their time put in parts: SQLite's
statements and commit, SQLAlchemy, pydantic, JSON, the policy (agents/, numpy), our code, the
rest. ``--before REF`` measures commit REF's app too, in a child process of its own.

Writes results/profile_robot.json and results/profile_robot.md.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import json
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

from harness import served_versions, wait_until_quiet, write_json, write_markdown  # noqa: E402

TRIALS = 200
WARM_UP = 5  # trials left out (first queries, caches)
TOKEN = "bench-experimenter-token"
ROW_M, COLUMN_M = 6.5 / 11, 2.5 / 5
#: (part, test on a profile entry "file:line(function)"), first match wins.
PARTS = (
    ("SQLite (execute, fetch, commit)", ("method 'execute' of 'sqlite3", "method 'commit' of",
                                         "method 'fetchall' of 'sqlite3", "fcntl.flock")),
    ("SQLAlchemy", ("sqlalchemy/",)),
    ("pydantic", ("pydantic",)),
    ("JSON", ("json/", "method 'to_json'")),
    ("the policy (agents/, numpy)", ("agents/", "numpy/", "numpy.")),
    ("our code (server/)", ("server/",)),
)  # fmt: skip


def centre(column: int, row: int) -> dict:
    return {"x": (column + 0.5) * COLUMN_M, "y": (row + 0.5) * ROW_M}


async def http(app, method: str, path: str, body=None, token=TOKEN):
    """One HTTP request as uvicorn hands it to the app: (status, JSON answer)."""
    raw = json.dumps(body).encode() if body is not None else b""
    headers = [(b"host", b"bench"), (b"content-type", b"application/json"),
               (b"content-length", str(len(raw)).encode()),
               (b"authorization", b"Bearer " + token.encode())]  # fmt: skip
    scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": method,
        "scheme": "http", "path": path, "raw_path": path.encode(), "query_string": b"",
        "root_path": "", "headers": headers, "client": ("127.0.0.1", 5000),
        "server": ("bench", 80),
    }  # fmt: skip
    messages = [{"type": "http.request", "body": raw, "more_body": False}]
    answer = {"status": 0, "body": b""}

    async def receive():
        if messages:
            return messages.pop()
        await asyncio.Event().wait()

    async def send(message):
        if message["type"] == "http.response.start":
            answer["status"] = message["status"]
        else:
            answer["body"] += message.get("body", b"")

    await app(scope, receive, send)
    return answer["status"], json.loads(answer["body"]) if answer["body"] else None


class Stream:
    """The robot's WebSocket as an ASGI websocket: a message in, its answer out."""

    def __init__(self, app, session: int, token: str):
        path = f"/api/robot/sessions/{session}/stream"
        self.scope = {
            "type": "websocket", "asgi": {"version": "3.0"}, "scheme": "ws", "path": path,
            "raw_path": path.encode(), "query_string": b"", "root_path": "",
            "headers": [(b"host", b"bench"), (b"authorization", b"Bearer " + token.encode())],
            "client": ("127.0.0.1", 5000), "server": ("bench", 80), "subprotocols": [],
        }  # fmt: skip
        self.app, self.inbox, self.outbox = app, asyncio.Queue(), asyncio.Queue()

    async def open(self) -> None:
        await self.inbox.put({"type": "websocket.connect"})
        self.task = asyncio.create_task(self.app(self.scope, self.inbox.get, self.outbox.put))
        accepted = await self.outbox.get()
        assert accepted["type"] == "websocket.accept", accepted

    async def send(self, message: dict) -> dict:
        await self.inbox.put({"type": "websocket.receive", "text": json.dumps(message)})
        return json.loads((await self.outbox.get())["text"])

    async def close(self) -> None:
        await self.inbox.put({"type": "websocket.disconnect", "code": 1000})
        await self.task


_TURNS: list[tuple[float, float]] | None = None


def watch_writer_turns() -> list[tuple[float, float]]:
    """Every writer's turn taken from now on, as (wait, held) seconds: how long a request
    waited for SQLite's write lock (``server.db.WriterTurns``) and then held it (the list is
    emptied on each call)."""
    global _TURNS
    from server.db import WriterTurns

    if _TURNS is not None:
        _TURNS.clear()
        return _TURNS
    turns = _TURNS = []
    enter, exit_ = WriterTurns.__enter__, WriterTurns.__exit__
    local = threading.local()

    def timed_enter(self):
        asked = time.perf_counter()
        enter(self)
        local.got = time.perf_counter()
        local.waited = local.got - asked

    def timed_exit(self, *exc):
        turns.append((local.waited, time.perf_counter() - local.got))
        return exit_(self, *exc)

    WriterTurns.__enter__, WriterTurns.__exit__ = timed_enter, timed_exit
    return turns


async def measure(trials: int, transport: str, profile: cProfile.Profile | None) -> dict:
    from server.app import create_app
    from server.settings import Settings

    turns = watch_writer_turns()

    folder = Path(tempfile.mkdtemp())
    app = create_app(Settings(database_url=f"sqlite:///{folder / 'study.sqlite'}",
                              admin_token=TOKEN))  # fmt: skip
    protocol = json.loads((HERE.parent / "study_protocol" / "robot.json").read_text())
    protocol["blocks"]["rounds"] = trials + 1
    times: dict[str, list[tuple[float, ...]]] = {
        "decision": [], "set up a trial": [], "start": [], "end": [], "state (its poll)": []
    }  # fmt: skip
    async with app.router.lifespan_context(app):
        status, study = await http(app, "POST", "/api/admin/studies", {"protocol": protocol})
        assert status == 201, study
        status, enrolled = await http(
            app, "POST", f"/api/admin/robot/studies/{study['code']}/sessions",
            {"consent": True, "age": 30, "gender": "Male", "simulated": True},
        )  # fmt: skip
        assert status == 201, enrolled
        session, token = enrolled["session"], enrolled["robot_token"]
        stream = Stream(app, session, token)
        await stream.open()
        t = 0.0

        async def timed(name, call, k):
            wall, cpu, before = time.perf_counter(), time.thread_time(), len(turns)
            answer = await call()
            if k >= WARM_UP:
                held = sum(h for _, h in turns[before:])
                times[name].append((time.perf_counter() - wall, time.thread_time() - cpu, held))
            return answer

        for k in range(trials):
            _, trial = await timed("set up a trial", lambda: http(
                app, "POST", f"/api/admin/robot/sessions/{session}/trials"), k)  # fmt: skip
            await timed("start", lambda trial=trial: http(
                app, "POST", f"/api/admin/robot/trials/{trial['id']}/start"), k)  # fmt: skip
            column, human = trial["robot_start"]["column"], trial["start_position"]
            for step in range(5):
                t += 0.5
                body = {
                    "trial": trial["id"], "step": step, "t": t, "frame": "corridor",
                    "robot": centre(column, step), "human": centre(human, 10 - step),
                }  # fmt: skip
                if transport == "ws":

                    async def decide(body=body):
                        return await stream.send({"type": "decision", **body})
                else:

                    async def decide(body=body):
                        path = f"/api/robot/sessions/{session}/decisions"
                        return (await http(app, "POST", path, body, token))[1]

                if profile is not None and k >= WARM_UP:
                    profile.enable()
                answer = await timed("decision", decide, k)
                if profile is not None:
                    profile.disable()
                column = answer["waypoint_cell"]["column"]
                if step == 2:  # the tablet polls the session's state (twice a second)
                    path = f"/api/admin/robot/sessions/{session}"
                    await timed("state (its poll)", lambda path=path: http(app, "GET", path), k)
            t += 0.5
            finish = {"t": t, "robot": centre(column, 5), "human": centre(human, 5)}
            end = {"frame": "corridor", "positions": finish}
            status, _ = await timed("end", lambda trial=trial, end=end: http(
                app, "POST", f"/api/admin/robot/trials/{trial['id']}/end", end), k)  # fmt: skip
            assert status == 200
        await stream.close()
    return summary(times)


def summary(times: dict) -> dict:
    import numpy as np

    out = {}
    for name, values in times.items():
        wall, cpu, held = (np.array(column) * 1e3 for column in zip(*values, strict=True))
        out[name] = {
            "n": len(values),
            "p50_ms": round(float(np.percentile(wall, 50)), 3),
            "p99_ms": round(float(np.percentile(wall, 99)), 3),
            "loop_cpu_ms": round(float(cpu.mean()), 3),
            "lock_held_p50_ms": round(float(np.percentile(held, 50)), 3),
            "lock_held_p99_ms": round(float(np.percentile(held, 99)), 3),
        }
    return out


def parts(profile: cProfile.Profile, decisions: int) -> dict[str, float]:
    """Each part's own time (cProfile's tottime), ms per decision."""
    found = dict.fromkeys([p for p, _ in PARTS] + ["the rest (ASGI, asyncio, ...)"], 0.0)
    for (file, line, function), (_, _, tottime, _, _) in pstats.Stats(profile).stats.items():
        where = f"{file}:{line}({function})"
        part = next((p for p, tests in PARTS if any(s in where for s in tests)), None)
        found[part or "the rest (ASGI, asyncio, ...)"] += tottime
    return {k: round(v / decisions * 1e3, 3) for k, v in found.items()}


def child(trials: int) -> dict:
    profile = cProfile.Profile()
    profiled = asyncio.run(measure(max(20, trials // 4), "ws", profile))
    return {
        "ws": asyncio.run(measure(trials, "ws", None)),
        "http": asyncio.run(measure(trials, "http", None)),
        "parts_ms_per_ws_decision": parts(profile, profiled["decision"]["n"]),
        "profiled_decisions": profiled["decision"]["n"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", metavar="REF", help="also measure commit REF's app")
    parser.add_argument("--trials", type=int, default=TRIALS)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.trials)))
        return
    runs = []
    for version, source in served_versions(args.before, HERE.parent):
        machine = wait_until_quiet(at_most=120)
        result = subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), "--child", "--trials",
             str(args.trials)],
            cwd=source, env={**os.environ, "PYTHONPATH": str(source)},
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        row = {"version": version, **json.loads(result.stdout.splitlines()[-1]), **machine}
        print(json.dumps(row), flush=True)
        runs.append(row)
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}",
        "trials": args.trials,
        "runs": runs,
    }
    write_json("profile_robot", results)
    write_markdown("profile_robot", markdown(results))
    print(markdown(results))


def markdown(results: dict) -> str:
    lines = [
        "# A robot decision's time in the app, in process",
        "",
        f"One robot session, {results['trials']} trials back to back (the first {WARM_UP} left "
        "out), raw ASGI calls to `create_app()` on a SQLite file: the tablet's requests over "
        "HTTP, the robot's 5 decisions a trial over the WebSocket (`/stream`) or POST "
        ".../decisions; no network, no other robot (benchmarks/profile_robot.py). Wall time "
        "p50 / p99, the event loop thread's CPU per request (SQLite's robot requests run "
        "there, and since `server.robot.tablet` the tablet's frequent ones; before, those ran "
        "in the thread pool), and how long each request held the "
        "writers' turn (SQLite's write lock, `server.db.WriterTurns`): every robot's decision "
        f"waits for the turn a tablet's request holds. {results['machine']}.",
        "",
        "| version | request | p50 (ms) | p99 (ms) | loop CPU (ms) | lock held p50 / p99 (ms) "
        "| load avg | others busy |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results["runs"]:
        for transport in ("ws", "http"):
            for name, v in r[transport].items():
                if name != "decision" and transport == "http":
                    continue  # the tablet's requests are the same in both runs
                what = f"decision over {'the WebSocket' if transport == 'ws' else 'HTTP'}"
                what = what if name == "decision" else f"tablet: {name}"
                lines.append(
                    f"| {r['version']} | {what} | {v['p50_ms']} | {v['p99_ms']} | "
                    f"{v['loop_cpu_ms']} | {v['lock_held_p50_ms']} / {v['lock_held_p99_ms']} | "
                    f"{r['load_average']:.2f} | {r['others_busy']:.0%} |"
                )
    lines += ["", "A WebSocket decision's time by part (cProfile's own time per decision, ms; "
              "the profiler's overhead inflates every part):", "",
              "| part | " + " | ".join(r["version"] for r in results["runs"]) + " |",
              "|---|" + "---:|" * len(results["runs"])]  # fmt: skip
    for part in results["runs"][0]["parts_ms_per_ws_decision"]:
        lines.append(
            f"| {part} | "
            + " | ".join(str(r["parts_ms_per_ws_decision"][part]) for r in results["runs"])
            + " |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
