"""The outcome as judged from the track beside the final one (an in-person study, issue 28).

The robot server judges each trial's outcome from the tracked positions, and the experimenter may
change it with one tap: the paper notes that proxemics can make the system label a trial
differently from what the participant meant. ``success`` (the analysis) follows the final
outcome; the export keeps the judged one (``judged_outcome``) and whether the tracker lost the
person for too long (``gap_too_long``). Where outcomes were changed, the same model refitted on
the judged outcomes says how much the changes move the contrasts (a sensitivity analysis: the
paper's own numbers came from its system's labels)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.contrasts import opponent_contrasts
from analysis.data import DataError
from analysis.formula import FormulaError
from analysis.glmm import Model


@dataclass
class JudgedOutcomes:
    """Per condition and opponent: trials, those with a judgement, those changed, success as
    judged and final, trials with a tracker gap too long; and the refit on the judged outcomes
    (``contrasts``; None when no outcome was changed or the model cannot be fitted, ``error``
    then says why)."""

    table: pd.DataFrame
    n_changed: int
    n_gaps: int
    contrasts: pd.DataFrame | None = None
    error: str | None = None

    def to_json(self) -> dict:
        return {
            "n_changed": self.n_changed,
            "n_gap_too_long": self.n_gaps,
            "by_cell": self.table.to_dict(orient="records"),
            "contrasts": None if self.contrasts is None else self.contrasts.to_dict("records"),
            "error": self.error,
        }


def judged_success(rounds: pd.DataFrame) -> np.ndarray:
    """Success by the judged outcome; the final one's where the track gave no judgement."""
    judged = rounds["judged_outcome"].astype(object)
    known = judged.notna().to_numpy()
    same = (judged.to_numpy() == rounds["own_objective"].astype(object).to_numpy()).astype(int)
    return np.where(known, same, rounds["success"].to_numpy())


def judged_outcomes(
    rounds: pd.DataFrame, formula: str, nagq: int = 1, fit: bool = True
) -> JudgedOutcomes | None:
    """The judged outcomes of validated rounds that carry them (None: rounds without the column,
    such as a web study's); with ``fit``, the model refitted on them when any was changed."""
    if "judged_outcome" not in rounds.columns:
        return None
    success = judged_success(rounds)
    changed = success != rounds["success"].to_numpy()
    gaps = rounds["gap_too_long"].to_numpy() if "gap_too_long" in rounds.columns else 0 * success
    frame = rounds.assign(
        judged=rounds["judged_outcome"].notna().to_numpy().astype(int),
        changed=changed.astype(int),
        success_judged=success,
        gap=gaps,
    )
    table = (
        frame.groupby(["condition", "opponent"], observed=True)
        .agg(
            n_trials=("success", "size"),
            n_judged=("judged", "sum"),
            n_changed=("changed", "sum"),
            success_final=("success", "mean"),
            success_judged=("success_judged", "mean"),
            n_gap_too_long=("gap", "sum"),
        )
        .reset_index()
    )
    for column in ("condition", "opponent"):
        table[column] = table[column].astype(str)
    result = JudgedOutcomes(table, int(changed.sum()), int(np.sum(gaps)))
    if fit and result.n_changed:
        try:
            refit = Model(rounds.assign(success=success), formula).fit(nagq=nagq)
        except (DataError, FormulaError) as error:
            result.error = str(error)
        else:
            result.contrasts = opponent_contrasts(refit)
            if not refit.converged:
                result.error = f"the refit did not converge ({refit.convergence_message})"
    return result
