"""Marginal means and pairwise contrasts of opponents within each condition, as ``emmeans(m,
pairwise ~ opponent | condition)`` reports them for a glmer fit: log-odds scale, the model's vcov,
Tukey-adjusted p and confidence intervals with infinite degrees of freedom, and their
back-transformation (probabilities for the means, odds ratios for the contrasts)."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
from scipy import special, stats

from analysis.formula import column_of, is_factor
from analysis.glmm import Results

#: Confidence level of every interval (emmeans' default).
LEVEL = 0.95
#: The factors the means are over (as ``emmeans(m, ~ opponent | condition)``), where in the model.
BY = ("opponent", "condition")


def reference_grid(results: Results) -> pd.DataFrame:
    """emmeans' reference grid: every combination of the levels of the model's factors (the
    first varying fastest), each numeric covariate at its mean over the rounds."""
    model = results.model
    values = {}
    for variable in model.formula_spec.variables:
        column = column_of(variable)
        if is_factor(variable):
            values[column] = list(model.design.levels[variable])
        elif column not in values:
            values[column] = [float(model.rounds[column].mean())]
    names = list(values)
    index = pd.MultiIndex.from_product([values[n] for n in reversed(names)], names=names[::-1])
    return index.to_frame(index=False)[names] if names else pd.DataFrame(index=[0])


def _mean_weights(results: Results) -> tuple[pd.DataFrame, np.ndarray]:
    """The cells of the means (opponent within condition, those of them in the model) and their
    rows L of the fixed effects: each the average of its grid rows (emmeans' equal weights)."""
    grid = reference_grid(results)
    by = [b for b in BY if b in grid.columns]
    x = results.model.design.matrix(grid)
    if not by:
        return pd.DataFrame(index=[0]), x.mean(axis=0, keepdims=True)
    keys = grid[by[::-1]].drop_duplicates()  # condition outermost, as emmeans lists them
    rows = [
        x[(grid[by] == key[by]).all(axis=1).to_numpy()].mean(axis=0) for _, key in keys.iterrows()
    ]
    return keys[by].reset_index(drop=True), np.array(rows)


def estimated_marginal_means(results: Results) -> pd.DataFrame:
    """Per opponent x condition (as far as the model has them): log-odds of success with its SE
    (emmeans' ``emmean``, ``SE``), and the probability (``type = "response"``): delta-method SE,
    the 95 % interval computed on the logit scale and back-transformed, unadjusted as emmeans
    gives it for means."""
    grid, weights = _mean_weights(results)
    cov = results.cov_params().to_numpy()
    grid["emmean"] = weights @ results.params.to_numpy()
    grid["se"] = np.sqrt(np.einsum("ij,jk,ik->i", weights, cov, weights))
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
    """Each pair of opponents within each condition (if the model has condition), named as
    emmeans names them, with Tukey p and Tukey-adjusted 95 % intervals (a family of as many
    means as opponents, per condition). Empty for a model without opponent."""
    columns = ["condition", "contrast", "estimate", "se", "z"]
    cells, weights = _mean_weights(results)
    if "opponent" not in cells.columns:
        return pd.DataFrame(
            columns=[*columns, "p_tukey", "ci_low", "ci_high", "odds_ratio", "or_low", "or_high"]
        )
    conditions = (
        cells["condition"] if "condition" in cells.columns else pd.Series(None, cells.index)
    )
    cov = results.cov_params().to_numpy()
    beta = results.params.to_numpy()
    rows = []
    for condition in conditions.unique():
        within = (conditions == condition) if condition is not None else conditions.isna()
        of = dict(zip(cells.loc[within, "opponent"], weights[within.to_numpy()], strict=True))
        for first, second in itertools.combinations(of, 2):
            difference = of[first] - of[second]
            estimate = float(difference @ beta)
            se = float(np.sqrt(difference @ cov @ difference))
            rows.append((condition, f"{first} - {second}", estimate, se, estimate / se))
    table = pd.DataFrame(rows, columns=columns)
    n_means = len(results.model.opponents)
    table["p_tukey"] = tukey_p(table["z"].to_numpy(), n_means)
    half = tukey_critical_value(n_means) * table["se"]
    table["ci_low"] = table["estimate"] - half
    table["ci_high"] = table["estimate"] + half
    with np.errstate(over="ignore"):  # a fit that ran off to infinity: infinite odds ratios
        table["odds_ratio"] = np.exp(table["estimate"])
        table["or_low"] = np.exp(table["ci_low"])
        table["or_high"] = np.exp(table["ci_high"])
    return table
