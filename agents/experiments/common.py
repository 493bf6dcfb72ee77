"""What every reproduced experiment shares: training pairs once, tables beside the paper, output.

Experiments ask ``selfplay`` for the pairs they need; runs already trained in this process with
the same seats, seed and config are reused (``corridor reproduce all`` trains Table I's pairs once
for Table I, the additional metrics, the baselines, the heat map and the learning curves).
A ``Table`` renders our mean ± std across seeds beside the paper's numbers with the gap and a
verdict; a ``Result`` bundles tables, checked claims of the paper's text and plots, and writes
them as JSON, Markdown and PNG.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from agents.experiments.paper import paper_values
from agents.metrics import mean_std, pair_metrics
from agents.qtable import layout
from agents.selfplay import AgentSpec, Logs, Run, TrainConfig, evaluate
from agents.te import LOG2_3
from agents.training import json_safe, train_with_progress

#: How the paper names each agent type.
NAMES = {
    "non_te": "Non-TE",
    "pos_te": "Pos-TE",
    "neg_te": "Neg-TE",
    "mixed_te": "Mixed-TE",
    "pos_h": "Pos-H",
    "neg_h": "Neg-H",
    "random": "Random",
    "pure_sf": "Pure-SF",
    "ipk_sf": "IPK-SF",
    "pk_sf": "PK-SF",
}

#: The six self-play pairs of Table I (P1 type, P2 type), in the paper's order.
SELFPLAY_PAIRS = (
    ("non_te", "non_te"),
    ("non_te", "pos_te"),
    ("non_te", "neg_te"),
    ("pos_te", "pos_te"),
    ("pos_te", "neg_te"),
    ("neg_te", "neg_te"),
)
RANDOM_PAIR = ("random", "random")
CHANCE_ROW = "-".join(RANDOM_PAIR)  # played, shown beside the paper's, but chance: not judged
#: How a page states the TE marginal it was trained and measured with (TrainConfig.te_marginal).
MARGINAL_WORDS = {
    "reachable": "the policy averaged over reachable opponent histories (SPEC §2)",
    "all": "Q summed over the reachable opponent histories and divided by every possible one, "
    "5^(n+1) (`--te-marginal all`: the paper's margin_Q as written)",
    "flat": "uniform (`--te-marginal flat`: TE = log2 3 − H(P+))",
}

Seats = tuple[AgentSpec, AgentSpec]
_trained: dict[tuple[Seats, int, TrainConfig], Run] = {}


def pair_id(seats: Seats) -> str:
    return f"{seats[0].agent_type}-{seats[1].agent_type}"


def seats_of(p1: str, p2: str) -> Seats:
    return AgentSpec(p1), AgentSpec(p2)


def selfplay(
    pairs: Sequence[Seats], seeds: int, config: TrainConfig, description: str
) -> list[list[Run]]:
    """Runs of seeds 0..seeds-1 for every pair (one list per pair); trains only what is missing.

    All missing runs go to the kernel in one batch, so a table's pairs train side by side.
    """
    wanted = [(seats, seed, config) for seats in pairs for seed in range(seeds)]
    missing = list(dict.fromkeys(key for key in wanted if key not in _trained))
    if missing:
        runs = train_with_progress(
            [key[0] for key in missing],
            [key[1] for key in missing],
            config,
            f"{description} ({len(missing)} runs)",
        )
        _trained.update(zip(missing, runs, strict=True))
    return [[_trained[(seats, seed, config)] for seed in range(seeds)] for seats in pairs]


def forget_trained() -> None:
    """Drop cached runs (they hold every Q-table) once nothing else will ask for them."""
    _trained.clear()


def learners(seats: Seats) -> tuple[bool, bool]:
    """Which seats have a Q-table (TE and entropies mean nothing for the others)."""
    return seats[0].has_q_table, seats[1].has_q_table


def in_paper_units(metrics: dict[str, float]) -> dict[str, float]:
    """Rates in % as the paper prints them; TE, entropies (bits) and CPS as they are.

    Adds ``te_flat_p*`` = log2 3 − H(P+): the TE one would read with a uniform P− (TE_FLAT).
    """
    out = {k: 100 * v if k.startswith("sr") else v for k, v in metrics.items()}
    for seat in ("p1", "p2"):
        out[f"te_flat_{seat}"] = LOG2_3 - out[f"h_plus_{seat}"]
    return out


@dataclass
class PairRow:
    """One pair of a table: per-seed metrics (paper units), their mean and std across seeds."""

    pair: str
    label: str
    agents: tuple[str, str]
    per_seed: list[dict[str, float]]
    training: list[dict[str, float]] = field(default_factory=list)

    @property
    def mean(self) -> dict[str, float]:
        return mean_std(self.per_seed)[0]

    @property
    def std(self) -> dict[str, float]:
        return mean_std(self.per_seed)[1]

    def to_json(self) -> dict:
        out = {
            "pair": self.pair,
            "label": self.label,
            "agents": list(self.agents),
            "mean": self.mean,
            "std": self.std,
            "per_seed": self.per_seed,
        }
        if self.training:
            out["training_mean"] = mean_std(self.training)[0]
        return json_safe(out)


def pair_row(
    seats: Seats, logs: Sequence[Logs], training: Sequence[Logs] = (), names: dict | None = None
) -> PairRow:
    """Metrics of one pair from each seed's evaluation (and optionally training) logs."""
    names = NAMES | (names or {})
    agents = (names[seats[0].agent_type], names[seats[1].agent_type])
    who = learners(seats)
    return PairRow(
        pair=pair_id(seats),
        label=f"{agents[0]} vs. {agents[1]}",
        agents=agents,
        per_seed=[in_paper_units(pair_metrics(log, who)) for log in logs],
        training=[in_paper_units(pair_metrics(log, who)) for log in training],
    )


