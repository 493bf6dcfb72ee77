"""Load on one study server: C simulated participants at once, for a bounded time, on loopback.

Writes benchmarks/results/load.json and load.md. Run from the repository root:
``.venv/bin/python benchmarks/bench_load.py [--seconds 90] [--arrival-seconds 30]
[--concurrency 25,100,250,500] [--across agents,pairs] [--workers 1] [--processes 2] [--db URL]
[--before REF] [--repeats 1] [--quiet-wait 300]``.
The participants of a level arrive evenly over the first ``--arrival-seconds`` (as a
recruitment wave does, not all in one second), then all play. Each level gets a fresh server
(SQLite file, or a new PostgreSQL database on the cluster ``--db`` names) with the default
protocol (5 s turns, 2 s outcome); participants keep real-time reaction times (ex-Gaussian,
mean ~0.7 s) and play from consent on. The bots run in ``--processes`` processes beside the
server on the same cores, and their own CPU share is recorded. Afterwards the export is checked
against the bots' record: lost and duplicated turns must be 0. ``--before REF``: each level is
run first with the server of commit REF, so that before and after come from one run.
``--repeats N`` runs every level N times over (each a fresh server), for the spread that a
shared machine gives one figure: the table then ends with each level's median and range.
``--across``: who sits across the corridor, each level run for each: ``agents`` (the default
protocol: practice, then three agent blocks) and ``pairs`` (SPEC §7: one human block and no
practice, so that every move is a paired one: the bots meet in the lobby by arrival and play
each other; a pair's turn is two participants' moves and one resolution, and the side that
moved first polls the state every 50 ms until the other's move comes). Paired bots enrol as test
data (they share the loopback address, which the lobby pairs only for test data).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from harness import (
    BUSY_LIMIT,
    CpuSampler,
    served_versions,
    sized,
    wait_until_quiet,
    write_json,
    write_markdown,
)

from bots.check import check_export, read_csv
from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer
from study_protocol.schema import Timing

ROOT = Path(__file__).resolve().parents[1]
#: The issue's goals: move p99 under these many ms at these many participants.
GOALS_P99_MS = {100: 50.0, 250: 100.0, 500: 250.0}
#: The protocol of each kind of level (``--across``).
PROTOCOLS = {
    "agents": {"name": "load"},
    "pairs": {
        "name": "load-pairs",
        "practice": {"rounds": 0},
        "blocks": {"opponents": ["human"]},
        "human": {"max_wait_seconds": 120.0, "fallback": "non_te"},
    },
}


#: After a level's cutoff a paired bot's acknowledged move may still wait for its partner's
#: (its turn open, the deadline to come), and the turn export lists resolved turns only: such
#: a turn was counted lost (12 at 100 pairs in one run, 0 in others: whether the rounds export
#: before it outlasted the deadline). So the check waits until every turn open at the cutoff is
#: past its deadline and grace (the protocol's 5 s + 0.3 s, and a margin): the export's own sweep
#: then resolves it by the server's rules (the move kept, the silent side timed out).
SETTLE_SECONDS = Timing().turn_seconds + Timing().grace_seconds + 0.7


#: What the lost / duplicated column counts (the table's note).
LOST_NOTE = (
    "Lost / duplicated turns: each turn a bot played (its move acknowledged, or left to time "
    "out) looked up in the turn export, which lists resolved turns only. With pairs the export "
    "waits until the turns open at the cutoff are past their deadline: a move acknowledged "
    "while the partner's was still to come is resolved then, the move kept. Without the wait "
    "such turns counted as lost: 12 at 100 pairs in one run (a probe of 40 paired bots for 20 s: "
    "9 turns open with a move at the cutoff, 9 lost in an export at once, none in one 6 s later, "
    "none duplicated or changed), none where the rounds export before it outlasted the deadline."
)


def new_database(url: str | None, name: str) -> str | None:
    """A new database on the PostgreSQL server of ``url`` (None: the level's SQLite file)."""
    if url is None:
        return None
    import psycopg

    with psycopg.connect(url, autocommit=True) as db:
        db.execute(f'DROP DATABASE IF EXISTS "{name}"')
        db.execute(f'CREATE DATABASE "{name}"')
    return url.rsplit("/", 1)[0] + "/" + name


def run_level(
    args, concurrency: int, version: str, source: Path | None, across: str = "agents"
) -> dict:
    machine = wait_until_quiet(at_most=args.quiet_wait)
    with tempfile.TemporaryDirectory(prefix="corridor-load-") as tmp:
        url = new_database(args.db, f"load_{version}_{across}_{concurrency}")
        protocol = PROTOCOLS[across]
        with LocalServer(Path(tmp), protocol, url, args.workers, source) as server:
            sim = Simulation(
                server.base_url,
                server.study,
                participants=concurrency,
                policy=policy_named("non_te_one"),
                concurrency=concurrency,
                seed=concurrency,
                time_scale=1.0,
                max_seconds=args.seconds,
                arrival_seconds=args.arrival_seconds,
                processes=args.processes,
                simulated=across == "pairs",
            )
            with CpuSampler(server.pid) as server_cpu:
                records, tally = simulate(sim)
            if across == "pairs":
                time.sleep(SETTLE_SECONDS)  # the turns open at the cutoff fall due
            rounds = read_csv(server.export("rounds"))
            check = check_export(records, rounds, read_csv(server.export("turns")))
    summary = tally.summary()
    kinds = rounds["partner_kind"].value_counts().to_dict() if "partner_kind" in rounds else {}
    return {
        "version": version,
        "concurrency": concurrency,
        "across": across,
        "rounds_by_partner": {k: int(v) for k, v in kinds.items()},
        **{f"machine_{k}": v for k, v in machine.items()},
        "moves": len(tally.latencies),
        "moves_per_second": len(tally.latencies) / summary["wall_seconds"],
        "requests_per_second": summary["requests_per_second"],
        "turn_latency_ms": summary["turn_latency_ms"],
        "server_time_ms": summary["server_time_ms"],
        "client_cpu_share": summary["client_cpu_share"],
        "server_cores": server_cpu.cores,
        "busiest_worker_second": server_cpu.busiest,
        "timeouts": summary["timeouts"],
        "refused_late": summary["refused_late"],
        "errors": summary["errors"],
        "lost_turns": check.lost_turns,
        "duplicated_turns": check.duplicated_turns,
        "mismatches": len(check.mismatches),
        "turns_checked": check.turns_checked,
    }


def markdown(result: dict) -> str:
    backend = result["backend"]
    lines = [
        "# Load: simulated participants against one server",
        "",
        f"Measured {result['measured_at']} on {result['machine']}; each level "
        f"{result['seconds']:.0f} s on loopback (arrivals spread over the first "
        f"{result['arrival_seconds']:.0f} s), a fresh {backend} database, "
        f"{result['workers']} uvicorn worker(s), real-time reaction times; "
        f"the bots run in {result['processes']} process(es) on the same cores. Goals: move p99 "
        + ", ".join(f"< {ms:.0f} ms at {c}" for c, ms in GOALS_P99_MS.items())
        + " participants, no errors, no timeouts but the bots' own. Across: `agents`, the "
        "default protocol (4 practice rounds, then agent blocks); `pairs`, one human block and "
        "no practice, the bots paired by arrival (rounds: with a person across / the fallback "
        "agent's).",
        "",
        "| version | participants | across | rounds (human / fallback) | moves/s | requests/s "
        "| p50 (ms) | p95 (ms) | p99 (ms) "
        "| server p50 | server p95 | server p99 | timeouts (refused late) | errors "
        "| lost / duplicated turns | turns checked | server's CPU (cores) "
        "| busiest worker-second | bots' CPU | load avg before | others' CPU before |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["levels"]:
        q, server = r["turn_latency_ms"], r["server_time_ms"]
        lines.append(
            f"| {r['version']} | {r['concurrency']} | {r.get('across', 'agents')} | "
            f"{_partners(r)} | {r['moves_per_second']:.1f} | "
            f"{r['requests_per_second']:.1f} | {q['p50']:.1f} | {q['p95']:.1f} | "
            f"{q['p99']:.1f} | {server['p50']:.2f} | {server['p95']:.2f} | "
            f"{server['p99']:.2f} | {r['timeouts']} ({r['refused_late']}) | {r['errors']} | "
            f"{r['lost_turns']} / {r['duplicated_turns']} | {r['turns_checked']} | "
            f"{_cores(r, 'server_cores')} | {_cores(r, 'busiest_worker_second')} | "
            f"{r['client_cpu_share']:.0%} | {r['machine_load_average']:.1f} | "
            f"{r['machine_others_busy']:.0%} |"
        )
    lines += _spread(result["levels"])
    lines += [
        "",
        "p50–p99: a move's latency as the bots see it (sent → answer read). Server p50–p99: "
        "the server's own time for the move (its Server-Timing header: from the request "
        "reaching the app to the answer), which leaves out queueing before the app, the "
        "network and the bots' own event loop. Timeouts: turns the bots chose to leave (1 % "
        "of turns) plus those they sent in time but the server had already timed out (refused "
        "late). Server's CPU: the cores the server's processes used over the level, on average; "
        "busiest worker-second: the most of one core that one worker took in any one second "
        "(a worker's event loop runs on one core, so near 1.00 it had more to do than a core "
        "gives, and the moves waited in front of it). Bots' CPU: the share of the machine's "
        "cores the simulated participants used.",
        "",
        LOST_NOTE,
        "",
        "The machine is shared. Others' CPU: the share of the cores that other work took in "
        "the 5 s before the level, niced work included (with the kernel's autogroups, niced "
        "work of another session competes as any other); a level waits while it is above "
        f"{BUSY_LIMIT:.0%}.",
        "",
    ]
    return "\n".join(lines)


def _spread(levels: list[dict]) -> list[str]:
    """Each (version, level) run more than once: the median move p99 and its range."""
    runs: dict[tuple[str, int, str], list[float]] = {}
    for r in levels:
        key = (r["version"], r["concurrency"], r.get("across", "agents"))
        runs.setdefault(key, []).append(r["turn_latency_ms"]["p99"])
    repeated = {key: p99s for key, p99s in runs.items() if len(p99s) > 1}
    if not repeated:
        return []
    lines = ["", "| version | participants | across | runs | p99, median (ms) | p99, range (ms) |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for (version, concurrency, across), p99s in repeated.items():
        lines.append(
            f"| {version} | {concurrency} | {across} | {len(p99s)} | "
            f"{statistics.median(p99s):.1f} | "
            f"{min(p99s):.1f}–{max(p99s):.1f} |"
        )
    return lines


def _partners(level: dict) -> str:
    kinds = level.get("rounds_by_partner", {})
    if level.get("across", "agents") != "pairs":
        return "–"
    return f"{kinds.get('human', 0)} / {kinds.get('agent_fallback', 0)}"


def _cores(level: dict, key: str) -> str:
    return f"{level[key]:.2f}" if key in level else "–"  # results from before the column


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # A smoke run: one level of one pair for a few seconds.
    parser.add_argument("--seconds", type=float, default=sized(90.0, 4.0))
    parser.add_argument("--concurrency", default=sized("25,100,250,500", "2"))
    parser.add_argument("--db", help="a PostgreSQL server's URL (default: a SQLite file per "
                        "level); each level gets a new database on it")  # fmt: skip
    parser.add_argument("--workers", type=int, default=1, help="uvicorn workers (default 1)")
    parser.add_argument("--processes", type=int, default=sized(2, 1),
                        help="processes the bots are spread over (default 2)")  # fmt: skip
    parser.add_argument("--arrival-seconds", type=float, default=sized(30.0, 0.0),
                        help="arrivals spread evenly over this long (default 30)")  # fmt: skip
    parser.add_argument("--before", metavar="REF",
                        help="run each level with the server of this commit too")  # fmt: skip
    parser.add_argument("--repeats", type=int, default=1,
                        help="run every level this many times (default 1)")  # fmt: skip
    parser.add_argument("--out", default="load", help="results file name (default load)")
    parser.add_argument("--across", default=sized("agents,pairs", "pairs"),
                        help="who sits across: agents, pairs, or both (default)")  # fmt: skip
    parser.add_argument("--quiet-wait", type=float, default=300.0,
                        help="the longest wait for a quiet machine (default 300)")  # fmt: skip
    args = parser.parse_args()
    levels = [int(c) for c in args.concurrency.split(",")]
    kinds = [k.strip() for k in args.across.split(",") if k.strip()]
    if not kinds or any(k not in PROTOCOLS for k in kinds):
        parser.error(
            f"--across takes {', '.join(PROTOCOLS)} (comma separated), not {args.across!r}"
        )
    if not 0 <= args.quiet_wait <= 3600:
        parser.error("--quiet-wait must be in 0..3600 s")
    if args.seconds <= 0 or args.seconds > 600 or any(not 1 <= c <= 1000 for c in levels):
        parser.error("--seconds must be in (0, 600] and each level in 1..1000")
    if not 1 <= args.repeats <= 20:
        parser.error("--repeats must be in 1..20")
    versions = served_versions(args.before)
    result = {
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        "backend": "PostgreSQL" if args.db else "SQLite",
        "workers": args.workers,
        "processes": args.processes,
        "seconds": args.seconds,
        "arrival_seconds": args.arrival_seconds,
        "levels": [],
    }
    for c, _, across in itertools.product(levels, range(args.repeats), kinds):
        for version, source in versions:
            print(f"== {version}: {c} participants, {across}, for {args.seconds:.0f} s", flush=True)
            level = run_level(args, c, version.split()[0], source, across)
            level["version"] = version
            print(json.dumps(level, default=float), flush=True)
            result["levels"].append(level)
    write_json(f"{args.out}", result)
    write_markdown(f"{args.out}", markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
