"""Simulation-based power of the GLMM's opponent contrasts (SPEC §5; the paper's power analysis
asked for 24 participants for 80 % power).

For each sample size, studies are drawn from assumed (or pilot-fitted) effects and participant
variance with the synthetic generator, refitted with the paper's GLMM, and each opponent contrast
within each condition counts as detected when its Tukey-adjusted p is below alpha.

A simulated study whose fit fails is counted, not fatal: small settings draw samples whose
estimates do not exist (complete separation: every round of some opponent x condition a success),
and a fit may not converge. The table reports both per size, and power is the share of detections
among the fits that worked, with its Monte-Carlo standard error sqrt(p (1 - p) / fits). (Many
failures mean the design itself is too small: power among the rest then flatters it.)
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.anova import wald_tests
from analysis.contrasts import opponent_contrasts
from analysis.data import OPPONENTS, DataError
from analysis.glmm import Model, Results
from analysis.synthetic import StudyEffects, synthetic_rounds

#: The omnibus test of opponent (Type II Wald χ², df 2), the paper's "opponent χ² = 9.624".
OMNIBUS = ("any", "opponent (Wald χ²)")


def effects_from_fit(results: Results) -> StudyEffects:
    """The generator's effects read off a fitted GLMM (treatment coding, Neg-TE the reference)."""
    b = results.params
    reference = results.model.opponents[0]

    def coefficient(name: str) -> float:
        return float(b.get(name, 0.0))

    return StudyEffects(
        intercept=coefficient("(Intercept)"),
        opponent={o: 0.0 if o == reference else coefficient(f"opponent{o}") for o in OPPONENTS},
        competition=coefficient("conditioncompetition"),
        competition_by_opponent={
            o: 0.0 if o == reference else coefficient(f"opponent{o}:conditioncompetition")
            for o in OPPONENTS
        },
        block_order=coefficient("block_order"),
        participant_sd=float(results.sd_participant),
    )


