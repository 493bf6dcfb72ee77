"""`tab:cc_baseline`: trained agents, frozen, in the P1 seat against the social-force baselines.

The agent under test is the P2 agent of Non-TE (P1) vs. {Non-TE, Pos-TE, Neg-TE} (P2) — the same
agents the study serves as opponents. States are written from each player's own point of view,
so a table trained in the P2 seat plays unchanged in the P1 seat.

Beside the table as printed, two other readings: the paper's Non-TE block with its SRCP and
SRCL columns interchanged (its numbers are ours transposed), and baselines whose predicted
columns go through the walls (their equations read literally). Above it, the floor argument:
the SRCL any P1 keeps from the rounds where both want to pass, which the paper's Non-TE block
falls below.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.experiments.common import (
    NAMES,
    SRCL,
    SRCP,
    Result,
    Stopwatch,
    Table,
    pair_id,
    pair_row,
    seats_of,
    selfplay,
)
from agents.experiments.paper import paper_values
from agents.metrics import success
from agents.qtable import layout
from agents.rules import MEET, PASS
from agents.selfplay import AgentSpec, Logs, TrainConfig, evaluate

LABEL = "tab:cc_baseline"
AGENTS = ("non_te", "pos_te", "neg_te")
BASELINES = ("pure_sf", "ipk_sf", "pk_sf")
TRANSPOSED = "the paper's Non-TE block transposed"
THROUGH_WALLS = "baselines predicting through the walls"


def passing_floor(logs: Logs) -> float:
    """The SRCL (%) P1 keeps even if it fails every round where both want to meet: its
    successes in the rounds where both want to pass, over all collaboration rounds."""
    won = success(logs)[:, 0]
    p1, p2 = logs.objective[:, 0], logs.objective[:, 1]
    both_pass = (p1 == PASS) & (p2 == PASS)
    return 100 * float(won[both_pass].sum() / (p1 == p2).sum())


def success_when(logs: Logs, p1_objective: int, p2_objective: int) -> float:
    """P1's success rate (%) in the rounds with these objectives."""
    where = (logs.objective[:, 0] == p1_objective) & (logs.objective[:, 1] == p2_objective)
    return 100 * float(success(logs)[where, 0].mean())


def catch_needed(srcp: float) -> float:
    """The rate (%) at which P1 must catch a fleeing opponent for an SRCP (%), were it to escape
    every time: objectives are drawn uniformly, so each kind of competition round is half."""
    return 2 * srcp - 100


def transposed(paper: dict, agent: str = "non_te") -> dict:
    """The paper's rows with one agent's SRCP P1 and SRCL (and their stds) interchanged."""
    out = {}
    for pair, row in paper.items():
        row = dict(row)
        if pair.startswith(f"{agent}-"):
            row["srcp_p1"], row["srcl"] = row["srcl"], row["srcp_p1"]
            row["srcp_p1_std"], row["srcl_std"] = row["srcl_std"], row["srcp_p1_std"]
            row["srcp_p2"], row["srcp_p2_std"] = 100 - row["srcp_p1"], row["srcp_p1_std"]
        out[pair] = row
    return out


def floor_rows(tests: dict[str, tuple[str, str]], logs: dict[str, Sequence[Logs]]) -> dict:
    """Per test pair (mean over seeds): how often P1 passes a passing baseline, the SRCL floor
    that gives, and how often P1 catches a fleeing baseline."""
    return {
        pair: {
            "agents": tests[pair],
            "passes": float(np.mean([success_when(g, PASS, PASS) for g in logs[pair]])),
            "floor": float(np.mean([passing_floor(g) for g in logs[pair]])),
            "catches": float(np.mean([success_when(g, MEET, PASS) for g in logs[pair]])),
        }
        for pair in tests
    }


def _floor_note(floors: dict, paper: dict) -> str:
    """The passing-floor table and what it says of the paper's Non-TE block."""
    lines = [
        "**The floor under SRCL.** Half the collaboration rounds are ones where both want to "
        "pass, and a P1 that pursues its objective passes a passing baseline most of the "
        "time, so SRCL cannot fall below that share even if P1 never meets anyone (*floor*). "
        "In competition, half the rounds need P1 to catch a fleeing baseline: were P1 to "
        "escape every time, an SRCP needs the catch rate in the last column.",
        "",
        "| P1 agent | vs. | P1 passes a passing baseline (%) | SRCL floor (%) | paper's SRCL "
        "| P1 catches a fleeing baseline (%) | needed for the paper's SRCP |",
        "|---|---|---|---|---|---|---|",
    ]
    for pair, f in floors.items():
        ref = paper.get(pair)
        theirs = ["–", "–"] if ref is None else [f"{ref['srcl']:.2f}", "none"]
        if ref is not None and catch_needed(ref["srcp_p1"]) > 0:
            theirs[1] = f"{catch_needed(ref['srcp_p1']):.1f}"
        agent, baseline = (NAMES[t] for t in f["agents"])
        lines.append(f"| {agent} | {baseline} | {f['passes']:.1f} | {f['floor']:.1f} | "
                     f"{theirs[0]} | {f['catches']:.1f} | {theirs[1]} |")  # fmt: skip

    def listed(agent: str, key: str) -> str:
        return " / ".join(f"{floors[f'{agent}-{b}'][key]:.1f}" for b in BASELINES)

    printed = " / ".join(f"{paper[f'non_te-{b}']['srcl']:.2f}" for b in BASELINES)
    pure = paper["non_te-pure_sf"]["srcp_p1"]
    lines += [
        "",
        f"So the paper's Non-TE block cannot come from the method as described: its SRCL "
        f"({printed} against Pure-SF / IPK-SF / PK-SF) lies below the floor of our Non-TE P1 "
        f"({listed('non_te', 'floor')}) and near that of a P1 moving at random "
        f"({listed('random', 'floor')}); it needs P1 to fail nearly every round where both "
        f"want to meet. Its SRCP {pure:.2f} against Pure-SF needs P1 to catch the fleeing "
        f"baseline at least {catch_needed(pure):.1f} % of the time; our Non-TE P1 does "
        f"{floors['non_te-pure_sf']['catches']:.1f} %, a random P1 "
        f"{floors['random-pure_sf']['catches']:.1f} %.",
    ]
    return "\n".join(lines)


