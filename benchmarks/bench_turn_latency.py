"""Turn latency and the server's time per move, over real HTTP, with many participants at once.

Serves ``corridor serve`` (one uvicorn process, the shipped opponents) on SQLite (WAL) and on
PostgreSQL (a throwaway cluster with PostgreSQL's durable defaults, and the same with
``synchronous_commit=off``, which keeps a commit from waiting for the disk), and lets simulated
participants play through the JSON API as the browser does:

- ``saturation``: 32 participants, each sending its next move as soon as the last returns;
- ``paced``: 50 participants thinking 0.5-2.0 s per move, as people do within the 5 s turn.

The server's own time per move is its ``Server-Timing`` header (request reaching the app to
the answer). ``--before REF`` serves each configuration with commit REF's server too, in the
same run. Writes results/turn_latency.json and results/turn_latency.md.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from harness import (  # noqa: E402
    BUSY_LIMIT,
    postgres,
    served_versions,
    sized,
    wait_until_quiet,
    write_json,
    write_markdown,
)

from bots.driver import Api, Tally, client_session, consent, run_loop  # noqa: E402
from bots.local import LocalServer  # noqa: E402

SCENARIOS = sized(
    {
        "saturation": {"participants": 32, "think_s": (0.0, 0.0), "moves": 100},
        "paced": {"participants": 50, "think_s": (0.5, 2.0), "moves": 40},
    },
    {"paced": {"participants": 2, "think_s": (0.0, 0.01), "moves": 5}},  # a smoke run
)
#: The issue's goals for the server's time per move (Server-Timing p50), ms.
GOALS_MS = {"sqlite": 1.5, "postgresql": 2.5}
PROTOCOL = {
    "name": "bench",
    "blocks": {"rounds": 100},
    "practice": {"rounds": 0},
    "timing": {"outcome_seconds": 0.0, "turn_seconds": 30.0},
}


def _ms(header: str) -> float:
    return float(header.split("dur=")[1])


async def participant(base, code, scenario, rng, latencies, server_ms):
    # A connection of its own, as a browser has; aiohttp, as the bots (bots/driver.py): httpx's
    # CPU per request was the client taking the server's cores at saturation.
    async with client_session(connections=1) as client:
        api = Api(client, base, Tally())
        api.token = (await api.call("POST", f"/api/studies/{code}/participants",
                                    consent())).json()["token"]  # fmt: skip
        await api.call("POST", "/api/participant/demographics", {"age": 30, "gender": "Male"})
        await api.call("POST", "/api/participant/instructions")
        state = (await api.call("POST", "/api/game/start")).json()
        think = scenario["think_s"]
        for _ in range(scenario["moves"]):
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
            r = await api.call("POST", "/api/game/moves", move)
            latencies.append(time.perf_counter() - t0)
            server_ms.append(_ms(r.headers["server-timing"]))
            state = r.json()["state"]


async def run(base: str, code: str, scenario: dict) -> dict:
    latencies: list[float] = []
    server_ms: list[float] = []
    start = time.perf_counter()
    await asyncio.gather(
        *(
            participant(base, code, scenario, np.random.default_rng(k), latencies, server_ms)
            for k in range(scenario["participants"])
        )
    )
    wall = time.perf_counter() - start
    ms, server = np.array(latencies) * 1e3, np.array(server_ms)
    return {
        "participants": scenario["participants"],
        "think_s": list(scenario["think_s"]),
        "moves": len(ms),
        "moves_per_s": round(len(ms) / wall, 1),
        **{f"p{q}_ms": round(float(np.percentile(ms, q)), 2) for q in (50, 90, 99)},
        "max_ms": round(float(ms.max()), 2),
        **{f"server_p{q}_ms": round(float(np.percentile(server, q)), 3) for q in (50, 90, 99)},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", metavar="REF", help="also serve commit REF, in this run")
    parser.add_argument(
        "--backends", default=sized("sqlite,postgresql,postgresql-async", "postgresql")
    )
    args = parser.parse_args()
    versions = served_versions(args.before)
    backends = args.backends.split(",")
    cluster = None
    if any(b.startswith("postgresql") for b in backends):
        cluster = postgres()
    results = {
        "what": "POST /api/game/moves: latency seen by the client, and the server's own time "
        "(Server-Timing), HTTP on 127.0.0.1, each participant a connection of its own (aiohttp, "
        "as the bots: bots/driver.py)",
        "server": "corridor serve: one uvicorn process, shipped opponents",
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}",
        "runs": [],
    }
    try:
        for backend in backends:
            for name, scenario in SCENARIOS.items():
                for version, source in versions:
                    machine = wait_until_quiet()
                    with tempfile.TemporaryDirectory() as folder:
                        url = None
                        if backend == "postgresql":
                            url = cluster.new_database()
                        elif backend == "postgresql-async":
                            url = cluster.new_database(synchronous_commit="off")
                        with LocalServer(Path(folder), PROTOCOL, url, source=source) as server:
                            row = run_loop(run(server.base_url, server.study, scenario))
                    row.update(backend=backend, scenario=name, version=version, **machine)
                    print(json.dumps(row), flush=True)
                    results["runs"].append(row)
    finally:
        if cluster is not None:
            cluster.stop()
    write_json("turn_latency", results)
    write_markdown("turn_latency", markdown(results))
    print(markdown(results))


BACKENDS = {
    "sqlite": "SQLite (WAL, synchronous=NORMAL)",
    "postgresql": "PostgreSQL, durable defaults (a commit waits for its fsync)",
    "postgresql-async": "PostgreSQL, synchronous_commit=off",
}


def markdown(results: dict) -> str:
    lines = [
        "# Turn latency and the server's time per move",
        "",
        f"{results['what']}; {results['server']}; {results['machine']}. Scenarios: "
        + "; ".join(
            f"{name}: {s['participants']} participants, {s['moves']} moves each, thinking "
            f"{s['think_s'][0]}–{s['think_s'][1]} s"
            for name, s in SCENARIOS.items()
        )
        + ". Goals: server p50 ≤ "
        + ", ".join(f"{ms} ms on {b}" for b, ms in GOALS_MS.items())
        + ".",
        "",
        "| back end | scenario | version | moves/s | p50 (ms) | p90 (ms) | p99 (ms) | max (ms) "
        "| server p50 (ms) | server p90 | server p99 | load avg | others' CPU |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results["runs"]:
        lines.append(
            f"| {BACKENDS[r['backend']]} | {r['scenario']} | {r['version']} | "
            f"{r['moves_per_s']} | {r['p50_ms']} | {r['p90_ms']} | {r['p99_ms']} | "
            f"{r['max_ms']} | {r['server_p50_ms']} | {r['server_p90_ms']} | "
            f"{r['server_p99_ms']} | {r['load_average']:.1f} | {r['others_busy']:.0%} |"
        )
    lines += [
        "",
        "On PostgreSQL the work runs in the thread pool, so at saturation all 32 requests wait "
        "inside the app and its server time is mostly that queue (about 32 / moves per "
        "second); on SQLite they wait before it, on the event loop.",
        "",
        "Before and after alternate within the run, each on a fresh database. Others' CPU: "
        "the share of the cores other work took in the 5 s before a run (niced work "
        f"included); a run waits while it is above {BUSY_LIMIT:.0%}.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