def effects_from_file(path: Path) -> StudyEffects:
    """Effects from JSON holding any of StudyEffects' fields (the rest keep their defaults)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DataError(f"{path} does not exist") from None
    except json.JSONDecodeError as error:
        raise DataError(f"{path} is not JSON: {error}") from None
    known = {f.name for f in fields(StudyEffects)}
    unknown = sorted(set(data) - known) if isinstance(data, dict) else None
    if unknown is None or unknown:
        raise DataError(f"{path}: expected an object with keys among {sorted(known)}")
    for key in ("opponent", "competition_by_opponent"):
        if key in data and set(data[key]) != set(OPPONENTS):
            raise DataError(f"{path}: {key} must give every opponent: {list(OPPONENTS)}")
    return StudyEffects(**data)


@dataclass
class PowerResult:
    effects: StudyEffects
    sizes: tuple[int, ...]
    sims: int
    rounds_per_block: int
    alpha: float
    table: pd.DataFrame  # participants x (condition, contrast) + OMNIBUS: detections / fits used
    mcse: pd.DataFrame  # the Monte-Carlo standard error of each power in ``table``
    converged: dict[int, int]  # fits used per size
    inestimable: dict[int, int]  # samples whose estimates do not exist (complete separation)
    not_converged: dict[int, int]
    wall_seconds: float
    fit_seconds: float

    def to_json(self) -> dict:
        return {
            "effects": asdict(self.effects),
            "sizes": list(self.sizes),
            "sims": self.sims,
            "rounds_per_block": self.rounds_per_block,
            "alpha": self.alpha,
            "power": [
                {
                    "participants": int(n),
                    "condition": c,
                    "contrast": k,
                    "power": _number(v),
                    "mcse": _number(self.mcse.loc[n, (c, k)]),
                }
                for n, row in self.table.iterrows()
                for (c, k), v in row.items()
            ],
            "converged": {str(k): v for k, v in self.converged.items()},
            "failed": {
                str(n): {"inestimable": self.inestimable[n], "not_converged": self.not_converged[n]}
                for n in self.sizes
            },
            "wall_seconds": round(self.wall_seconds, 2),
            "fit_seconds": round(self.fit_seconds, 2),
        }

    def to_markdown(self) -> str:
        columns = list(self.table.columns)
        header = [
            "Participants",
            *[f"{c}: {k}" for c, k in columns],
            "fits used",
            "inestimable",
            "not converged",
        ]
        lines = [
            f"Power of the opponent contrasts (Tukey p < {self.alpha}) and of the omnibus opponent "
            f"test (Wald χ², p < {self.alpha}), {self.sims} simulated "
            f"studies per size, {self.rounds_per_block} rounds per block; in brackets the "
            "Monte-Carlo standard error (percentage points). Power is over the fits that worked: "
            "a sample whose estimates do not exist (inestimable: complete separation) or whose fit "
            f"did not converge is counted apart. Wall time {self.wall_seconds:.1f} s "
            f"({self.fit_seconds:.1f} s fitting).",
            "",
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
        ]
        for n, row in self.table.iterrows():
            cells = [str(n)]
            for column, v in row.items():
                se = self.mcse.loc[n, column]
                cells.append("–" if np.isnan(v) else f"{100 * v:.0f} % ({100 * se:.1f})")
            cells += [str(self.converged[n]), str(self.inestimable[n]), str(self.not_converged[n])]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def plot(self, path: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, condition in zip(axes, ("collaboration", "competition"), strict=True):
            for c, k in self.table.columns:
                if c in (condition, OMNIBUS[0]):
                    ax.errorbar(
                        self.table.index,
                        100 * self.table[(c, k)],
                        yerr=196 * self.mcse[(c, k)],
                        marker="o",
                        capsize=3,
                        label=k,
                    )
            ax.axhline(80, color="grey", linestyle="--", linewidth=1)
            ax.set(title=condition, xlabel="participants", ylim=(0, 100), xticks=self.table.index)
            ax.legend(fontsize=8)
        axes[0].set_ylabel(f"power (%), Tukey p < {self.alpha}; bars ±1.96 MCSE")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)


def _number(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def power_analysis(
    sizes: Sequence[int],
    sims: int,
    effects: StudyEffects = StudyEffects(),
    rounds_per_block: int = 100,
    alpha: float = 0.05,
    seed: int = 0,
    on_fit: Callable[[], None] | None = None,
) -> PowerResult:
    start = time.perf_counter()
    fitting = 0.0
    detected: dict[int, pd.Series] = {}
    used: dict[int, int] = {}
    inestimable: dict[int, int] = {}
    not_converged: dict[int, int] = {}
    for n in sizes:
        hits = None
        used[n] = inestimable[n] = not_converged[n] = 0
        for s in range(sims):
            rounds = synthetic_rounds(n, rounds_per_block, effects, seed=[seed, n, s])
            t = time.perf_counter()
            try:
                results = Model(rounds).fit()
            except DataError:  # the sample's estimates do not exist (complete separation)
                results = None
                inestimable[n] += 1
            if results is not None and not results.converged:
                results = None
                not_converged[n] += 1
            if results is not None:
                p = opponent_contrasts(results).set_index(["condition", "contrast"])["p_tukey"]
                p[OMNIBUS] = wald_tests(results).set_index("term")["p"]["opponent"]
                hits = (p < alpha).astype(int) + (0 if hits is None else hits)
                used[n] += 1
            fitting += time.perf_counter() - t
            if on_fit:
                on_fit()
        # A size where no fit worked has no power to show: NaN in every column.
        detected[n] = hits / used[n] if used[n] else pd.Series(dtype=float)
    table = pd.DataFrame(detected).T
    table.index.name = "participants"
    fits = pd.Series(used).reindex(table.index).to_numpy()[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        mcse = pd.DataFrame(
            np.sqrt(table.to_numpy() * (1 - table.to_numpy()) / fits),
            index=table.index,
            columns=table.columns,
        )
    wall = time.perf_counter() - start
    return PowerResult(
        effects,
        tuple(sizes),
        sims,
        rounds_per_block,
        alpha,
        table,
        mcse,
        used,
        inestimable,
        not_converged,
        wall,
        fitting,
    )


def first_size_reaching(result: PowerResult, target: float = 0.8) -> dict[str, int | None]:
    """Smallest simulated size with power ≥ target, per contrast (None: none reached it)."""
    out = {}
    for column in result.table.columns:
        reached = result.table.index[result.table[column].fillna(0).to_numpy() >= target]
        out[f"{column[0]}: {column[1]}"] = int(reached[0]) if len(reached) else None
    return out
