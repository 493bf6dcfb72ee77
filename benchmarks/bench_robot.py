"""Decision latency of the robot's policy service with several robots at once, each streaming
positions at 20 Hz over the WebSocket and asking for a decision each grid row (over the
WebSocket, or over HTTP), its tablet setting up, starting and ending trials and polling the
session's state twice a second.

A real server (``corridor serve``, one worker, SQLite) serves a robot study; each robot runs
trials back to back at a brisk 1 m/s (a decision every 0.59 s, about three times the paper's
pace, so that more decisions fall in a run). The simulated robots are one process with one
event loop and cheap clients (a bare HTTP/1.1 keep-alive client, preformatted JSON), and the
server's own time is recorded beside each round trip. Target: decision p99 < 10 ms; the
criterion is the WebSocket decision p99 with several robots at once (4 and 8), the robot
bridge's transport. Before each level it waits (``--quiet-wait`` seconds at most) until others'
work keeps under ``--busy-limit`` of the cores busy, and records the load beside the figures.
On a quiet machine, one command::

    .venv/bin/python benchmarks/bench_robot.py            # 1, 4, 8 robots, ws and http, 40 s each
    .venv/bin/python benchmarks/bench_robot.py --robots 4,8 --transports ws   # the criterion only
    .venv/bin/python benchmarks/bench_robot.py --robots 4,8 --transports ws --monitor-every 3
                                           # ... with an experimenter's monitor page open too

Writes results/robot.json and results/robot.md.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import websockets

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent))

from harness import (  # noqa: E402
    BUSY_LIMIT,
    CpuSampler,
    _cpu_times,
    results_dir,
    sized,
    wait_until_quiet,
)

from bots.local import LocalServer  # noqa: E402
from study_protocol import DEFAULT_PROTOCOL  # noqa: E402

ROBOTS = sized((1, 4, 8), (2,))
SECONDS = sized(40.0, 1.0)  # a level starts trials for this long, and ends the last one
HZ = 20.0
PACE = sized(1.0, 2.0)  # m/s (the protocol's most): a smoke run's trial takes 1.5 s, not 3
ROW_M, COLUMN_M = 6.5 / 11, 2.5 / 5
TARGET_P99_MS = 10.0
POLL_S = 0.5  # the tablet page's poll (static/js/robot.js, POLL_MS)
NAN = float("nan")


class Http:
    """A keep-alive HTTP/1.1 connection on asyncio's streams: a request's cost on the client is
    a write and two reads, so the round trip is the server's and the network's (httpx spent
    about a millisecond of the client's CPU a request, on the cores the server shares)."""

    def __init__(self, base: str, headers: dict[str, str]):
        self.host, port = base.removeprefix("http://").split(":")
        self.port = int(port)
        self.head = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        self.reader = self.writer = None

    async def request(self, method: str, path: str, body: str = "") -> tuple[int, str, bytes]:
        """(status, the Server-Timing header or "", the body)."""
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        raw = body.encode()
        self.writer.write(
            f"{method} {path} HTTP/1.1\r\nhost: {self.host}\r\n{self.head}"
            f"content-type: application/json\r\ncontent-length: {len(raw)}\r\n\r\n".encode()
            + raw
        )
        head = (await self.reader.readuntil(b"\r\n\r\n")).decode("latin-1").lower()
        status = int(head[9:12])
        length = int(head.split("content-length:", 1)[1].split("\r\n", 1)[0])
        timing = (
            head.split("server-timing:", 1)[1].split("\r\n", 1)[0]
            if "server-timing:" in head
            else ""
        )
        return status, timing, await self.reader.readexactly(length)

    async def json(self, method: str, path: str, body: str = ""):
        status, _, raw = await self.request(method, path, body)
        if status >= 300:
            raise RuntimeError(f"{method} {path}: {status} {raw[:200]!r}")
        return json.loads(raw)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _point(column: float, long: float) -> str:
    return f'{{"x": {(column + 0.5) * COLUMN_M:.4f}, "y": {long:.4f}}}'


async def tablet_poll(base: str, admin: dict, sid: int, stop_at: float, out: dict) -> None:
    """The tablet page's poll of the session's state, twice a second as the page does."""
    http = Http(base, admin)
    try:
        while time.monotonic() < stop_at:
            start = time.perf_counter()
            status, _, _ = await http.request("GET", f"/api/admin/robot/sessions/{sid}")
            out["poll"].append(1e3 * (time.perf_counter() - start))
            if status != 200:
                out["errors"].append(f"poll: {status}")
            await asyncio.sleep(POLL_S)
    finally:
        http.close()


async def robot(
    base: str, admin: dict, code: str, stop_at: float, out: dict, transport: str, phase: float
) -> None:
    """One robot and its tablet: trials back to back, positions at HZ over the WebSocket (each
    message answered), a decision each grid row; the robot's clock starts ``phase`` seconds
    into the tick (independent robots' ticks do not line up)."""
    tablet = Http(base, admin)
    enrol = '{"consent": true, "age": 30, "gender": "Male", "simulated": true}'
    session = await tablet.json("POST", f"/api/admin/robot/studies/{code}/sessions", enrol)
    sid, token = session["session"], session["robot_token"]
    robot_http = Http(base, {"authorization": f"Bearer {token}"})
    ws_url = base.replace("http://", "ws://") + f"/api/robot/sessions/{sid}/stream"
    poll = asyncio.create_task(tablet_poll(base, admin, sid, stop_at, out))
    decisions = f"/api/robot/sessions/{sid}/decisions"
    decision, server, stream, errors = out["decision"], out["server"], out["stream"], out["errors"]
    await asyncio.sleep(phase)
    try:
        async with websockets.connect(
            ws_url, additional_headers={"Authorization": f"Bearer {token}"}, compression=None
        ) as ws:
            t = 0.0
            while time.monotonic() < stop_at:
                trial = await tablet.json("POST", f"/api/admin/robot/sessions/{sid}/trials")
                tid = trial["id"]
                await tablet.json("POST", f"/api/admin/robot/trials/{tid}/start")
                column, human = trial["robot_start"]["column"], trial["start_position"]
                long, step = ROW_M / 2, 0
                next_tick = time.monotonic()
                while step <= 5 and time.monotonic() < stop_at + 5:
                    t += 1 / HZ
                    where = (
                        f'"trial": {tid}, "frame": "corridor", "t": {t:.4f}, '
                        f'"robot": {_point(column, long)}, "human": {_point(human, 6.5 - long)}'
                    )
                    if step < 5 and long >= (step + 0.5) * ROW_M - 1e-9:
                        start = time.perf_counter()
                        if transport == "http":
                            status, timing, raw = await robot_http.request(
                                "POST", decisions, f'{{"step": {step}, {where}}}'
                            )
                            decision.append(1e3 * (time.perf_counter() - start))
                            answer = json.loads(raw) if status == 200 else {"error": raw[:200]}
                            server.append(float(timing.rsplit("=", 1)[1]) if timing else NAN)
                        else:
                            await ws.send(f'{{"type": "decision", "step": {step}, {where}}}')
                            answer = json.loads(await ws.recv())
                            decision.append(1e3 * (time.perf_counter() - start))
                            server.append(answer.get("server_ms", NAN))
                        if "waypoint_cell" not in answer:
                            errors.append(str(answer)[:200])
                            break
                        column = answer["waypoint_cell"]["column"]
                        step += 1
                    else:
                        start = time.perf_counter()
                        await ws.send(f'{{"type": "track", {where}}}')
                        answer = await ws.recv()
                        stream.append(1e3 * (time.perf_counter() - start))
                        if not answer.startswith('{"type": "ack"'):
                            errors.append(answer[:200])
                    if step == 5 and long >= 5.5 * ROW_M - 1e-9:
                        break
                    long = min(long + PACE / HZ, 5.5 * ROW_M)
                    next_tick += 1 / HZ
                    await asyncio.sleep(max(0.0, next_tick - time.monotonic()))
                status, _, _ = await tablet.request("POST", f"/api/admin/robot/trials/{tid}/end")
                out["trials"] += status == 200
    finally:
        await poll
        tablet.close()
        robot_http.close()


def pct(values, q) -> float:
    return round(float(np.percentile(values, q)), 2) if values else float("nan")


MONITOR = ("monitor", "withdrawals", "success-over-rounds", "types")  # the console's poll


async def console_monitor(base: str, admin: dict, code: str, every: float, stop_at: float,
                          out: list) -> None:  # fmt: skip
    """The experimenter's monitor page: its four requests at once every ``every`` seconds
    (static/js/admin.js), until ``stop_at`` (once at least); ``out`` gets each poll's time
    (ms) to the last answer."""
    clients = [Http(base, admin) for _ in MONITOR]
    try:
        while True:
            start = time.perf_counter()
            await asyncio.gather(
                *(c.json("GET", f"/api/admin/studies/{code}/{path}")
                  for c, path in zip(clients, MONITOR, strict=True))
            )  # fmt: skip
            out.append(1e3 * (time.perf_counter() - start))
            if time.monotonic() + every >= stop_at:
                return
            await asyncio.sleep(every)
    finally:
        for c in clients:
            c.close()


async def level(
    server: LocalServer, robots: int, transport: str, seconds: float, monitor_every: float = 0.0
) -> dict:
    admin = {"Authorization": f"Bearer {server.admin_token}"}
    outs = [
        {"decision": [], "server": [], "stream": [], "poll": [], "errors": [], "trials": 0}
        for _ in range(robots)
    ]
    phases = np.random.default_rng(robots).uniform(0, 1 / HZ, robots)
    stop_at = time.monotonic() + seconds
    monitor: list[float] = []
    if monitor_every > 0:  # a first poll, unmeasured: the server's first one compiles its queries
        await console_monitor(server.base_url, admin, server.study, 0, 0, [])
    cpu = time.process_time()
    watching = (
        [console_monitor(server.base_url, admin, server.study, monitor_every, stop_at, monitor)]
        if monitor_every > 0
        else []
    )
    await asyncio.gather(
        *(
            robot(server.base_url, admin, server.study, stop_at, out, transport, phase)
            for out, phase in zip(outs, phases, strict=True)
        ),
        *watching,
    )
    client_cores = (time.process_time() - cpu) / seconds
    decision = [v for o in outs for v in o["decision"]]
    stream = [v for o in outs for v in o["stream"]]
    poll = [v for o in outs for v in o["poll"]]
    server = [v for o in outs for v in o["server"] if v == v]
    return {
        "robots": robots,
        "transport": transport,
        "decisions": len(decision),
        "decision_ms": {"p50": pct(decision, 50), "p99": pct(decision, 99),
                        "max": round(max(decision), 2) if decision else None},
        "server_decision_ms": {"p50": pct(server, 50), "p99": pct(server, 99)},
        "stream_messages": len(stream),
        "stream_ms": {"p50": pct(stream, 50), "p99": pct(stream, 99)},
        "tablet_polls": len(poll),
        "tablet_poll_ms": {"p50": pct(poll, 50), "p99": pct(poll, 99)},
        "monitor_every_s": monitor_every,
        "monitor_polls": len(monitor),
        "monitor_poll_ms": {"p50": pct(monitor, 50), "p99": pct(monitor, 99)},
        "client_cores": round(client_cores, 3),
        "trials": sum(o["trials"] for o in outs),
        "errors": [e for o in outs for e in o["errors"]][:5],
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--robots",
        default=",".join(map(str, ROBOTS)),
        help="robots at once, per level (default %(default)s)",
    )
    parser.add_argument(
        "--transports",
        default="ws,http",
        help="how decisions are asked: ws, http (default %(default)s)",
    )
    parser.add_argument("--seconds", type=float, default=SECONDS, help="per level")
    parser.add_argument(
        "--quiet-wait",
        type=float,
        default=sized(120.0, 0.0),
        metavar="S",
        help="wait at most S seconds before a level for a quiet machine",
    )
    parser.add_argument(
        "--busy-limit",
        type=float,
        default=BUSY_LIMIT,
        help="quiet: others keep under this share of the cores busy",
    )
    parser.add_argument(
        "--monitor-every",
        type=float,
        default=0.0,
        metavar="S",
        help="an experimenter's monitor page open too, polling every S s (the console: 3); "
        "default: none",
    )
    args = parser.parse_args()
    robots_levels = [int(n) for n in args.robots.split(",")]
    transports = args.transports.split(",")
    if not robots_levels or min(robots_levels) < 1 or not set(transports) <= {"ws", "http"}:
        parser.error("--robots: positive counts; --transports: ws and/or http")
    protocol = json.loads((Path(DEFAULT_PROTOCOL).parent / "robot.json").read_text())
    protocol["blocks"]["rounds"] = 1000  # trials never run out within a run
    protocol["robot"]["pace_mps"] = PACE
    rows = []
    with tempfile.TemporaryDirectory() as folder, LocalServer(Path(folder), protocol) as server:
        for robots, transport in itertools.product(robots_levels, transports):
            machine = wait_until_quiet(limit=args.busy_limit, at_most=args.quiet_wait)
            busy0, total0 = _cpu_times()
            with CpuSampler(server._process.pid) as cpu:
                result = asyncio.run(
                    level(server, robots, transport, args.seconds, args.monitor_every)
                )
            busy1, total1 = _cpu_times()
            # others' share of the cores during the level: all busy less the server and clients
            cores = os.cpu_count() or 1
            during = (busy1 - busy0) / max(1, total1 - total0) * cores
            machine["others_busy_during"] = max(0.0, during - cpu.cores - result["client_cores"])
            machine["others_busy_during"] /= cores
            result.update(machine=machine, server_cores=round(cpu.cores, 3),
                          server_busiest_second=round(cpu.busiest, 3))  # fmt: skip
            rows.append(result)
            print(json.dumps(result), flush=True)
    summary = {"hz": HZ, "pace_mps": PACE, "seconds": args.seconds, "quiet_wait": args.quiet_wait,
               "busy_limit": args.busy_limit, "levels": rows}  # fmt: skip
    out = results_dir()
    (out / "robot.json").write_text(json.dumps(summary, indent=2))
    (out / "robot.md").write_text(markdown(summary))


def markdown(summary: dict) -> str:
    """results/robot.md from the run's summary (robot.json)."""
    seconds, quiet_wait = summary["seconds"], summary.get("quiet_wait", 120.0)
    busy_limit, rows = summary.get("busy_limit", BUSY_LIMIT), summary["levels"]

    lines = [
        "# Robot policy service: decision latency with several robots at once",
        "",
        f"Each robot streams positions at {HZ:g} Hz over the WebSocket (each message answered) "
        "and asks for a decision each grid row (over the WebSocket, or POST .../decisions), "
        f"walking at {PACE:g} m/s, trials back to back; its tablet sets up, starts and ends "
        f"each trial and polls the session's state every {POLL_S:g} s, as the page does. One "
        f"server worker on SQLite; {seconds:g} s per level; the robots' clocks start at "
        "random phases of the tick (independent robots' ticks do not line up). "
        "`benchmarks/bench_robot.py`.",
        "",
        "What is measured: **round trip** is the client's, on loopback, from the request's "
        "send to its answer read; **server's own** is the time the server's route took "
        "(the WebSocket answer's `server_ms`, from the message read to the answer built, "
        "including the wait for the write lock; for HTTP the `Server-Timing` header); the "
        "difference is loopback, the server's event loop queue, and the client's own "
        "scheduling. The clients are made cheap (one process, one event loop, a bare "
        "keep-alive HTTP/1.1 client on asyncio streams instead of httpx, messages as "
        "preformatted JSON text, acks not parsed); their CPU is the **client cores** "
        "column, on the same two cores as the server.",
        "",
        "Target: decision p99 < 10 ms. **Criterion: the WebSocket rows with several robots "
        "(4, 8)**, the robot bridge's transport, on a quiet machine. The load average and "
        "the share of the cores others kept busy are measured just before each level (after "
        f"waiting up to {quiet_wait:g} s for it to fall under {busy_limit:.0%}), and others' "
        "share during it (all the cores' busy time less the server's and the clients'); a "
        f"row with others over {busy_limit:.0%} before or during it is not the criterion.",
        "",
        "| robots | decisions over | decisions | round trip p50 (ms) | round trip p99 (ms) "
        "| max (ms) | server's own p50 / p99 (ms) | stream msgs | stream p50 / p99 (ms) "
        "| tablet poll p50 / p99 (ms) | server cores | client cores | load avg "
        "| others busy before / during "
        "| p99 < 10 ms |",
        "|---:|:--|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:--|",
    ]
    for r in rows:
        ok = "yes" if r["decision_ms"]["p99"] < TARGET_P99_MS else "no"
        after = r["machine"].get("others_busy_during")
        during = "?" if after is None else f"{after:.0%}"
        if max(r["machine"]["others_busy"], after or 0.0) > busy_limit:
            ok += " (busy machine: not the criterion)"
        lines.append(
            f"| {r['robots']} | {r['transport']} | {r['decisions']} | {r['decision_ms']['p50']} | "
            f"{r['decision_ms']['p99']} | {r['decision_ms']['max']} | "
            f"{r['server_decision_ms']['p50']} / {r['server_decision_ms']['p99']} | "
            f"{r['stream_messages']} | {r['stream_ms']['p50']} / {r['stream_ms']['p99']} | "
            f"{r['tablet_poll_ms']['p50']} / {r['tablet_poll_ms']['p99']} | "
            f"{r['server_cores']} | {r['client_cores']} | "
            f"{r['machine']['load_average']:.2f} | {r['machine']['others_busy']:.0%} / "
            f"{during} | "
            f"{ok} |"
        )
    watched = [
        f"With {r['robots']} robots ({r['transport']}), an experimenter's monitor page open "
        f"too, polling every {r['monitor_every_s']:g} s ({r['monitor_polls']} polls, "
        f"p50 / p99 {r['monitor_poll_ms']['p50']} / {r['monitor_poll_ms']['p99']} ms)."
        for r in rows
        if r.get("monitor_polls")
    ]
    lines += ["", *watched] if watched else ["", "No monitor page open (`--monitor-every S`)."]
    errors = [e for r in rows for e in r["errors"]]
    lines += ["", f"Errors: {len(errors)}" + (f" (first: {errors[0]})" if errors else "")]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