def selfplay_rows(
    pairs: Sequence[Seats], runs: Sequence[Sequence[Run]], names: dict | None = None
) -> list[PairRow]:
    return [
        pair_row(seats, [r.evaluation for r in rs], [r.training for r in rs], names)
        for seats, rs in zip(pairs, runs, strict=True)
    ]


def random_row(seeds: int, config: TrainConfig) -> PairRow:
    """Random vs. Random, played (not assumed): the chance level every table starts from."""
    seats = seats_of(*RANDOM_PAIR)
    tables = np.zeros((seeds, 2, layout(config.history).q_size))  # never read by random seats
    logs = evaluate(
        [seats] * seeds, tables, list(range(seeds)), config.eval_episodes, config.history
    )
    return pair_row(seats, logs)


@dataclass(frozen=True)
class Metric:
    """A column of a table: a metric per seat (``srcp`` -> srcp_p1, srcp_p2) or of the pair."""

    key: str
    header: str
    per_seat: bool
    tolerance: float  # allowed |ours − paper| where the paper gives no std
    digits: int = 2
    paper_key: str | None = None  # the paper's column this one is compared with (default: key)
    mirrored: bool = False  # P2's cell is 100 − P1's (SRCP): shown, not judged again

    def cells(self) -> tuple[tuple[str, str], ...]:
        """(our key, the paper's key) of each cell of a row: one per seat, or one."""
        theirs = self.paper_key or self.key
        if self.per_seat:
            return tuple((f"{self.key}_{s}", f"{theirs}_{s}") for s in ("p1", "p2"))
        return ((self.key, theirs),)

    def judged(self, pair: str, seat: int) -> bool:
        """Is this cell evidence of its own? Not P2's mirror of P1, nor the chance row."""
        return pair != CHANCE_ROW and not (self.mirrored and seat == 1)


