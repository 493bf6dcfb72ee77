"""Decision latency of the robot's policy service with several robots at once, each streaming
positions at 20 Hz over the WebSocket and asking for a decision over HTTP each grid row.

A real server (``corridor serve``, one worker, SQLite) serves a robot study; each robot runs
trials back to back at a brisk 1 m/s (a decision every 0.59 s, about three times the paper's
pace, so that more decisions fall in a run), its tablet's part (set up, start, end) over HTTP.
Latency is the client's round trip on loopback. Target: decision p99 < 10 ms; the criterion
is the WebSocket decision p99 with several robots at once (4 and 8) at 20 Hz, the robot
bridge's transport. Before each level it waits (``--quiet-wait`` seconds at most) until others'
work keeps under ``--busy-limit`` of the cores busy, and records the load beside the figures.
On a quiet machine, one command::

    .venv/bin/python benchmarks/bench_robot.py            # 1, 4, 8 robots, ws and http, 40 s each
    .venv/bin/python benchmarks/bench_robot.py --robots 4,8 --transports ws   # the criterion only

Writes results/robot.json and results/robot.md.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import websockets

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent))

from harness import BUSY_LIMIT, CpuSampler, results_dir, sized, wait_until_quiet  # noqa: E402

from bots.local import LocalServer  # noqa: E402
from study_protocol import DEFAULT_PROTOCOL  # noqa: E402

ROBOTS = sized((1, 4, 8), (2,))
SECONDS = sized(40.0, 1.0)  # a level starts trials for this long, and ends the last one
HZ = 20.0
PACE = sized(1.0, 2.0)  # m/s (the protocol's most): a smoke run's trial takes 1.5 s, not 3
ROW_M, COLUMN_M = 6.5 / 11, 2.5 / 5
TARGET_P99_MS = 10.0


def centre(column: int, row: int) -> dict:
    return {"x": (column + 0.5) * COLUMN_M, "y": (row + 0.5) * ROW_M}


async def robot(
    base: str, admin: dict, code: str, stop_at: float, out: dict, transport: str
) -> None:
    async with httpx.AsyncClient(base_url=base, timeout=30) as client:
        r = await client.post(
            f"/api/admin/robot/studies/{code}/sessions",
            json={"consent": True, "age": 30, "gender": "Male", "simulated": True},
            headers=admin,
        )
        session = r.raise_for_status().json()
        sid, token = session["session"], session["robot_token"]
        headers = {"Authorization": f"Bearer {token}"}
        ws_url = base.replace("http://", "ws://") + f"/api/robot/sessions/{sid}/stream"
        async with websockets.connect(ws_url, additional_headers=headers) as ws:
            t = 0.0
            while time.monotonic() < stop_at:
                trial = (
                    await client.post(f"/api/admin/robot/sessions/{sid}/trials", headers=admin)
                ).json()
                await client.post(f"/api/admin/robot/trials/{trial['id']}/start", headers=admin)
                column, human = trial["robot_start"]["column"], trial["start_position"]
                long, step = ROW_M / 2, 0
                next_tick = time.monotonic()
                while step <= 5 and time.monotonic() < stop_at + 5:
                    t += 1 / HZ
                    robot_at = {"x": (column + 0.5) * COLUMN_M, "y": long}
                    human_at = {"x": (human + 0.5) * COLUMN_M, "y": 6.5 - long}
                    if step < 5 and long >= (step + 0.5) * ROW_M - 1e-9:
                        body = {
                            "trial": trial["id"], "step": step, "t": round(t, 4),
                            "frame": "corridor", "robot": robot_at, "human": human_at,
                        }  # fmt: skip
                        start = time.perf_counter()
                        if transport == "http":
                            r = await client.post(
                                f"/api/robot/sessions/{sid}/decisions", json=body, headers=headers
                            )
                            answer = r.json() if r.status_code == 200 else {"error": r.text}
                            timing = r.headers.get("server-timing", "app;dur=nan")
                            answer["server_ms"] = float(timing.rsplit("=", 1)[1])
                        else:
                            await ws.send(json.dumps({"type": "decision", **body}))
                            answer = json.loads(await ws.recv())
                        out["decision"].append(1e3 * (time.perf_counter() - start))
                        out["server"].append(answer.get("server_ms", float("nan")))
                        if "waypoint_cell" not in answer:
                            out["errors"].append(str(answer)[:200])
                            break
                        column = answer["waypoint_cell"]["column"]
                        step += 1
                    else:
                        message = {
                            "type": "track", "trial": trial["id"], "frame": "corridor",
                            "t": round(t, 4), "robot": robot_at, "human": human_at,
                        }  # fmt: skip
                        start = time.perf_counter()
                        await ws.send(json.dumps(message))
                        answer = json.loads(await ws.recv())
                        out["stream"].append(1e3 * (time.perf_counter() - start))
                        if answer["type"] != "ack":
                            out["errors"].append(str(answer)[:200])
                    if step == 5 and long >= 5.5 * ROW_M - 1e-9:
                        break
                    long = min(long + PACE / HZ, 5.5 * ROW_M)
                    next_tick += 1 / HZ
                    await asyncio.sleep(max(0.0, next_tick - time.monotonic()))
                r = await client.post(f"/api/admin/robot/trials/{trial['id']}/end", headers=admin)
                out["trials"] += r.status_code == 200


def pct(values, q) -> float:
    return round(float(np.percentile(values, q)), 2) if values else float("nan")


async def level(server: LocalServer, robots: int, transport: str, seconds: float) -> dict:
    admin = {"Authorization": f"Bearer {server.admin_token}"}
    outs = [
        {"decision": [], "server": [], "stream": [], "errors": [], "trials": 0}
        for _ in range(robots)
    ]
    stop_at = time.monotonic() + seconds
    await asyncio.gather(
        *(robot(server.base_url, admin, server.study, stop_at, out, transport) for out in outs)
    )
    decision = [v for o in outs for v in o["decision"]]
    stream = [v for o in outs for v in o["stream"]]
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
            with CpuSampler(server._process.pid) as cpu:
                result = asyncio.run(level(server, robots, transport, args.seconds))
            result.update(machine=machine, server_cores=round(cpu.cores, 3),
                          server_busiest_second=round(cpu.busiest, 3))  # fmt: skip
            rows.append(result)
            print(json.dumps(result), flush=True)
    out = results_dir()
    summary = {"hz": HZ, "pace_mps": PACE, "seconds": args.seconds, "levels": rows}
    (out / "robot.json").write_text(json.dumps(summary, indent=2))
    lines = [
        "# Robot policy service: decision latency with several robots at once",
        "",
        f"Each robot streams positions at {HZ:g} Hz over the WebSocket (each message answered) "
        "and asks for a decision each grid row (over the WebSocket, or POST .../decisions), "
        f"walking at {PACE:g} m/s; one server worker on SQLite; {args.seconds:g} s per level; "
        "client round trips on loopback, the clients in one process on the same machine "
        "(`benchmarks/bench_robot.py`). Target: decision p99 < 10 ms. **Criterion: the "
        "WebSocket rows with several robots (4, 8)**, the robot bridge's transport. Load "
        "average and the share of the cores others kept busy are measured just before each "
        f"level (after waiting up to {args.quiet_wait:g} s for it to fall under "
        f"{args.busy_limit:.0%}).",
        "",
        "| robots | decisions over | decisions | p50 (ms) | p99 (ms) | max (ms) "
        "| server's own p50 / p99 (ms) | stream msgs "
        "| stream p50 (ms) | stream p99 (ms) | server cores | load avg | others busy "
        "| p99 < 10 ms |",
        "|---:|:--|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:--|",
    ]
    for r in rows:
        ok = r["decision_ms"]["p99"] < TARGET_P99_MS
        lines.append(
            f"| {r['robots']} | {r['transport']} | {r['decisions']} | {r['decision_ms']['p50']} | "
            f"{r['decision_ms']['p99']} | {r['decision_ms']['max']} | "
            f"{r['server_decision_ms']['p50']} / {r['server_decision_ms']['p99']} | "
            f"{r['stream_messages']} | "
            f"{r['stream_ms']['p50']} | {r['stream_ms']['p99']} | {r['server_cores']} | "
            f"{r['machine']['load_average']:.2f} | {r['machine']['others_busy']:.0%} | "
            f"{'yes' if ok else 'no'} |"
        )
    errors = [e for r in rows for e in r["errors"]]
    lines += ["", f"Errors: {len(errors)}" + (f" (first: {errors[0]})" if errors else "")]
    (out / "robot.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
