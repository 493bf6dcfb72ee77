"""`corridor simulate`: simulated participants play a running study through its HTTP API."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from agents.participants import POLICIES


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {value}")
    return value


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def register(subparsers) -> None:
    simulate = subparsers.add_parser(
        "simulate",
        help="simulated participants play a running study end to end over HTTP",
        description="Each simulated participant goes through the whole protocol with the "
        "participant API the browser uses. Policies: "
        + "; ".join(f"{p.name}: {p.description}" for p in POLICIES.values()),
    )
    simulate.add_argument("--url", required=True,
                          help="the participant link, http://HOST:PORT/?study=CODE")  # fmt: skip
    simulate.add_argument("--participants", type=_positive, required=True)
    simulate.add_argument("--policy", "--participant-policy", dest="policy", default="non_te",
                          metavar="POLICY",
                          help=f"the participant's seat: one of {', '.join(POLICIES)}, or a P1 "
                          "artefact file (.npz) (default non_te)")  # fmt: skip
    simulate.add_argument("--concurrency", type=_positive, default=10,
                          help="participants playing at once (default 10)")  # fmt: skip
    simulate.add_argument("--seed", type=int, default=0)
    simulate.add_argument("--time-scale", type=_non_negative, default=1.0,
                          help="sleep this share of each drawn reaction time "
                          "(1: real time, 0: answer at once; default 1)")  # fmt: skip
    simulate.add_argument("--arrival-seconds", type=_non_negative, default=0.0,
                          help="spread the arrivals evenly over this many seconds "
                          "(default 0: all at once)")  # fmt: skip
    simulate.add_argument("--processes", type=_positive, default=1,
                          help="spread the participants over this many processes (default 1; "
                          "one keeps about a core busy at a few hundred participants)")  # fmt: skip
    simulate.add_argument("--max-seconds", type=_non_negative,
                          help="stop after this long, participants unfinished")  # fmt: skip
    simulate.add_argument("--admin-token",
                          help="experimenter token (default: $CORRIDOR_ADMIN_TOKEN); the non_te "
                          "policy needs it to learn each block's opponent")  # fmt: skip
    simulate.add_argument("--json", type=Path, help="also write the summary as JSON here")
    simulate.set_defaults(run=run_simulate)


def progress_bar(total: int, description: str):
    """A tqdm bar over finished participants with the running counts; returns (bar, update)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=description, unit="participant", dynamic_ncols=True)

    def update(tally) -> None:
        bar.n = tally.finished
        bar.set_postfix(rounds=tally.rounds, timeouts=tally.timeouts, errors=tally.errors)

    return bar, update


def summary_text(summary: dict) -> str:
    q = summary["turn_latency_ms"]
    return (
        f"{summary['finished']} of {summary['participants']} participants finished; "
        f"{summary['rounds']} rounds, {summary['turns']} turns, {summary['timeouts']} timed out, "
        f"{summary['errors']} errors; {summary['wall_seconds']:.1f} s, "
        f"{summary['turns_per_second']:.1f} turns/s; move latency p50/p95/p99 "
        f"{q['p50']:.1f}/{q['p95']:.1f}/{q['p99']:.1f} ms; the simulation used "
        f"{summary['client_cpu_share']:.0%} of the machine's CPU"
    )


def run_simulate(args) -> int:
    from bots.driver import Simulation, SimulationError, policy_named, simulate, study_from_link
    from corridor import CommandError

    try:
        policy = policy_named(args.policy)
        base_url, study = study_from_link(args.url)
    except SimulationError as error:
        raise CommandError(str(error)) from None
    if study is None:
        raise CommandError(
            f"the URL names no study: give the participant link ({args.url}?study=CODE)"
        )
    sim = Simulation(
        base_url=base_url,
        study=study,
        participants=args.participants,
        policy=policy,
        concurrency=args.concurrency,
        seed=args.seed,
        time_scale=args.time_scale,
        admin_token=args.admin_token or os.environ.get("CORRIDOR_ADMIN_TOKEN"),
        max_seconds=args.max_seconds,
        arrival_seconds=args.arrival_seconds,
        processes=args.processes,
    )
    bar, update = progress_bar(args.participants, f"{policy.name} participants")
    try:
        records, tally = simulate(sim, update)
    except SimulationError as error:
        raise CommandError(str(error)) from None
    finally:
        bar.close()
    summary = tally.summary()
    print(summary_text(summary))
    for record in records:
        for error in record.errors[:3]:
            print(f"  participant {record.participant_id or record.index}: {error}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return 0 if summary["errors"] == 0 else 1
