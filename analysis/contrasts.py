"""Marginal means and pairwise contrasts of opponents within each condition, as ``emmeans(m,
pairwise ~ opponent | condition)`` reports them for a glmer fit: log-odds scale, the model's vcov,
Tukey-adjusted p and confidence intervals with infinite degrees of freedom, and their
back-transformation (probabilities for the means, odds ratios for the contrasts)."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
from scipy import special, stats

from analysis.data import CONDITIONS
from analysis.glmm import Results, design_matrix

#: Confidence level of every interval (emmeans' default).
LEVEL = 0.95


def reference_grid(results: Results) -> pd.DataFrame:
    """emmeans' grid: every opponent x condition (in emmeans' order: opponents within each
    condition), numeric block order held at its mean."""
    model = results.model
    grid = pd.DataFrame(
        [(o, c) for c in CONDITIONS for o in model.opponents], columns=["opponent", "condition"]
    )
    grid["block_order"] = model.rounds["block_order"].mean()
    return grid


def estimated_marginal_means(results: Results) -> pd.DataFrame:
    """Per grid cell: log-odds of success with its SE (emmeans' ``emmean``, ``SE``), and the
    probability (``type = "response"``): delta-method SE, the 95 % interval computed on the
    logit scale and back-transformed, unadjusted as emmeans gives it for means."""
    grid = reference_grid(results)
    x, _, _ = design_matrix(grid, results.model.terms, results.model.opponents)
    cov = results.cov_params().to_numpy()
    grid["emmean"] = x @ results.params.to_numpy()
    grid["se"] = np.sqrt(np.einsum("ij,jk,ik->i", x, cov, x))
    half = stats.norm.ppf(0.5 + LEVEL / 2) * grid["se"]
    grid["prob"] = special.expit(grid["emmean"])
    grid["prob_se"] = grid["se"] * grid["prob"] * (1 - grid["prob"])
    grid["prob_low"] = special.expit(grid["emmean"] - half)
    grid["prob_high"] = special.expit(grid["emmean"] + half)
    return grid


def tukey_p(z: np.ndarray, n_means: int) -> np.ndarray:
    """emmeans' Tukey adjustment: ``ptukey(sqrt(2) |z|, n_means, df = Inf, lower.tail = FALSE)``."""
    z = np.abs(np.asarray(z, dtype=float))
    if n_means == 2:  # the studentized range of two means is sqrt(2) |z|: a two-sided normal test
        return 2.0 * stats.norm.sf(z)
    return stats.studentized_range.sf(np.sqrt(2.0) * z, n_means, np.inf)


def tukey_critical_value(n_means: int, level: float = LEVEL) -> float:
    """Half-width of emmeans' Tukey-adjusted interval in SEs: ``qtukey(level, n_means, Inf) /
    sqrt(2)`` (for two means, the normal quantile)."""
    if n_means == 2:
        return float(stats.norm.ppf(0.5 + level / 2))
    return float(stats.studentized_range.ppf(level, n_means, np.inf) / np.sqrt(2.0))


def opponent_contrasts(results: Results) -> pd.DataFrame:
    """Each pair of opponents within each condition, named as emmeans names them, with Tukey
    p and Tukey-adjusted 95 % intervals (a family of as many means as opponents, per condition)."""
    grid = reference_grid(results)
    model = results.model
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
    n_means = len(model.opponents)
    table["p_tukey"] = tukey_p(table["z"].to_numpy(), n_means)
    half = tukey_critical_value(n_means) * table["se"]
    table["ci_low"] = table["estimate"] - half
    table["ci_high"] = table["estimate"] + half
    with np.errstate(over="ignore"):  # a fit that ran off to infinity: infinite odds ratios
        table["odds_ratio"] = np.exp(table["estimate"])
        table["or_low"] = np.exp(table["ci_low"])
        table["or_high"] = np.exp(table["ci_high"])
    return table
