"""`corridor reproduce sim-study`: Appendix F's ``tab:sim-glmm`` from simulated Non-TE
participants who play a real server over HTTP.

Two variants (SPEC §2): *matched* — the participant facing opponent X is the Non-TE P1 agent
co-trained with X (the design of ``fig:cc``); *one agent* — a single Non-TE P1 agent faces all
three opponents (harder, and closer to one person meeting three opponents). Each variant runs on
its own server and database; the rounds are exported, checked against what the bots did, and
fitted with the paper's GLMM.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from agents.experiments.paper import paper_values
from bots.check import check_export, read_csv
from bots.driver import Simulation, SimulationError, policy_named, simulate
from bots.local import LocalServer

LABEL = "tab:sim-glmm"
#: Participants playing at once: more only lengthens the queue at the SQLite write lock.
CONCURRENCY = 10
VARIANTS = {"matched": "non_te", "one agent": "non_te_one"}
NAMES = {"neg_te": "Neg-TE", "non_te": "Non-TE", "pos_te": "Pos-TE"}


def sim_protocol(rounds: int, practice: int = 4, turn_seconds: float = 5.0) -> dict:
    """The default study (5 s turns), but bots need no time to read an outcome."""
    return {
        "name": "sim-study",
        "blocks": {"rounds": rounds},
        "practice": {"rounds": practice},
        "timing": {"turn_seconds": turn_seconds, "grace_seconds": 0.05, "outcome_seconds": 0.0},
    }


@dataclass
class Variant:
    name: str
    policy: str
    summary: dict
    check: dict
    contrasts: pd.DataFrame
    success: pd.DataFrame  # rate by condition x opponent
    converged: bool

    def direction_holds(self) -> bool:
        """Collaboration success rises Neg-TE < Non-TE < Pos-TE (both contrasts negative)."""
        c = self.contrasts.set_index(["condition", "contrast"])["estimate"]
        return bool(
            c[("collaboration", "neg_te - non_te")] < 0
            and c[("collaboration", "non_te - pos_te")] < 0
        )


def run_variant(
    name, policy, participants, rounds, folder, seed, concurrency, progress, turn_seconds=5.0
):
    from analysis.data import validate_rounds
    from analysis.pipeline import analyse

    with LocalServer(folder, sim_protocol(rounds, turn_seconds=turn_seconds)) as server:
        sim = Simulation(
            server.base_url,
            server.study,
            participants,
            policy_named(policy),
            concurrency=concurrency,
            seed=seed,
            time_scale=0.0,
            admin_token=server.admin_token,
        )
        update = progress(participants, f"sim-study, {name}") if progress else None
        records, tally = simulate(sim, update)
        rounds_csv, turns_csv = server.export("rounds"), server.export("turns")
    (folder / "rounds.csv").write_text(rounds_csv)
    check = check_export(records, read_csv(rounds_csv), read_csv(turns_csv))
    if tally.finished < participants:
        errors = [e for r in records for e in r.errors][:3]
        raise SimulationError(f"{name}: {tally.finished} of {participants} finished: {errors}")
    frame = validate_rounds(read_csv(rounds_csv), source="rounds export")
    analysis = analyse(frame)
    success = frame.groupby(["condition", "opponent"], observed=True)["success"].mean().unstack()
    return Variant(
        name,
        policy,
        tally.summary(),
        check.to_json(),
        analysis.contrasts,
        success,
        analysis.results.converged,
    )


@dataclass
class SimStudy:
    participants: int
    rounds: int
    wall_seconds: float
    variants: list[Variant] = field(default_factory=list)
    name: str = "sim-study"

    def to_json(self) -> dict:
        return {
            "experiment": self.name,
            "label": LABEL,
            "participants": self.participants,
            "rounds_per_block": self.rounds,
            "wall_seconds": round(self.wall_seconds, 1),
            "paper": paper_values(LABEL)["rows"],
            "variants": {
                v.name: {
                    "policy": v.policy,
                    "converged": v.converged,
                    "collaboration_direction_holds": v.direction_holds(),
                    "contrasts": v.contrasts.to_dict(orient="records"),
                    "success_rate": {
                        c: {o: float(r) for o, r in row.items()} for c, row in v.success.iterrows()
                    },
                    "simulation": v.summary,
                    "export_check": v.check,
                }
                for v in self.variants
            },
        }

    def to_markdown(self) -> str:
        paper = {(r["condition"], r["contrast"]): r for r in paper_values(LABEL)["rows"]}
        lines = [
            f"# `{LABEL}`: opponent contrasts from simulated Non-TE participants",
            "",
            f"{self.participants} simulated participants per variant, {self.rounds} rounds per "
            "block, played over HTTP against a real server (SQLite); GLMM "
            "`success ~ opponent * condition + block_order + (1 | participant_id)`, emmeans-style "
            f"contrasts, Tukey p. Wall time {self.wall_seconds:.0f} s.",
            "",
        ]
        header = "| Condition | Contrast | paper est. | paper z | paper p | paper OR |"
        for v in self.variants:
            header += f" {v.name}: est. (SE) | z | p | OR |"
        lines += [header, "|" + "---|" * (6 + 4 * len(self.variants))]
        for (condition, contrast), ref in paper.items():
            a, b = contrast.split(" - ")
            cells = [condition, f"{NAMES[a]} − {NAMES[b]}", f"{ref['estimate']:.2f}",
                     f"{ref['z']:.2f}", ref["p_tukey"], f"{ref['odds_ratio']:.2f}"]  # fmt: skip
            for v in self.variants:
                row = v.contrasts.set_index(["condition", "contrast"]).loc[(condition, contrast)]
                cells += [f"{row['estimate']:.2f} ({row['se']:.2f})", f"{row['z']:.2f}",
                          _p(row["p_tukey"]), f"{row['odds_ratio']:.2f}"]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", "Success rate by condition and opponent:", ""]
        lines += ["| Variant | Condition | Neg-TE | Non-TE | Pos-TE |", "|---|---|---|---|---|"]
        for v in self.variants:
            for condition, row in v.success.iterrows():
                rates = [f"{100 * row[o]:.1f} %" for o in ("neg_te", "non_te", "pos_te")]
                lines.append(f"| {v.name} | {condition} | " + " | ".join(rates) + " |")
        lines += [""]
        for v in self.variants:
            holds = v.direction_holds()
            check = v.check
            lines.append(
                f"- **{v.name}** ({v.policy}): the paper's direction in collaboration "
                f"(Neg-TE < Non-TE < Pos-TE) {'holds' if holds else 'does NOT hold'}. "
                f"{v.summary['rounds']} rounds, {v.summary['timeouts']} timed-out turns, "
                f"{v.summary['errors']} errors; export check: {check['turns_checked']} turns and "
                f"{check['rounds_checked']} rounds against the bots' record, "
                f"{'all equal' if check['ok'] else 'MISMATCHES: ' + str(check['mismatches'][:3])}"
                f"; {check['unseen_timeouts']} turns timed out before the participant saw them."
            )
        return "\n".join(lines) + "\n"

    def write(self, out: Path) -> list[Path]:
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / f"{self.name}.json", out / f"{self.name}.md"]
        paths[0].write_text(json.dumps(self.to_json(), indent=2, default=float) + "\n")
        paths[1].write_text(self.to_markdown())
        return paths


def _p(p: float) -> str:
    return "<.0001" if p < 1e-4 else f"{p:.4f}"


def run(
    participants: int = 26,
    rounds: int = 100,
    seed: int = 0,
    concurrency: int | None = None,
    workdir: Path | None = None,
    progress=None,
    turn_seconds: float = 5.0,
) -> SimStudy:
    """Both variants, each on a fresh server and database under ``workdir`` (a temp folder).

    The bots move at once: ``turn_seconds`` is what a timed-out turn (1 % of them) waits."""
    start = time.perf_counter()
    study = SimStudy(participants, rounds, 0.0)
    with tempfile.TemporaryDirectory(prefix="corridor-sim-") as tmp:
        base = Path(workdir or tmp)
        for name, policy in VARIANTS.items():
            folder = base / name.replace(" ", "-")
            size = concurrency or min(participants, CONCURRENCY)
            variant = run_variant(
                name, policy, participants, rounds, folder, seed, size, progress, turn_seconds
            )
            study.variants.append(variant)
    study.wall_seconds = time.perf_counter() - start
    return study