SRCP = Metric("srcp", "SRCP (%)", True, 5.0, mirrored=True)
SRCL = Metric("srcl", "SRCL (%)", False, 5.0)
SRP = Metric("srp", "SRP (%)", True, 5.0)
SRM = Metric("srm", "SRM (%)", True, 5.0)
TE = Metric("te", "TE (bits)", True, 0.2)
H_PLUS = Metric("h_plus", "H(P+) (bits)", True, 0.2)
#: TE as it would read were H(P−) pinned at its maximum log2 3, as the paper reports it was
#: (Appendix E); compared with the paper's TE column.
TE_FLAT = Metric("te_flat", "log2 3 − H(P+) (bits)", True, 0.2, paper_key="te")
TE_NOTE = (
    "TE (bits) is the mean over an episode's five turns of TE at the state the agent acts in, "
    "with P− read as stated above (`--te-marginal`; SPEC §2's default is the policy averaged "
    "over every reachable opponent history). The paper reports H(P−) at its maximum "
    "log2 3 = 1.585 for every agent (Appendix E); the column log2 3 − H(P+) is the TE that "
    "would give, beside the paper's TE. With `--te-marginal all` "
    "(margin_Q's m = every possible history) H(P−) is log2 3 to 1e-4 bits, and with "
    "`--te-marginal flat` exactly: the two TE columns then coincide."
)
CPS = Metric("cps", "CPS", False, 0.03)


@dataclass
class Table:
    """Our numbers for a paper table (LaTeX ``label``), row by row beside the paper's.

    A ``variant`` is another reading of the table, of ours or of the paper's (``paper``: its
    rows as this variant reads them), shown beside the main one and counted apart from it.
    """

    label: str
    title: str
    metrics: tuple[Metric, ...]
    rows: list[PairRow]
    variant: str | None = None
    paper: dict | None = None

    @property
    def paper_rows(self) -> dict:
        return paper_values(self.label)["rows"] if self.paper is None else self.paper

    def comparisons(self) -> list[dict]:
        """Every cell the paper prints: ours, theirs, the gap, and whether it is within reach.

        Within reach: |ours − paper| ≤ the paper's std across seeds, or the metric's tolerance
        where the paper prints none (CPS). Only independent cells: not SRCP P2 (100 − P1) and
        not the random row (chance).
        """
        paper = self.paper_rows
        cells = []
        for row in self.rows:
            ref = paper.get(row.pair, {})
            for metric in self.metrics:
                for seat, (key, theirs) in enumerate(metric.cells()):
                    if not metric.judged(row.pair, seat):
                        continue
                    if theirs not in ref or np.isnan(row.mean.get(key, np.nan)):
                        continue
                    delta = row.mean[key] - ref[theirs]
                    reach = ref.get(theirs + "_std", metric.tolerance)
                    cells.append(
                        {
                            "pair": row.pair,
                            "metric": key,
                            "paper_metric": theirs,
                            "ours": row.mean[key],
                            "ours_std": row.std[key],
                            "paper": ref[theirs],
                            "paper_std": ref.get(theirs + "_std"),
                            "delta": delta,
                            "within": bool(abs(delta) <= reach),
                        }
                    )
        return cells

    def to_json(self) -> dict:
        return {
            "label": self.label,
            "title": self.title,
            "variant": self.variant,
            "rows": [row.to_json() for row in self.rows],
            "comparisons": self.comparisons(),
        }

    def to_markdown(self) -> str:
        paper = self.paper_rows
        header = ["Experiment", "Agent"]
        for metric in self.metrics:
            header += [f"{metric.header} ours", "paper", "Δ"]
        lines = [
            f"### `{self.label}`: {self.title}" + (f" ({self.variant})" if self.variant else ""),
            "",
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
        ]
        for row in self.rows:
            ref = paper.get(row.pair, {})
            for seat in (0, 1):
                cells = [row.label if seat == 0 else "", f"P{seat + 1} ({row.agents[seat]})"]
                for metric in self.metrics:
                    if not metric.per_seat and seat == 1:
                        cells += ["", "", ""]
                        continue
                    judged = metric.judged(row.pair, seat)
                    cells += _cells(metric, row, ref, *metric.cells()[seat], judged)
                lines.append("| " + " | ".join(cells) + " |")
        cells = self.comparisons()
        within = sum(c["within"] for c in cells)
        lines += [
            "",
            f"{within} of {len(cells)} independent cells within reach of the paper (✓: |Δ| ≤ the "
            "paper's std across seeds, or ±5 points / ±0.03 CPS / ±0.2 bits where it prints none; "
            "SRCP P2 = 100 − SRCP P1 and the random row, chance, are shown without a verdict).",
        ]
        for metric in self.metrics:  # the largest gap per column, with the paper's std there
            keys = {key for key, _ in metric.cells()}
            mine = [c for c in cells if c["metric"] in keys]
            if mine:
                worst = max(mine, key=lambda c: abs(c["delta"]))
                spread = worst["paper_std"]
                spread = "none printed" if spread is None else f"{spread:.{metric.digits}f}"
                lines.append(
                    f"- {metric.header}: largest |Δ| {abs(worst['delta']):.{metric.digits}f} "
                    f"({worst['pair']}, {worst['metric']}; the paper's std there: {spread})"
                )
        return "\n".join([*lines, ""])