def rms_z(table: Table) -> float:
    """Root mean square of Δ / the paper's std over a table's independent cells."""
    return float(np.sqrt(np.mean([(c["delta"] / c["paper_std"]) ** 2
                                  for c in table.comparisons()])))  # fmt: skip


def _spread(tables: Sequence[Table]) -> str:
    readings = [f"{rms_z(t):.2f} ({t.variant or 'as printed'})" for t in tables]
    cells = len(tables[0].comparisons())
    return f"Root mean square of Δ / the paper's std over the {cells} cells: {', '.join(readings)}."


def _open_cells(main: Table, variants: Sequence[Table]) -> str:
    """The cells outside the Non-TE block that miss as printed, and any reading that helps."""
    labels = {row.pair: row.label for row in main.rows}
    headers = {key: m.header.split(" ")[0] for m in main.metrics for key, _ in m.cells()}
    others = [{(c["pair"], c["metric"]): c for c in v.comparisons()} for v in variants]
    cells = []
    for c in main.comparisons():
        if c["within"] or c["pair"].startswith("non_te-"):
            continue
        text = (f"{labels[c['pair']]} {headers[c['metric']]} ({c['ours']:.1f} vs. the "
                f"paper's {c['paper']:.1f} ± {c['paper_std']:.1f}")  # fmt: skip
        for variant, cells_of in zip(variants, others, strict=True):
            if cells_of[(c["pair"], c["metric"])]["within"]:
                text += f"; within reach with {variant.variant}: "
                text += f"{cells_of[(c['pair'], c['metric'])]['ours']:.1f}"
        cells.append(text + ")")
    return f"**Open:** outside the Non-TE block, {len(cells)} cells miss as printed: " + (
        "; ".join(cells) + "."
    )


def run(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    """Train the three Non-TE-partnered pairs, then test each P2 agent against each baseline;
    a random P1 too, for the floor."""
    trained_in = [seats_of("non_te", agent) for agent in AGENTS]
    empty = np.zeros((2, layout(config.history).q_size))  # a random seat reads no table
    with Stopwatch() as clock:
        runs = selfplay(trained_in, seeds, config, "baselines: training")
        tests = {
            (AgentSpec(a, learns=False), AgentSpec(b)): [
                np.stack([r.q[1], empty[1]]) for r in agent_runs
            ]
            for a, agent_runs in zip(AGENTS, runs, strict=True)
            for b in BASELINES
        }
        tests |= {seats_of("random", b): [empty] * seeds for b in BASELINES}  # fmt: skip
        seats = [test for test in tests for _ in range(seeds)]
        tables = np.stack([table for test in tests.values() for table in test])

        def play(sf_walls: bool) -> dict[str, list[Logs]]:
            logs = evaluate(seats, tables, list(range(seeds)) * len(tests), config.eval_episodes,
                            config.history, config.te_marginal, sf_walls)  # fmt: skip
            return {pair_id(t): logs[k * seeds : (k + 1) * seeds] for k, t in enumerate(tests)}

        walls, through_walls = play(True), play(False)
    paper = paper_values(LABEL)["rows"]
    agents = [test for test in tests if test[0].has_q_table]

    def table(logs: dict[str, list[Logs]], variant: str | None = None, ref: dict | None = None):
        rows = [pair_row(test, logs[pair_id(test)]) for test in agents]
        return Table(LABEL, "SRCP and SRCL (%) against baselines", (SRCP, SRCL), rows, variant, ref)

    main = table(walls)
    variants = [table(walls, TRANSPOSED, transposed(paper)), table(through_walls, THROUGH_WALLS)]
    floors = floor_rows({pair_id(t): (t[0].agent_type, t[1].agent_type) for t in tests}, walls)
    return Result(
        "baselines",
        "Trained agents against social-force baselines",
        seeds,
        config,
        clock.seconds,
        tables=[main, *variants],
        notes=[
            "P1 is the trained P2 agent of Non-TE vs. X (X = Non-TE, Pos-TE, Neg-TE), frozen, "
            f"ε = 0; {config.eval_episodes} test episodes per seed and baseline. Random P1 "
            "rows: a P1 that moves at random, for the floor below.",
            _floor_note(floors, paper),
            f"Three tables follow: as printed; with {TRANSPOSED} (its SRCP and SRCL columns "
            f"interchanged: the paper's numbers there are ours transposed); and with "
            f"{THROUGH_WALLS} (x_self(t+1) and x_op(t+1) as x + move, as eqs. pureSF and IPKSF "
            "read; a move into a wall is still clamped when played). Only the first counts "
            "in the index. " + _spread([main, *variants]) + " " + _open_cells(main, variants),
        ],
        data={"floors": floors},
    )
