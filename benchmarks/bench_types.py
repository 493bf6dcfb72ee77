"""Type inference where the truth is known: simulated Non-, Pos-, Neg-TE and random participants
play a real server over HTTP (bots/local.py), their exports (include_simulated) go through
analysis/types.py, and the inferred type is compared with the one that played.

Accuracy per block (one opponent, its first k rounds) and per participant (their three blocks,
the first k rounds of each), the confusion matrices at k = 10, 25, 50, 100, and the fewest
rounds per block with 90 % accuracy. Each truth's exports are kept under ``--work`` so a rerun
only analyses (resumable). Run at ``nice -n 19``:

    nice -n 19 python benchmarks/bench_types.py --participants 3 --rounds 100 --in-process 30
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd
from harness import results_dir, sized, smoke, write_json, write_markdown

from agents.rules import TURNS

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
TRUTHS = ("non_te", "pos_te", "neg_te", "random")
CHECKPOINTS = (10, 25, 50, 100)
CURVE = (1, 2, 3, 5, 10, 15, 20, 25, 35, 50, 75, 100)
#: In process, each type also with this share of keys pressed at random (a person's slips).
SLIPS = (0.0, 0.1, 0.3)
#: Rounds per block of the participants played in process (and of the held-out agents).
IN_PROCESS_ROUNDS = sized(100, 10)


class Players:
    """``with Players(folder, rounds) as players:`` one server (bots/local.py) for every policy
    played over HTTP, each policy a study of its own; started by the first that is played."""

    def __init__(self, folder: Path, rounds: int):
        from bots.sim_study import sim_protocol

        # a smoke run's turns last 1 s: a bot's deliberate timeout (1 % of turns) waits it out
        turn = sized(5.0, 1.0)
        self.folder, self.protocol = folder, sim_protocol(rounds, practice=2, turn_seconds=turn)
        self.server = None

    def __enter__(self) -> Players:
        return self

    def __exit__(self, *exc) -> None:
        if self.server is not None:
            self.server.__exit__(*exc)

    def play(self, truth: str, participants: int, folder: Path, seed: int) -> None:
        """``participants`` of policy ``truth`` in a new study; its exports written to
        ``folder`` (kept: a folder that holds them is not played again)."""
        from bots.driver import Simulation, policy_named, simulate
        from bots.local import LocalServer

        if (folder / "turns.csv").exists():
            return
        if self.server is None:
            self.server = LocalServer(self.folder / "server", self.protocol).__enter__()
            study = self.server.study
        else:
            study = self.server.new_study(self.protocol)
        server = self.server
        sim = Simulation(
            server.base_url, study, participants, policy_named(truth),
            concurrency=min(participants, 8), seed=seed, time_scale=0.0,
            admin_token=server.admin_token,
        )  # fmt: skip
        _, tally = simulate(sim, None)
        if tally.finished < participants:
            raise SystemExit(f"{truth}: {tally.finished} of {participants} finished")
        rounds_csv, turns_csv = server.export("rounds", study), server.export("turns", study)
        (folder / "rounds.csv").write_text(rounds_csv)
        (folder / "turns.csv").write_text(turns_csv)


def play_in_process(truth: str, participants: int, rounds: int, seed: int, slip: float = 0.0):
    """The same participants without the server: P1 of ``truth`` against one shipped opponent
    of each type per participant (seed drawn), as the exports write the moves; a ``slip``
    share of the keys is pressed at random."""
    from agents.opponent import shipped_artefacts
    from agents.p1_types import p1_policy
    from agents.rules import ACTIONS, OBJECTIVES, TURNS, next_column
    from analysis.types import block_log_likelihoods, blocks_from_frames

    rng = np.random.default_rng(seed)
    turns, meta = [], []
    for person in range(participants):
        for order, kind in enumerate(rng.permutation(["non_te", "pos_te", "neg_te"]), 1):
            choices = shipped_artefacts(str(kind))
            opponent = choices[int(rng.integers(len(choices)))]
            p2 = opponent.load()
            p1 = None if truth == "random" else p1_policy(truth, opponent.sha256)
            for index in range(1, rounds + 1):
                objective, theirs_objective = (OBJECTIVES[int(rng.integers(2))] for _ in "ab")
                mine, theirs = [int(rng.integers(5))], [int(rng.integers(5))]
                for t in range(TURNS):
                    a1 = (ACTIONS[int(rng.integers(3))] if p1 is None or rng.random() < slip
                          else p1.decide(objective, mine, theirs, rng).action)  # fmt: skip
                    a2 = p2.decide(theirs_objective, theirs, mine, rng).action
                    turns.append((f"{truth}-{person}", str(kind), order, index, t + 1, a1, a2,
                                  mine[-1], theirs[-1], 0))  # fmt: skip
                    mine.append(next_column(mine[-1], ACTIONS.index(a1)))
                    theirs.append(next_column(theirs[-1], ACTIONS.index(a2)))
                meta.append((f"{truth}-{person}", order, index, objective, theirs_objective,
                             opponent.sha256))  # fmt: skip
    from analysis.types import TURN_COLUMNS

    frame = pd.DataFrame(turns, columns=list(TURN_COLUMNS))
    rounds_frame = pd.DataFrame(meta, columns=["participant_id", "block_order", "round_index",
                                               "own_objective", "opponent_objective",
                                               "artefact_sha256"])  # fmt: skip
    blocks = blocks_from_frames(frame, rounds_frame)
    return [(b.participant_id, b.block_order, block_log_likelihoods(b)) for b in blocks]


def held_out(participants: int, rounds: int, seed: int, folder: Path) -> dict:
    """Agents of each type the hypotheses have never seen: P1 agents trained against each
    shipped opponent from another seed (100 + k), played in process, classified per block."""
    from agents.opponent import QTableOpponent, shipped_artefacts
    from agents.p1_types import TRAINED_TYPES, train_against
    from agents.qtable import save_artefact
    from agents.selfplay import TrainConfig

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    out = {}
    for agent_type in ("non_te", *TRAINED_TYPES):
        tables = []
        for opponent in shipped_artefacts():
            path = folder / f"{agent_type}_{opponent.sha256[:12]}_held_out.npz"
            if not path.exists():
                config = TrainConfig(episodes=sized(30_000, 300))
                q, _ = train_against(opponent, agent_type, config, seed=100 + opponent.seed)
                save_artefact(path, q, {"agent_type": agent_type, "history": 5, "role": "p1"})
            tables.append((opponent, QTableOpponent(path)))
        blocks = []
        for _ in range(participants):
            opponent, agent = tables[int(rng.integers(len(tables)))]
            blocks.append(_play_block(agent, opponent, rounds, rng))
        names = list(blocks[0][2].columns)
        closest, _ = classify(blocks, rounds, names)
        te_types = [n for n in names if n != "random"]
        among, _ = classify([(p, o, t[te_types]) for p, o, t in blocks], rounds, te_types)
        gain = np.mean([(t.sum() - t["random"].sum()) / (TURNS * rounds) for _, _, t in blocks],
                       axis=0)  # fmt: skip
        out[agent_type] = {
            "closest": {n: closest.count(n) for n in names},
            "closest_among_te_types": {n: among.count(n) for n in te_types},
            "log_likelihood_per_move_minus_random": dict(
                zip(names, gain.round(3).tolist(), strict=True)
            ),
        }
    return out


def _play_block(agent, opponent, rounds: int, rng):
    from agents.rules import ACTIONS, OBJECTIVES, TURNS, next_column
    from analysis.types import Block, RoundMoves, block_log_likelihoods

    p2 = opponent.load()
    block = Block("held-out", 1, opponent.agent_type, opponent.sha256)
    for index in range(1, rounds + 1):
        objective, theirs_objective = (OBJECTIVES[int(rng.integers(2))] for _ in "ab")
        mine, theirs, a1s, a2s = [int(rng.integers(5))], [int(rng.integers(5))], [], []
        for _t in range(TURNS):
            a1 = agent.decide(objective, mine, theirs, rng).action
            a2 = p2.decide(theirs_objective, theirs, mine, rng).action
            a1s.append(a1)
            a2s.append(a2)
            mine.append(next_column(mine[-1], ACTIONS.index(a1)))
            theirs.append(next_column(theirs[-1], ACTIONS.index(a2)))
        block.rounds.append(RoundMoves("held-out", 1, opponent.agent_type, index, mine[:TURNS],
                                       theirs[:TURNS], a1s, a2s, [False] * TURNS, objective,
                                       theirs_objective, opponent.sha256))  # fmt: skip
    return ("held-out", 1, block_log_likelihoods(block))


def per_round_tables(folder: Path):
    """Per block: the rounds' log-likelihoods under each type (rows in round order)."""
    from analysis.types import block_log_likelihoods, load_turns

    blocks = load_turns(folder / "turns.csv", folder / "rounds.csv")
    return [(b.participant_id, b.block_order, block_log_likelihoods(b)) for b in blocks]


