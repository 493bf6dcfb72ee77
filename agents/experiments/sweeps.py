"""`fig:combined_sweeps` (Appendix B): Non-TE (P1) vs. Pos-TE (P2), sweeping φ or history n.

The figure's values are not printed in the paper, only its trends; we check those trends (the
sign of a least-squares slope through the per-seed points) and anchor the default point
(φ = 10, n = 5) on Table I's numbers.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.stats import linregress

from agents.experiments.common import (
    Claim,
    PairRow,
    Result,
    Stopwatch,
    figure,
    selfplay,
    selfplay_rows,
)
from agents.experiments.paper import paper_values
from agents.rules import TURNS
from agents.selfplay import AgentSpec, TrainConfig

PHIS = tuple(range(2, 21, 2))
HISTORIES = (1, 2, 3, 4, 5)
#: Histories that make different agents, the only ones a trend is fitted on: a path holds at
#: most TURNS columns when the last move is chosen, so n = TURNS − 1 already sees it whole and
#: n = 5 repeats n = 4 (same table layout, same seeds, same rows).
DISTINCT_HISTORIES = tuple(n for n in HISTORIES if n <= TURNS - 1)
SERIES = (("srcp_p1", "SRCP P1 (Non-TE)"), ("srcp_p2", "SRCP P2 (Pos-TE)"), ("srcl", "SRCL"))
LABEL = "fig:combined_sweeps"


def _seats(phi: float) -> tuple[AgentSpec, AgentSpec]:
    return AgentSpec("non_te"), AgentSpec("pos_te", phi=None if phi == 10 else float(phi))


def run_phi(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    """Pos-TE's φ from 2 to 20 in steps of 2, all values in one training batch."""
    pairs = [_seats(phi) for phi in PHIS]
    with Stopwatch() as clock:
        rows = selfplay_rows(pairs, selfplay(pairs, seeds, config, "φ sweep"))
    claims = paper_values(LABEL)["claims"]
    checked = [
        _trend(claims["phi_srcl_up"], PHIS, rows, "SRCL", lambda m: m["srcl"], +1),
        _trend(claims["phi_altruism_up"], PHIS, rows, "SRCP of Pos-TE",
               lambda m: m["srcp_p2"], -1),
    ]  # fmt: skip
    title = "Sweep of the TE scale φ of the Pos-TE agent (P2)"
    return _result("sweep-phi", title, "φ (Pos-TE, P2)", PHIS, rows, seeds, config,
                   clock.seconds, 10, checked)  # fmt: skip


def run_history(seeds: int = 6, config: TrainConfig = TrainConfig()) -> Result:
    """Both agents' history n from 1 to 5; one batch per n (the table layout depends on n)."""
    pair = (AgentSpec("non_te"), AgentSpec("pos_te"))
    with Stopwatch() as clock:
        runs = [selfplay([pair], seeds, replace(config, history=n), f"n = {n}") for n in HISTORIES]
        rows = [selfplay_rows([pair], r)[0] for r in runs]
    claims = paper_values(LABEL)["claims"]
    xs, distinct = DISTINCT_HISTORIES, rows[: len(DISTINCT_HISTORIES)]
    checked = [
        _trend(claims["history_srcl_down"], xs, distinct, "SRCL", lambda m: m["srcl"], -1),
        _trend(claims["history_altruism_up"], xs, distinct, "SRCP P1 − SRCP P2",
               lambda m: m["srcp_p1"] - m["srcp_p2"], +1),
    ]  # fmt: skip
    title = "Sweep of the history length n (both agents)"
    result = _result("sweep-history", title, "history length n", HISTORIES, rows, seeds, config,
                     clock.seconds, 5, checked)  # fmt: skip
    result.notes.append(
        "The state holds the last n + 1 columns of each path (SPEC §2) and a path has t + 1 ≤ 5 "
        "columns at turn t, so n = 4 already sees whole paths: n = 4 and n = 5 are the same "
        "agent (same table layout, same seeds), and their rows are identical. The trends are "
        "therefore fitted on n = 1..4 only, so that agent is not counted twice."
    )
    return result


def _trend(claim: str, xs, rows: list[PairRow], what: str, value, sign: int) -> Claim:
    """Does ``value`` move with x in direction ``sign``? A slope through every seed's point.

    It holds when the least-squares slope has that sign and differs from 0 at p < 0.05.
    """
    x = np.repeat(np.asarray(xs, float), [len(r.per_seed) for r in rows])
    y = np.array([value(m) for r in rows for m in r.per_seed])
    if np.ptp(y) == 0:
        return Claim(claim, False, f"{what}: flat, no change at all")
    fit = linregress(x, y)
    holds = bool(np.sign(fit.slope) == sign and fit.pvalue < 0.05)
    return Claim(
        claim,
        holds,
        f"{what}: slope {fit.slope:+.2f} points per step (p = {fit.pvalue:.2g}, {len(y)} runs)",
    )


def _result(name, title, axis, xs, rows, seeds, config, wall, default, claims) -> Result:
    anchor = paper_values("tab:cc")["rows"]["non_te-pos_te"]
    points = [
        {"x": x, "mean": {k: r.mean[k] for k, _ in SERIES}, "std": {k: r.std[k] for k, _ in SERIES}}
        for x, r in zip(xs, rows, strict=True)
    ]
    header = f"| {axis} | " + " | ".join(f"{label} (%)" for _, label in SERIES) + " |"
    lines = [header, "|" + "---|" * (len(SERIES) + 1)]
    for p in points:
        cells = [f"{p['mean'][k]:.2f} ± {p['std'][k]:.2f}" for k, _ in SERIES]
        lines.append(f"| {p['x']} | " + " | ".join(cells) + " |")
    paper_at_default = ", ".join(f"{label} {anchor[k]:.2f}" for k, label in SERIES)
    note = (
        "\n".join(lines)
        + f"\n\nThe paper's Table I at the default ({axis} = {default}): {paper_at_default} "
        "(the hollow markers on the plot)."
    )

    def draw(path):
        plt = figure()
        fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
        for (key, label), colour in zip(
            SERIES, ("tab:blue", "tab:purple", "tab:green"), strict=True
        ):
            ax.errorbar(
                xs,
                [p["mean"][key] for p in points],
                yerr=[p["std"][key] for p in points],
                marker="o",
                capsize=3,
                label=label,
                color=colour,
            )
            ax.plot(
                [default],
                [anchor[key]],
                marker="D",
                markersize=9,
                markerfacecolor="none",
                color=colour,
                linestyle="none",
            )
        ax.plot(
            [],
            [],
            marker="D",
            markerfacecolor="none",
            color="grey",
            linestyle="none",
            label="paper, Table I",
        )
        ax.axhline(50, color="grey", linewidth=0.6, linestyle=":")
        ax.set_xticks(list(xs))
        ax.set_xlabel(axis)
        ax.set_ylabel("success rate (%)")
        ax.set_title(f"Non-TE (P1) vs. Pos-TE (P2): {title.split(' of ')[1]}", fontsize=10)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)

    return Result(
        name,
        title,
        seeds,
        config,
        wall,
        claims=claims,
        notes=[note],
        data={"axis": axis, "points": points},
        plots={f"{name}.png": draw},
    )
