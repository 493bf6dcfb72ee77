"""Pairwise contrasts of opponents within each condition, as ``emmeans(m, pairwise ~ opponent |
condition)`` reports them for a glmer fit: log-odds scale, the model's vcov, Tukey-adjusted p with
infinite degrees of freedom."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
from scipy import stats

from analysis.data import CONDITIONS
from analysis.glmm import Results, design_matrix


def reference_grid(results: Results) -> pd.DataFrame:
    """emmeans' grid: every opponent x condition, numeric block order held at its mean."""
    model = results.model
    grid = pd.DataFrame(
        list(itertools.product(model.opponents, CONDITIONS)), columns=["opponent", "condition"]
    )
    grid["block_order"] = model.rounds["block_order"].mean()
    return grid


def estimated_marginal_means(results: Results) -> pd.DataFrame:
    """Log-odds of success in each grid cell with its SE (emmeans' ``emmean`` and ``SE``)."""
    grid = reference_grid(results)
    x, _, _ = design_matrix(grid, results.model.terms, results.model.opponents)
    cov = results.cov_params().to_numpy()
    grid["emmean"] = x @ results.params.to_numpy()
    grid["se"] = np.sqrt(np.einsum("ij,jk,ik->i", x, cov, x))
    return grid


def tukey_p(z: np.ndarray, n_means: int) -> np.ndarray:
    """emmeans' Tukey adjustment: ``ptukey(sqrt(2) |z|, n_means, df = Inf, lower.tail = FALSE)``."""
    z = np.abs(np.asarray(z, dtype=float))
    if n_means == 2:  # the studentized range of two means is sqrt(2) |z|: a two-sided normal test
        return 2.0 * stats.norm.sf(z)
    return stats.studentized_range.sf(np.sqrt(2.0) * z, n_means, np.inf)


def opponent_contrasts(results: Results) -> pd.DataFrame:
    """Each pair of opponents within each condition, named as emmeans names them."""
    model = results.model
    grid = reference_grid(results)
    x, _, _ = design_matrix(grid, model.terms, model.opponents)
    cov = results.cov_params().to_numpy()
    beta = results.params.to_numpy()
    rows = []
    for condition in CONDITIONS:
        in_condition = (grid["condition"] == condition).to_numpy()
        rows_of = {
            o: x[in_condition & (grid["opponent"] == o).to_numpy()][0] for o in model.opponents
        }
        for first, second in itertools.combinations(model.opponents, 2):
            weights = rows_of[first] - rows_of[second]
            estimate = float(weights @ beta)
            se = float(np.sqrt(weights @ cov @ weights))
            rows.append((condition, f"{first} - {second}", estimate, se, estimate / se))
    table = pd.DataFrame(rows, columns=["condition", "contrast", "estimate", "se", "z"])
    table["p_tukey"] = tukey_p(table["z"].to_numpy(), len(model.opponents))
    table["odds_ratio"] = np.exp(table["estimate"])
    return table
