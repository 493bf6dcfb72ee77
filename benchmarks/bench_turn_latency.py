"""Turn latency over real HTTP: move sent → result received, many participants at once.

Starts ``corridor serve`` (uvicorn, one process, SQLite file in WAL mode, the shipped opponents)
and lets simulated participants play through the JSON API as the browser does. Two scenarios:

- ``saturation``: every participant sends its next move as soon as the last one returns;
- ``paced``: more participants, each thinking 0.5–2.0 s per move, as people do within the
  5 s turn.

Writes results/turn_latency.json and results/turn_latency.md.
"""

from __future__ import annotations

import asyncio
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

HERE = Path(__file__).parent
BIN = Path(sys.executable).parent
TOKEN = "bench-admin-token"
ROUNDS = 20  # one block of 20 rounds = 100 moves per participant
SCENARIOS = {
    "saturation": {"participants": 32, "think_s": (0.0, 0.0)},
    "paced": {"participants": 50, "think_s": (0.5, 2.0)},
    "paced-20": {"participants": 20, "think_s": (0.5, 2.0)},  # a typical recruitment wave
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(folder: Path) -> tuple[subprocess.Popen, str]:
    protocol = folder / "bench.json"
    protocol.write_text(
        json.dumps(
            {
                "name": "bench",
                "blocks": {"rounds": ROUNDS},
                "practice": {"rounds": 0},
                "timing": {"outcome_seconds": 0.0, "turn_seconds": 30.0},
            }
        )
    )
    port = free_port()
    process = subprocess.Popen(
        [
            *(str(BIN / "corridor"), "serve", "--port", str(port), "--protocol", str(protocol)),
            *("--db", f"sqlite:///{folder / 'bench.sqlite'}"),
        ],
        cwd=folder,
        env={**os.environ, "CORRIDOR_ADMIN_TOKEN": TOKEN, "CORRIDOR_ENROL_RATE_LIMIT": "100000"},
        stdout=subprocess.DEVNULL,
        stderr=open(folder / "server.log", "w"),  # noqa: SIM115 - lives as long as the server
    )
    base = f"http://127.0.0.1:{port}"
    for _ in range(150):
        try:
            httpx.get(f"{base}/api/admin/studies", headers={"Authorization": f"Bearer {TOKEN}"})
            return process, base
        except httpx.HTTPError:
            time.sleep(0.2)
    process.kill()
    raise RuntimeError("the server did not start")


async def participant(client, code, think, rng, latencies):
    r = await client.post(f"/api/studies/{code}/participants", json={"consent": True})
    headers = {"Authorization": f"Bearer {r.json()['token']}"}
    await client.post(
        "/api/participant/demographics", json={"age": 30, "gender": "Male"}, headers=headers
    )
    await client.post("/api/participant/instructions", headers=headers)
    state = (await client.post("/api/game/start", headers=headers)).json()
    while state["stage"] == "play":
        game = state["game"]
        if think[1]:
            await asyncio.sleep(rng.uniform(*think))
        move = {
            "block": game["block"],
            "round": game["round"]["index"],
            "turn": game["turn"],
            "action": ("left", "straight", "right")[int(rng.integers(3))],
        }
        t0 = time.perf_counter()
        r = await client.post("/api/game/moves", json=move, headers=headers)
        latencies.append(time.perf_counter() - t0)
        if r.status_code != 200:
            raise RuntimeError(f"move refused: {r.status_code} {r.text}")
        state = r.json()["state"]


async def run(base: str, code: str, participants: int, think) -> dict:
    latencies: list[float] = []
    limits = httpx.Limits(max_connections=participants + 10)
    async with httpx.AsyncClient(base_url=base, limits=limits, timeout=60) as client:
        start = time.perf_counter()
        await asyncio.gather(
            *(
                participant(client, code, think, np.random.default_rng(k), latencies)
                for k in range(participants)
            )
        )
        wall = time.perf_counter() - start
    ms = np.array(latencies) * 1e3
    return {
        "load_average_1min_after": round(os.getloadavg()[0], 2),
        "participants": participants,
        "think_s": list(think),
        "moves": len(ms),
        "moves_per_s": round(len(ms) / wall, 1),
        "p50_ms": round(float(np.percentile(ms, 50)), 2),
        "p90_ms": round(float(np.percentile(ms, 90)), 2),
        "p99_ms": round(float(np.percentile(ms, 99)), 2),
        "max_ms": round(float(ms.max()), 2),
    }


def main() -> None:
    results = {
        "what": "POST /api/game/moves latency seen by the client, HTTP on 127.0.0.1",
        "server": "corridor serve: one uvicorn process, SQLite (WAL), shipped opponents",
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}",
        "rounds_per_participant": ROUNDS,
        "scenarios": {},
    }
    results["load_average_1min_before"] = round(os.getloadavg()[0], 2)
    for name, scenario in SCENARIOS.items():
        with tempfile.TemporaryDirectory() as folder:
            process, base = start_server(Path(folder))
            try:
                admin = {"Authorization": f"Bearer {TOKEN}"}
                code = httpx.get(f"{base}/api/admin/studies", headers=admin).json()[-1]["code"]
                results["scenarios"][name] = asyncio.run(
                    run(base, code, scenario["participants"], scenario["think_s"])
                )
            finally:
                process.terminate()
                process.wait(10)
                log = (Path(folder) / "server.log").read_text()
                if log.strip():
                    print(log[-3000:], file=sys.stderr)
        print(name, results["scenarios"][name], flush=True)
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "turn_latency.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = [
        "# Turn latency (move sent → result received)",
        "",
        f"{results['what']}; {results['server']}; {results['machine']}.",
        f"Each participant plays one block of {ROUNDS} rounds (100 moves).",
        "",
        "The machine is shared: the 1-minute load average before the run was "
        f"{results['load_average_1min_before']} (on {os.cpu_count()} CPUs); figures from a busy "
        "machine are worse than the server alone would give.",
        "",
        "| scenario | participants | think time (s) | moves | moves/s | p50 (ms) | p90 (ms) "
        "| p99 (ms) | max (ms) | load after |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in results["scenarios"].items():
        lines.append(
            f"| {name} | {r['participants']} | {r['think_s'][0]}–{r['think_s'][1]} | {r['moves']} "
            f"| {r['moves_per_s']} | {r['p50_ms']} | {r['p90_ms']} | {r['p99_ms']} "
            f"| {r['max_ms']} | {r['load_average_1min_after']} |"
        )
    (out / "turn_latency.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