def _cells(
    metric: Metric, row: PairRow, ref: dict, key: str, paper_key: str, judged: bool
) -> list[str]:
    d = metric.digits
    mean, std = row.mean.get(key, np.nan), row.std.get(key, np.nan)
    ours = "–" if np.isnan(mean) else f"{mean:.{d}f} ± {std:.{d}f}"
    if paper_key not in ref or np.isnan(mean):
        return [ours, "–", "–"]
    spread = ref.get(paper_key + "_std")
    theirs = f"{ref[paper_key]:.{d}f}" + ("" if spread is None else f" ± {spread:.{d}f}")
    delta = mean - ref[paper_key]
    reach = metric.tolerance if spread is None else spread
    verdict = (" ✓" if abs(delta) <= reach else " ✗") if judged else ""
    return [ours, theirs, f"{delta:+.{d}f}{verdict}"]


@dataclass
class Claim:
    """A statement of the paper's text (where it prints no numbers) checked on our runs."""

    claim: str
    holds: bool | None  # None: the runs cannot test it (too few points), not evidence against
    evidence: str

    def to_json(self) -> dict:
        return asdict(self)


def claims_markdown(claims: Sequence[Claim]) -> str:
    lines = ["| The paper says | Ours | Agrees |", "|---|---|---|"]
    verdict = {True: "yes", False: "no", None: "not tested"}
    lines += [f"| {c.claim} | {c.evidence} | {verdict[c.holds]} |" for c in claims]
    return "\n".join(lines) + "\n"


@dataclass
class Result:
    """One experiment's output: tables, checked claims, extra data and plots."""

    name: str
    title: str
    seeds: int
    config: TrainConfig
    wall_seconds: float
    tables: list[Table] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    data: dict = field(default_factory=dict)
    plots: dict[str, Callable[[Path], None]] = field(default_factory=dict)  # file name -> draw

    def to_json(self) -> dict:
        return json_safe(
            {
                "experiment": self.name,
                "title": self.title,
                "seeds": self.seeds,
                "config": asdict(self.config),
                "wall_seconds": round(self.wall_seconds, 2),
                "tables": [t.to_json() for t in self.tables],
                "claims": [c.to_json() for c in self.claims],
                "plots": list(self.plots),
                **self.data,
            }
        )

    def to_markdown(self) -> str:
        c = self.config
        lines = [
            f"# {self.title}",
            "",
            f"{self.seeds} seeds x {c.episodes} training episodes (history n = {c.history} "
            f"unless swept); trained policies evaluated for {c.eval_episodes} episodes with ε = 0. "
            f"TE's P−: {MARGINAL_WORDS[c.te_marginal]}. "
            f"Mean ± std across seeds. Δ = ours − paper. Wall time: {self.wall_seconds:.1f} s.",
            "",
        ]
        lines += [note + "\n" for note in self.notes]
        lines += [table.to_markdown() for table in self.tables]
        if self.claims:
            lines += [claims_markdown(self.claims)]
        lines += [f"![{self.name}]({name})\n" for name in self.plots]
        return "\n".join(lines)

    def write(self, out: Path) -> list[Path]:
        """Write ``NAME.json``, ``NAME.md`` and every plot into ``out``; returns the paths."""
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / f"{self.name}.json", out / f"{self.name}.md"]
        paths[0].write_text(json.dumps(self.to_json(), indent=2, ensure_ascii=False) + "\n")
        paths[1].write_text(self.to_markdown())
        for name, draw in self.plots.items():
            draw(out / name)
            paths.append(out / name)
        return paths


class Stopwatch:
    """Wall time of an experiment, training included (cached runs cost nothing)."""

    def __enter__(self):
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.start


def figure():
    """A fresh matplotlib figure module on the file-only Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
