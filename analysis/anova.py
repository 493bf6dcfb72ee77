"""Tests on the GLMM's terms: Type II Wald chi-square (as ``car::Anova``) and likelihood ratio."""

from __future__ import annotations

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


def likelihood_ratio_tests(results: Results) -> pd.DataFrame:
    """Type II likelihood-ratio test per term: the model without the terms containing it, against
    that model without the term too (refits by maximum likelihood, same quadrature). ``converged``
    says whether both fits of the row converged."""
    model = results.model
    fits: dict[tuple[str, ...], Results] = {model.terms: results}

    def fit(terms: tuple[str, ...]) -> Results:
        if terms not in fits:
            fits[terms] = Model(model.rounds, terms).fit(nagq=results.nagq)
        return fits[terms]

    rows = []
    for term in model.terms:
        larger_terms = tuple(t for t in model.terms if t not in relatives(term, model.terms))
        larger = fit(larger_terms)
        smaller = fit(tuple(t for t in larger_terms if t != term))
        chisq = max(2.0 * (larger.llf - smaller.llf), 0.0)
        df = len(larger.params) - len(smaller.params)
        converged = bool(larger.converged and smaller.converged)
        rows.append((term, chisq, df, float(stats.chi2.sf(chisq, df)), converged))
    return pd.DataFrame(rows, columns=["term", "chisq", "df", "p", "converged"])