def measured_te(folder: Path) -> dict:
    """Per participant TE both ways (all blocks): mean bias-corrected value, share p < 0.05."""
    from analysis.types import infer_types, load_turns

    people = infer_types(load_turns(folder / "turns.csv", folder / "rounds.csv"), draws=10)
    out = {}
    for direction in ("opponent_to_participant", "participant_to_opponent"):
        values = [p["te"][direction] for p in people["participants"]]
        out[direction] = {
            "te_plug_in": float(np.mean([v["te"] for v in values])),
            "te_corrected": float(np.mean([v["te_corrected"] for v in values])),
            "share_p_below_05": float(np.mean([v["p_value"] < 0.05 for v in values])),
        }
    return out


def classify(tables, k: int, names: list[str]):
    """Closest type per block and per participant from the first k rounds of each block."""
    from analysis.types import posterior

    per_block, per_person = [], {}
    for pid, _order, table in tables:
        total = table.to_numpy()[:k].sum(axis=0)
        per_block.append(names[int(posterior(total).argmax())])
        per_person[pid] = per_person.get(pid, 0) + total
    return per_block, [names[int(posterior(v).argmax())] for v in per_person.values()]


def evaluate(tables: dict, rounds: int) -> dict:
    """Accuracy curve, confusion matrices and rounds needed for 90 %, per block and person."""
    names = list(next(iter(tables.values()))[0][2].columns)
    curve, confusion = {}, {}
    for k in sorted({*CURVE, *CHECKPOINTS}):
        if k > rounds:
            continue
        hits = {"block": [], "participant": []}
        matrix = {"block": {}, "participant": {}}
        for truth in TRUTHS:
            blocks, people = classify(tables[truth], k, names)
            for scope, got in (("block", blocks), ("participant", people)):
                hits[scope] += [g == truth for g in got]
                matrix[scope][truth] = {n: got.count(n) for n in names}
        curve[str(k)] = {scope: float(np.mean(v)) for scope, v in hits.items()}
        if k in CHECKPOINTS:
            confusion[str(k)] = matrix
    needed = {
        scope: next((int(k) for k in curve if curve[k][scope] >= 0.9), None)
        for scope in ("block", "participant")
    }
    return {"accuracy": curve, "confusion": confusion, "rounds_for_90_percent": needed,
            "hypotheses": names}  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--participants", type=int, default=2,
                        help="per truth, over HTTP (default 2)")  # fmt: skip
    parser.add_argument("--rounds", type=int, default=50, help="rounds per block over HTTP")
    parser.add_argument("--in-process", type=int, default=30,
                        help="participants per truth played without the server, 100 rounds "
                        "per block (default 30; 0: none)")  # fmt: skip
    parser.add_argument("--others", default="human",
                        help="comma-separated further policies over HTTP, whose true type is "
                        "none of the four: what the inference calls them")  # fmt: skip
    parser.add_argument("--work", type=Path, default=RESULTS / "types_work")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    out = results_dir()
    if smoke():  # tests/test_benchmarks.py: that it runs, not what it finds
        args.participants, args.rounds, args.in_process, args.others = 1, 2, 1, ""
        args.work = out / "types_work"
    start = time.perf_counter()
    tables, play_seconds, local, te = {}, {}, {}, {}
    # one server for every policy played over HTTP, a study each
    with Players(args.work, args.rounds) as players:
        for k, truth in enumerate(TRUTHS):
            t0 = time.perf_counter()
            folder = args.work / f"{truth}-{args.participants}x{args.rounds}"
            folder.mkdir(parents=True, exist_ok=True)
            players.play(truth, args.participants, folder, args.seed + 1000 * k)
            play_seconds[truth] = round(time.perf_counter() - t0, 1)
            tables[truth] = per_round_tables(folder)
            te[truth] = measured_te(folder)
            print(f"{truth}: {len(tables[truth])} blocks over HTTP ({play_seconds[truth]} s)")
            for slip in SLIPS if args.in_process else ():
                local.setdefault(slip, {})[truth] = play_in_process(
                    truth, args.in_process, IN_PROCESS_ROUNDS, args.seed + 7 + k, slip
                )
        unseen = held_out(
            args.in_process or 30, IN_PROCESS_ROUNDS, args.seed + 5, args.work / "held_out"
        )
        print(f"held-out agents: {unseen}")
        others = {}
        for k, policy in enumerate(p for p in args.others.split(",") if p):
            folder = args.work / f"{policy}-{args.participants}x{args.rounds}"
            folder.mkdir(parents=True, exist_ok=True)
            players.play(policy, args.participants, folder, args.seed + 100 + k)
            names = list(next(iter(tables.values()))[0][2].columns)
            blocks, people = classify(per_round_tables(folder), args.rounds, names)
            others[policy] = {
                "block": {n: blocks.count(n) for n in names},
                "participant": {n: people.count(n) for n in names},
                "measured_te": measured_te(folder),
            }
            print(f"{policy}: closest per block {others[policy]['block']}")
    result = {
        "machine": {
            "cores": 2,
            "python": platform.python_version(),
            "load_average_end": os.getloadavg()[0],
        },
        "lapse": 0.05,
        "http": {
            "participants_per_truth": args.participants,
            "rounds_per_block": args.rounds,
            **evaluate(tables, args.rounds),
            "measured_te": te,
            "others": others,
            "play_seconds": play_seconds,
        },
        **{
            f"in_process_slip_{slip:g}": {
                "participants_per_truth": args.in_process,
                "rounds_per_block": IN_PROCESS_ROUNDS,
                "slip": slip,
                **evaluate(local[slip], IN_PROCESS_ROUNDS),
            }
            for slip in local
        },
        "held_out_agents": unseen,
        "wall_seconds": round(time.perf_counter() - start, 1),
    }
    write_json("types", result)
    write_markdown("types", markdown(result))
    print(markdown(result))
    return 0


