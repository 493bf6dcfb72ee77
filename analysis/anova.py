"""Tests on the GLMM's terms: Type II Wald chi-square (as ``car::Anova``) and likelihood ratio."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import linalg, stats

from analysis.glmm import Model, Results, relatives


def _conjugate_complement(x: np.ndarray, z: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """car's ConjComp: the part of span(z) orthogonal to span(x) in the ``inner`` product."""
    product = z.T @ inner @ x
    rank = np.linalg.matrix_rank(product)
    if rank == 0:
        return z
    q, _ = linalg.qr(product, mode="full")
    return z @ q[:, rank:]


def wald_tests(results: Results) -> pd.DataFrame:
    """Type II Wald chi-square per term: each term tested after the terms it is marginal to, with
    the hypothesis made orthogonal (in the vcov metric) to the terms containing it, as car does."""
    model = results.model
    cov = results.cov_params().to_numpy()
    beta = results.params.to_numpy()
    identity = np.eye(len(beta))
    assign = np.asarray(model.assign)
    rows = []
    for index, term in enumerate(model.terms, start=1):
        if not np.all(np.isfinite(cov)):  # a fit with no standard errors has no Wald tests
            rows.append((term, np.nan, int(np.sum(assign == index)), np.nan))
            continue
        related = [model.terms.index(t) + 1 for t in relatives(term, model.terms)]
        related_columns = np.flatnonzero(np.isin(assign, related))
        term_columns = np.flatnonzero(assign == index)
        if len(related_columns) == 0:
            hypothesis = identity[term_columns]
        else:
            hypothesis = _conjugate_complement(
                identity[related_columns].T,
                identity[np.r_[related_columns, term_columns]].T,
                cov,
            ).T
        hypothesis = hypothesis[~np.all(hypothesis == 0, axis=1)]
        value = hypothesis @ beta
        chisq = float(value @ np.linalg.solve(hypothesis @ cov @ hypothesis.T, value))
        df = np.linalg.matrix_rank(hypothesis)
        rows.append((term, chisq, df, float(stats.chi2.sf(chisq, df))))
    return pd.DataFrame(rows, columns=["term", "chisq", "df", "p"])


@dataclass(frozen=True)
class NestedPair:
    """A Type II likelihood-ratio comparison: the model without the terms containing ``term``
    (``larger``), against that model without ``term`` too (``smaller``)."""

    term: str
    larger: Results
    smaller: Results


def nested_fits(results: Results) -> list[NestedPair]:
    """The refits behind the Type II likelihood-ratio tests (by maximum likelihood, the same
    random effects and quadrature); a model needed twice is fitted once."""
    model = results.model
    spec = model.formula_spec
    fits: dict[tuple[str, ...], Results] = {model.terms: results}

    def fit(labels: tuple[str, ...]) -> Results:
        if labels not in fits:
            fixed = spec.fixed.without(set(model.terms) - set(labels))
            fits[labels] = Model(model.rounds, spec.with_fixed(fixed)).fit(nagq=results.nagq)
        return fits[labels]

    pairs = []
    for term in model.terms:
        larger_terms = tuple(t for t in model.terms if t not in relatives(term, model.terms))
        pairs.append(
            NestedPair(term, fit(larger_terms), fit(tuple(t for t in larger_terms if t != term)))
        )
    return pairs


def _chisq(pair: NestedPair) -> tuple[float, int, float]:
    chisq = max(2.0 * (pair.larger.llf - pair.smaller.llf), 0.0)
    df = pair.larger.n_params - pair.smaller.n_params
    return chisq, df, float(stats.chi2.sf(chisq, df))


def likelihood_ratio_tests(pairs: list[NestedPair]) -> pd.DataFrame:
    """Type II likelihood-ratio test per term; ``converged`` says whether both fits of the row
    converged."""
    rows = [
        (pair.term, *_chisq(pair), bool(pair.larger.converged and pair.smaller.converged))
        for pair in pairs
    ]
    return pd.DataFrame(rows, columns=["term", "chisq", "df", "p", "converged"])


def model_comparison(pairs: list[NestedPair]) -> pd.DataFrame:
    """The nested models of the likelihood-ratio tests as R's ``anova(smaller, larger)`` lists
    them: two rows per term tested (the model without it first), npar, AIC, BIC, logLik,
    deviance, and on the larger model's row the chi-square, its df and p."""
    rows = []
    for pair in pairs:
        chisq, df, p = _chisq(pair)
        for fit, test in ((pair.smaller, (np.nan, np.nan, np.nan)), (pair.larger, (chisq, df, p))):
            rows.append(
                (
                    pair.term,
                    fit.model.formula,
                    fit.n_params,
                    fit.aic,
                    fit.bic,
                    fit.llf,
                    fit.deviance,
                    *test,
                )
            )
    columns = ["term", "model", "npar", "aic", "bic", "loglik", "deviance", "chisq", "df", "p"]
    table = pd.DataFrame(rows, columns=columns)
    table["df"] = table["df"].astype("Int64")
    return table
