"""A human–human study played by bots in pairs (SPEC §7): ``--participants`` bots (100) through
a real server process (one uvicorn worker, a fresh SQLite file), a protocol of two human blocks
(paired anew in each) of ``--rounds`` rounds; then the crossed GLMM of ``corridor analyze glmm``
on its export.

Reports the study's wall time, moves per second, the bots' move latency p50/p95/p99 (a paired
move's answer comes at once; the partner's move resolves the turn later), the server's CPU,
whether every bot finished and the export matched what they did, how many rounds had a person
across (``partner_kind`` human; fallbacks otherwise), and the GLMM's fit time and estimates.
Writes results/pairs_study.json and results/pairs_study.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from harness import (  # noqa: E402
    others_busy,
    sized,
    tree_cpu_seconds,
    write_json,
    write_markdown,
)

import corridor  # noqa: E402
from bots.check import check_export, read_csv  # noqa: E402
from bots.driver import Simulation, policy_named, simulate  # noqa: E402
from bots.local import LocalServer  # noqa: E402

CROSSED = "success ~ condition + block_order + (1 | participant_id) + (1 | partner_id)"


def protocol(rounds: int, turn_seconds: float) -> dict:
    return {
        "name": "bench-pairs",
        "blocks": {"rounds": rounds, "opponents": ["human", "human"]},
        "practice": {"rounds": 0},
        "timing": {"turn_seconds": turn_seconds, "grace_seconds": 0.3, "outcome_seconds": 0.0},
        "human": {"max_wait_seconds": 120, "fallback": "non_te"},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=sized(100, 6))
    parser.add_argument("--rounds", type=int, default=sized(10, 4))
    parser.add_argument("--arrival-seconds", type=float, default=sized(30.0, 0.0))
    # a smoke run's bots move at once: its 1-s turns keep only the timed-out turns' waits short
    parser.add_argument("--turn-seconds", type=float, default=sized(5.0, 1.0))
    parser.add_argument(
        "--time-scale",
        type=float,
        default=sized(1.0, 0.0),
        help="reaction times slept at this share",
    )
    args = parser.parse_args()
    busy = others_busy()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        with LocalServer(folder, protocol(args.rounds, args.turn_seconds)) as server:
            sim = Simulation(
                server.base_url, server.study, args.participants, policy_named("non_te"),
                concurrency=args.participants, seed=1, time_scale=args.time_scale,
                admin_token=server.admin_token, arrival_seconds=args.arrival_seconds,
            )  # fmt: skip
            cpu0, start = tree_cpu_seconds(server.pid), time.perf_counter()
            records, tally = simulate(sim)
            wall = time.perf_counter() - start
            cpu = tree_cpu_seconds(server.pid) - cpu0
            rounds_csv, turns_csv = server.export("rounds"), server.export("turns")
        rounds, turns = read_csv(rounds_csv), read_csv(turns_csv)
        check = check_export(records, rounds, turns)
        # the crossed model on the rounds with a person across (as the report fits it)
        path, out = folder / "rounds.csv", folder / "glmm.json"
        rounds[rounds["partner_kind"] == "human"].to_csv(path, index=False)
        fit_start = time.perf_counter()
        words = ["analyze", "glmm", "--rounds", str(path), "--formula", CROSSED, "--json", str(out)]
        try:
            status = corridor.main(words)
        except SystemExit as stop:  # the CLI's one-line error, printed
            status = stop.code
        fit_seconds = time.perf_counter() - fit_start
        fit = json.loads(out.read_text()) if status == 0 else None
    summary = tally.summary()
    kinds = rounds["partner_kind"].value_counts().to_dict()
    result = {
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{__import__('os').cpu_count()}",
        "others_busy_before": busy,
        "participants": args.participants,
        "rounds_per_block": args.rounds,
        "blocks": 2,
        "time_scale": args.time_scale,
        "arrival_seconds": args.arrival_seconds,
        "wall_seconds": wall,
        "finished": sum(r.finished for r in records),
        "errors": summary["errors"],
        "error_samples": [e for r in records for e in r.errors][:10],
        "turns": summary["turns"],
        "timeouts": summary["timeouts"],
        "moves_per_second": summary["turns_per_second"],
        "move_latency_ms": summary["turn_latency_ms"],
        "server_cpu_cores": cpu / wall,
        "export_ok": check.ok,
        "rounds_exported": len(rounds),
        "partner_kinds": kinds,
        "glmm_status": status,
        "glmm_seconds": fit_seconds,
        "glmm": fit,
    }
    write_json("pairs_study", result)
    q = result["move_latency_ms"]
    lines = [
        "# A human–human study played by bots in pairs",
        "",
        f"Measured {result['measured_at']} on {result['machine']}, Python "
        f"{platform.python_version()}; one uvicorn worker, a fresh SQLite file; "
        f"{args.participants} bots arriving over {args.arrival_seconds:g} s (reaction times × "
        f"{args.time_scale:g}), two human "
        f"blocks of {args.rounds} rounds (paired anew in each), {args.turn_seconds:g} s turns. "
        f"Others' CPU before: {busy:.0%} (the machine is shared).",
        "",
        "| participants | wall (s) | finished | errors | moves | moves/s | p50 (ms) | p95 (ms) "
        "| p99 (ms) | server CPU (cores) | export as played | rounds (human / fallback) "
        "| crossed GLMM (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        f"| {args.participants} | {wall:.1f} | {result['finished']} | {result['errors']} | "
        f"{result['turns']} | {result['moves_per_second']:.1f} | {q['p50']:.1f} | "
        f"{q['p95']:.1f} | {q['p99']:.1f} | {result['server_cpu_cores']:.2f} | "
        f"{'yes' if check.ok else 'NO'} | {kinds.get('human', 0)} / "
        f"{kinds.get('agent_fallback', 0)} | {fit_seconds:.1f} |",
        "",
        "A paired move is answered at once (the partner's move, or the deadline, resolves the "
        "turn), so the latency is a move's own; the bots poll every 50 ms while their partner's "
        "move is to come, and those polls are part of the server's load.",
    ]
    if fit:
        lines += ["", "Crossed GLMM on the export (`" + CROSSED + "`):", "", "```"]
        lines += [json.dumps({k: fit[k] for k in fit if k != "fitted"}, indent=1)[:2000], "```"]
    write_markdown("pairs_study", "\n".join(lines) + "\n")
    print("\n".join(lines))
    if result["error_samples"]:
        print("errors:", *result["error_samples"], sep="\n  ")
    return 0 if check.ok and status == 0 and result["finished"] == args.participants else 1


if __name__ == "__main__":
    sys.exit(main())
