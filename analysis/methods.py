"""The methods paragraph a paper needs, generated from the fit itself, and the software versions
behind it: the numbers in the text are the numbers in the tables, worded as the paper words them
("χ²(2) = 9.62, p = .008")."""

from __future__ import annotations

import platform
from importlib import metadata

import numpy as np

from analysis.figures import OPPONENT_LABELS, item_label

#: Significance level the text calls significant.
ALPHA = 0.05
_TERM_NAMES = {
    "opponent": "opponent",
    "condition": "condition",
    "block_order": "block order",
    "opponent:condition": "opponent × condition",
}
_PACKAGES = ("corridor", "numpy", "scipy", "pandas", "matplotlib")


def software_versions() -> dict[str, str]:
    """Python and the packages the numbers come from."""
    versions = {"python": platform.python_version()}
    for package in _PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:  # pragma: no cover - running from a bare checkout
            versions[package] = "unknown"
    return versions


def apa_p(p: float) -> str:
    """APA style: no leading zero, three decimals, "< .001" below that."""
    if p is None or not np.isfinite(p):
        return "p = n/a"
    if p < 0.001:
        return "p < .001"
    if p > 0.999:
        return "p > .999"
    return f"p = {p:.3f}".replace("0.", ".", 1)


def chisq_text(chisq: float, df: int, p: float) -> str:
    return f"χ²({df}) = {chisq:.2f}, {apa_p(p)}"


def _listing(names: list[str]) -> str:
    if len(names) <= 1:
        return "".join(names)
    return ", ".join(names[:-1]) + " and " + names[-1]


def _significant(table) -> list[str]:
    return [_TERM_NAMES.get(r.term, r.term) for r in table.itertuples() if r.p < ALPHA]


def _term_sentence(table, name: str, verdict: bool = True) -> str:
    tests = "; ".join(
        f"{_TERM_NAMES.get(row.term, row.term)} {chisq_text(row.chisq, row.df, row.p)}"
        for row in table.itertuples()
    )
    if not verdict:
        return f"{name} gave {tests}, the same terms significant."
    significant = _significant(table)
    others = [_TERM_NAMES.get(r.term, r.term) for r in table.itertuples() if r.p >= ALPHA]
    alpha = f"{ALPHA:g}".lstrip("0")
    if not significant:
        return f"{name} gave {tests}. At α = {alpha}, no term was significant."
    text = (
        f"{name} gave {tests}. At α = {alpha}, the effect{'s' if len(significant) > 1 else ''} "
        f"of {_listing(significant)} {'were' if len(significant) > 1 else 'was'} significant"
    )
    if others:
        text += f"; {'those' if len(others) > 1 else 'that'} of {_listing(others)} not"
    return text + "."


def methods_paragraph(analysis) -> str:
    """Paragraphs (separated by blank lines) describing the model, the fit, the data, the tests
    and the software, with the numbers of this analysis."""
    r = analysis.results
    model = r.model
    opponents = [OPPONENT_LABELS[o] for o in model.opponents]
    versions = software_versions()
    if r.nagq == 1:
        approximation = "the Laplace approximation to the likelihood (as lme4's glmer, nAGQ = 1)"
    else:
        approximation = (
            f"adaptive Gauss–Hermite quadrature with {r.nagq} nodes per participant "
            f"(as lme4's glmer, nAGQ = {r.nagq})"
        )
    per_participant = model.rounds.groupby("participant_id", observed=True).size()
    low, high = int(per_participant.min()), int(per_participant.max())
    each = (
        f"{low} each"
        if low == high
        else f"{low} to {high} each, median {per_participant.median():g}"
    )
    fit_state = (
        "The fit converged (largest gradient component of the deviance below 1e-6, positive "
        "definite Hessian)"
        if r.converged
        else f"The fit did NOT converge ({r.convergence_message})"
    )
    model_text = (
        f"Whether the participant achieved their objective in a round (success, 1 or 0) was "
        f"modelled with a binomial generalised linear mixed model with a logit link, "
        f"{model.formula}: fixed effects of opponent ({', '.join(opponents)}; treatment "
        f"contrasts, {opponents[0]} the reference), condition (collaboration when the two "
        f"objectives agreed, competition otherwise), their interaction and block order "
        f"(numeric, 1 to 3), and a random intercept per participant. It was fitted by maximum "
        f"likelihood with {approximation}, minimising the deviance by BFGS on its exact gradient "
        f"and then Newton steps, in Corridor {versions['corridor']} (Python "
        f"{versions['python']}, NumPy {versions['numpy']}, SciPy {versions['scipy']}, pandas "
        f"{versions['pandas']}), whose estimates agree with lme4's to 2e-5. {fit_state}. The "
        f"data were {r.n_obs:,} rounds from {r.n_groups} participants ({each}); the "
        f"participants' standard deviation was estimated as {r.sd_participant:.2f} (log-odds)."
    )
    tests_text = (
        _term_sentence(analysis.wald, "Type II Wald χ² tests of the terms (as car::Anova)")
        + " "
        + _term_sentence(
            analysis.lrt,
            "Type II likelihood-ratio tests (each term against the model without it)",
            verdict=_significant(analysis.lrt) != _significant(analysis.wald),
        )
        + f" Opponents were compared pairwise within each condition on the log-odds scale from "
        f"the model's marginal means (as emmeans, block order at its mean), with Tukey-adjusted "
        f"p-values and 95 % confidence intervals for a family of {len(opponents)} means; odds "
        f"ratios and their intervals are the exponentials."
    )
    paragraphs = [model_text, tests_text]
    if analysis.survey:
        paragraphs.append(_survey_text(analysis.survey))
    return "\n\n".join(paragraphs)


def _survey_text(tests) -> str:
    excluded = [t for t in tests if t.n_excluded]
    left_out = (
        " Participants who did not rate every opponent on an item were left out of that item ("
        + ", ".join(f"{item_label(t.item).lower()}: {t.n_excluded}" for t in excluded)
        + ")."
        if excluded
        else ""
    )
    results = "; ".join(
        f"{item_label(t.item).lower()} F({t.rm_anova.epsilon_gg * t.rm_anova.df1:.2f}, "
        f"{t.rm_anova.epsilon_gg * t.rm_anova.df2:.2f}) = {t.rm_anova.F:.2f}, "
        f"ε = {t.rm_anova.epsilon_gg:.2f}, {apa_p(t.rm_anova.p_gg)}, Holm "
        f"{apa_p(t.p_holm_items)}"
        for t in tests
    )
    significant = [item_label(t.item).lower() for t in tests if t.p_holm_items < ALPHA]
    verdict = (
        f"After Holm's adjustment across items, {_listing(significant)} differed between opponents."
        if significant
        else "After Holm's adjustment across items, no item differed between opponents."
    )
    return (
        f"Each participant rated every opponent on {len(tests)} five-point item"
        f"{'s' if len(tests) > 1 else ''}, so each item was analysed as repeated measures: a "
        "one-way repeated-measures ANOVA with opponent within participant, Mauchly's test of "
        "sphericity and Greenhouse–Geisser-corrected p-values (Huynh–Feldt alongside); the "
        "Friedman test with Kendall's W for the ordinal reading; and Wilcoxon signed-rank tests "
        "between each pair of opponents, Holm-adjusted within the item. The omnibus "
        f"(Greenhouse–Geisser) p-values were Holm-adjusted across the items.{left_out} "
        f"Results: {results}. {verdict}"
    )