def markdown(result: dict) -> str:
    lines = [
        "# Which type does a participant play like: validation where the truth is known",
        "",
        "Simulated participants of each type — Non-TE: the shipped P1 partner of each opponent; "
        "Pos-/Neg-TE: P1 agents trained against each opponent (agents/p1_types.py); random: "
        "uniform keys — play 3 blocks against the shipped opponents; `analysis/types.py` "
        "(lapse 0.05, uniform prior) infers the type from the first k rounds of each block. "
        "**Over HTTP**: a real server (SQLite, bots/local.py; a study for each type), the "
        "exports read with include_simulated. **In process**: the same policies and analysis "
        f"without the server (more participants, {IN_PROCESS_ROUNDS} rounds; each type also "
        "with 10 % and 30 % of its keys pressed at "
        "random, which the hypotheses do not know beyond their 5 % lapse). "
        "`benchmarks/bench_types.py` at nice 19, "
        f"{result['wall_seconds']:.0f} s on 2 shared cores (load average at the end "
        f"{result['machine']['load_average_end']:.0f}).",
        "",
    ]
    parts = [("Over HTTP", "http")] + [
        (f"In process, {100 * result[key]['slip']:.0f} % of keys at random", key)
        for key in result
        if key.startswith("in_process")
    ]
    for label, key in parts:
        part = result[key]
        names = part["hypotheses"]
        n, rounds = part["participants_per_truth"], part["rounds_per_block"]
        need = part["rounds_for_90_percent"]
        lines += [
            f"## {label}: {n} participants per type, {rounds} rounds per block",
            "",
            "| k rounds per block | accuracy per block (one opponent) | per participant "
            "(3 blocks x k) |",
            "|---:|---:|---:|",
        ]
        for k, v in part["accuracy"].items():
            lines.append(f"| {k} | {100 * v['block']:.1f} % | {100 * v['participant']:.1f} % |")
        lines += [
            "",
            f"Fewest rounds per block (of those tried) for 90 % accuracy: per block "
            f"{need['block']}, per participant {need['participant']}.",
            "",
        ]
        if "measured_te" in part:
            lines += [
                "Transfer entropy measured from the moves (per participant, all blocks; bits; "
                "plug-in, bias-corrected by the permutation null, share with p < 0.05):",
                "",
                "| played | TE opponent → participant | corrected | p < 0.05 | "
                "TE participant → opponent | corrected | p < 0.05 |",
                "|---|---:|---:|---:|---:|---:|---:|",
            ]
            for truth, row in part["measured_te"].items():
                cells = [
                    f"{row[d]['te_plug_in']:.3f} | {row[d]['te_corrected']:.3f} | "
                    f"{100 * row[d]['share_p_below_05']:.0f} %"
                    for d in ("opponent_to_participant", "participant_to_opponent")
                ]
                lines.append(f"| {truth} | " + " | ".join(cells) + " |")
            lines.append("")
        for policy, row in part.get("others", {}).items():
            lines += [
                f"`{policy}` participants (over HTTP; none of the four types — "
                f"agents/participants.py), the closest type from all {rounds} rounds: per block "
                + ", ".join(f"{n} {c}" for n, c in row["block"].items())
                + "; per participant "
                + ", ".join(f"{n} {c}" for n, c in row["participant"].items())
                + ".",
                "",
            ]
        for k, matrix in part["confusion"].items():
            scope = "block"
            lines += [f"Confusion per block at {k} rounds (rows: played, columns: inferred):",
                      "", "| played \\ inferred | " + " | ".join(names) + " |",
                      "|---|" + "---:|" * len(names)]  # fmt: skip
            for truth, row in matrix[scope].items():
                lines.append(f"| {truth} | " + " | ".join(str(row[n]) for n in names) + " |")
            lines.append("")
    unseen = result.get("held_out_agents")
    if unseen:
        names = list(next(iter(unseen.values()))["closest"])
        lines += [
            "## Agents the hypotheses have not seen",
            "",
            "P1 agents of each type trained against each shipped opponent from another seed, "
            f"{IN_PROCESS_ROUNDS} rounds per block, in process: the closest type (all four "
            "hypotheses; among the "
            "three TE types only) and the mean log-likelihood per move minus random keys'.",
            "",
            "| played | closest: "
            + " / ".join(names)
            + " | among TE types: "
            + " / ".join(n for n in names if n != "random")
            + " | per move vs random: "
            + " / ".join(names)
            + " |",
            "|---|---|---|---|",
        ]
        for truth, row in unseen.items():
            lines.append(
                f"| {truth} | "
                + " / ".join(str(v) for v in row["closest"].values())
                + " | "
                + " / ".join(str(v) for v in row["closest_among_te_types"].values())
                + " | "
                + " / ".join(
                    f"{v:.2f}" for v in row["log_likelihood_per_move_minus_random"].values()
                )
                + " |"
            )
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
