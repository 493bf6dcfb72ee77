"""The methods and results paragraphs a paper needs, generated from the fit itself, and the
software behind them: the numbers in the text are the numbers in the tables, worded as the paper
words them ("χ²(2) = 9.62, p = .008"). Methods say what was done, results what came out; how
closely the software agrees with lme4 is a footnote about the software (its test fixtures), not a
statement about these data."""

from __future__ import annotations

import platform
from importlib import metadata

import numpy as np

from analysis.figures import OPPONENT_LABELS, item_label
from analysis.formula import column_of
from analysis.glmm import LME4_PARITY, relatives
from analysis.survey import is_paired, paired_comparison

#: Significance level the text calls significant.
ALPHA = 0.05
#: A p-value this close to ALPHA is printed to three significant figures (.0496, not .050).
NEAR_ALPHA = 0.005
_VARIABLES = {
    "opponent": "opponent",
    "condition": "condition",
    "block_order": "block order",
    "factor(block_order)": "block order (as a factor)",
    "own_objective": "own objective",
    "round_index": "round",
    "partner_kind": "partner kind",
}
_GROUPS = {"participant_id": "participant", "partner_id": "partner"}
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


def software_note() -> str:
    """The footnote on the software: what its tests hold it to."""
    return (
        "The GLMM, its tests and contrasts are computed by Corridor's own code, whose test suite "
        "holds it to R (lme4, emmeans, car) on synthetic datasets with the formulas of its "
        f"fixtures: estimates within {LME4_PARITY['estimate']:g} and standard errors within "
        f"{LME4_PARITY['se']:g} relative (docs/analysis.md). That is a property of the software, "
        "not a check of this data set."
    )


def apa_p(p: float) -> str:
    """APA style: no leading zero, three decimals, "< .001" below that; near α three
    significant figures, so that the text never rounds a p onto α (.0496, not .050)."""
    if p is None or not np.isfinite(p):
        return "p = n/a"
    if p < 0.001:
        return "p < .001"
    if p > 0.999:
        return "p > .999"
    if abs(p - ALPHA) < NEAR_ALPHA:
        return f"p = {p:.3g}".replace("0.", ".", 1)
    return f"p = {p:.3f}".replace("0.", ".", 1)


def chisq_text(chisq: float, df: int, p: float) -> str:
    return f"χ²({df}) = {chisq:.2f}, {apa_p(p)}"


def _count(n: int, thing: str) -> str:
    return f"{n:,} {thing}{'' if n == 1 else 's'}"


def _listing(names: list[str]) -> str:
    if len(names) <= 1:
        return "".join(names)
    return ", ".join(names[:-1]) + " and " + names[-1]


def term_name(term: str) -> str:
    """A model term in words: ``opponent:condition`` is "opponent × condition"."""
    return " × ".join(_VARIABLES.get(v, v) for v in term.split(":"))


def _significant(table) -> list[str]:
    return [term_name(r.term) for r in table.itertuples() if r.p < ALPHA]


def _term_sentence(table, name: str, verdict: bool = True) -> str:
    tests = "; ".join(
        f"{term_name(row.term)} {chisq_text(row.chisq, row.df, row.p)}"
        for row in table.itertuples()
    )
    if not verdict:
        return f"{name} gave {tests}, the same terms significant."
    significant = _significant(table)
    others = [term_name(r.term) for r in table.itertuples() if r.p >= ALPHA]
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


def _fixed_text(model) -> str:
    """The fixed effects in words, from the formula."""
    opponents = [OPPONENT_LABELS.get(o, o) for o in model.opponents]
    parts = []
    for term, codes in zip(model.formula_spec.fixed.terms, model.design.coding, strict=True):
        if len(term.variables) > 1:
            parts.append(f"the interaction {term_name(term.label)}")
            continue
        variable, code = term.variables[0], codes[0]
        levels = model.design.levels.get(variable, ())
        if variable == "opponent":
            detail = ", ".join(opponents)
        elif variable == "condition":
            detail = "collaboration when the two objectives agreed, competition otherwise"
        elif code is None:
            values = model.rounds[column_of(variable)]
            detail = f"numeric, {values.min():g} to {values.max():g}"
        else:
            detail = ", ".join(map(str, levels))
        if code is not None and len(code) < len(levels):
            detail += f"; treatment contrasts, {OPPONENT_LABELS.get(levels[0], levels[0])} the "
            detail += "reference"
        parts.append(f"{term_name(variable)} ({detail})")
    intercept = "" if model.formula_spec.fixed.intercept else ", without an intercept"
    return f"fixed effects of {_listing(parts)}{intercept}" if parts else "an intercept only"


def _random_text(model) -> str:
    """The random effects in words, from the formula (as lme4 expanded it)."""
    parts = []
    for term in model.formula_spec.random:
        group = _GROUPS.get(term.group, term.group)
        slopes = [term_name(label) for label in term.terms.labels]
        if not slopes:
            parts.append(f"a random intercept per {group}")
        elif term.terms.intercept:
            parts.append(f"correlated random intercepts and {_listing(slopes)} effects per {group}")
        else:
            alone = "" if term.correlated else " (uncorrelated with the intercept)"
            parts.append(f"random {_listing(slopes)} effects per {group}{alone}")
    crossed = len({t.group for t in model.formula_spec.random}) > 1
    return _listing(parts) + (" (crossed grouping factors)" if crossed else "")


def methods_paragraph(analysis) -> str:
    """Paragraphs (separated by blank lines) saying what was done: the model, how it was
    fitted, the data, the tests, the survey analysis."""
    rounds = analysis.rounds
    per_participant = rounds.groupby("participant_id", observed=True).size()
    low, high = int(per_participant.min()), int(per_participant.max())
    each = (
        f"{low} each"
        if low == high
        else f"{low} to {high} each, median {per_participant.median():g}"
    )
    data_text = (
        f"The data were {_count(len(rounds), 'round')} from "
        f"{_count(len(per_participant), 'participant')} ({each})."
    )
    if analysis.n_dropped:
        blank = " or ".join(analysis.dropped)
        data_text += (
            f" The model left out the {_count(analysis.n_dropped, 'round')} with a blank {blank} "
            "(against an agent), as lme4 does (na.omit)."
        )
    r = analysis.results
    if r is None:
        paragraphs = [
            f"The planned model, {analysis.formula}, could not be fitted to these data "
            f"({analysis.model_error}); only descriptive statistics are reported. {data_text}"
        ]
    else:
        paragraphs = [_model_methods(analysis, data_text), _test_methods(analysis)]
    judged = analysis.judged
    if judged is not None:
        changed = (
            f"The experimenter changed the outcome of {_count(judged.n_changed, 'trial')} from "
            "the one judged from the tracked positions; the analysis uses the final outcomes"
            + (
                ", and the model was refitted on the judged ones as a sensitivity analysis."
                if judged.contrasts is not None
                else "."
            )
            if judged.n_changed
            else "No outcome judged from the tracked positions was changed by the experimenter."
        )
        gaps = (
            f" The tracker lost the participant for longer than the protocol allows in "
            f"{_count(judged.n_gaps, 'trial')} (kept, flagged)."
            if judged.n_gaps
            else ""
        )
        paragraphs.append(changed + gaps)
    if analysis.survey and _survey_untested(analysis.survey):
        paragraphs.append(
            "No survey item had the participants (at least two who rated every opponent) for "
            "the within-subject tests, so only each item's answers per opponent are reported "
            "(median, IQR, mean)."
        )
    elif analysis.survey:
        paragraphs.append(_survey_methods(analysis.survey))
    return "\n\n".join(paragraphs)


def _survey_untested(tests) -> bool:
    """No item had the participants for its repeated-measures tests (a pilot)."""
    return all(not np.isfinite(t.rm_anova.p_gg) for t in tests)


def _model_methods(analysis, data_text: str) -> str:
    r = analysis.results
    model = r.model
    versions = software_versions()
    if r.nagq == 1:
        approximation = "the Laplace approximation to the likelihood (as lme4's glmer, nAGQ = 1)"
    else:
        approximation = (
            f"adaptive Gauss–Hermite quadrature with {r.nagq} nodes per participant "
            f"(as lme4's glmer, nAGQ = {r.nagq})"
        )
    return (
        f"Whether the participant achieved their objective in a round (success, 1 or 0) was "
        f"modelled with a binomial generalised linear mixed model with a logit link, "
        f"{model.formula}: {_fixed_text(model)}, and {_random_text(model)}. It was fitted by "
        f"maximum likelihood with {approximation}, minimising the deviance by BFGS on its exact "
        f"gradient and then Newton steps, in Corridor {versions['corridor']} (Python "
        f"{versions['python']}, NumPy {versions['numpy']}, SciPy {versions['scipy']}, pandas "
        f"{versions['pandas']}).¹ {data_text}"
    )


def _test_methods(analysis) -> str:
    model = analysis.results.model
    contained = [
        f"{_listing([term_name(t) for t in group])} without {_listing(list(map(term_name, rel)))}"
        for rel, group in _grouped_relatives(model.terms).items()
    ]
    without = f" (so {'; '.join(contained)}, as in the table of tests)" if contained else ""
    text = (
        "Each fixed term was tested by Type II Wald χ² tests (as car::Anova) and by Type II "
        "likelihood-ratio tests of nested models fitted by maximum likelihood with the same "
        "random effects: each term against the model without it, both models leaving out the "
        f"terms that contain it{without}. The standard deviations of the random effects are "
        'given with 95 % profile-likelihood intervals (as lme4\'s confint(method = "profile")).'
    )
    if analysis.contrasts is not None and len(analysis.contrasts):
        n_means = len(model.opponents)
        by = " within each condition" if analysis.contrasts["condition"].notna().all() else ""
        if n_means == 2:
            first, second = (OPPONENT_LABELS.get(o, o) for o in model.opponents)
            return text + (
                f" The two opponents were contrasted ({first} − {second}){by} on the log-odds "
                "scale from the model's marginal means (as emmeans; numeric covariates at their "
                "mean, other factors averaged with equal weights), with two-sided z-tests and "
                "95 % confidence intervals (one contrast per condition, so Tukey's adjustment "
                "changes nothing); odds ratios and their intervals are the exponentials."
            )
        text += (
            f" Opponents were compared pairwise{by} on the log-odds scale from the model's "
            "marginal means (as emmeans; numeric covariates at their mean, other factors "
            f"averaged with equal weights), with Tukey-adjusted p-values and 95 % confidence "
            f"intervals for a family of {n_means} means; odds ratios and their intervals are "
            "the exponentials."
        )
    return text


def _grouped_relatives(terms) -> dict[tuple[str, ...], list[str]]:
    """Terms tested without the terms containing them, grouped by those terms."""
    grouped: dict[tuple[str, ...], list[str]] = {}
    for term in terms:
        rel = relatives(term, terms)
        if rel:
            grouped.setdefault(rel, []).append(term)
    return grouped


def results_paragraph(analysis) -> str:
    """Paragraphs saying what came out: the fit, the random effects, the tests, the contrasts
    that were significant, the survey."""
    paragraphs = []
    if analysis.results is not None:
        paragraphs.append(_fit_results(analysis))
        tests = _term_sentence(analysis.wald, "Type II Wald χ² tests") + " "
        tests += _term_sentence(
            analysis.lrt,
            "Likelihood-ratio tests",
            verdict=_significant(analysis.lrt) != _significant(analysis.wald),
        )
        paragraphs.append(tests + _contrast_results(analysis.contrasts))
    if analysis.survey:
        paragraphs.append(_survey_results(analysis.survey))
    return "\n\n".join(paragraphs)


def _fit_results(analysis) -> str:
    r = analysis.results
    if not r.converged:
        state = f"The fit did NOT converge ({r.convergence_message})."
    elif r.singular:
        state = (
            "The fit converged on the boundary of the parameter space (a singular fit, as lme4 "
            "calls it): the random-effects structure is more than these data support."
        )
    else:
        state = (
            "The fit converged (largest gradient component of the deviance below 1e-6, positive "
            "definite Hessian)."
        )
    icc = r.icc()
    effects = []
    profile = analysis.profile.set_index("grp") if analysis.profile is not None else None
    for term, cov in zip(r.model.random_terms, r.covariances(), strict=True):
        group = _GROUPS.get(term.group, term.group)
        sd = float(np.sqrt(cov[0, 0]))
        what = "intercepts" if term.columns[0] == "(Intercept)" else term.columns[0]
        text = f"the {group}s' {what} varied with SD {sd:.2f} (variance {cov[0, 0]:.3f}"
        if profile is not None and term.name in profile.index:
            row = profile.loc[term.name]
            text += f", 95 % profile CI {row['low']:.2f} to {row['high']:.2f}"
        text += ")"
        if sd < 1e-4:
            text += ", estimated as 0: the boundary"
        if term.name in icc:
            text += f", an ICC of {icc[term.name]:.3f} on the latent scale (π²/3)"
        effects.append(text)
        for i in range(1, term.q):
            effects.append(f"its {term.columns[i]} effects with SD {np.sqrt(cov[i, i]):.2f}")
    return f"{state} On the log-odds scale, {_listing(effects)}."


def _contrast_results(contrasts) -> str:
    if contrasts is None or not len(contrasts):
        return ""
    significant = contrasts[contrasts["p_tukey"] < ALPHA]
    opponents = {o for pair in contrasts["contrast"] for o in pair.split(" - ")}
    if not len(significant) and len(opponents) == 2:
        return " No contrast of the two opponents was significant."
    if not len(significant):
        return " No pairwise contrast of opponents was significant after Tukey's adjustment."
    parts = []
    for row in significant.itertuples():
        first, second = (OPPONENT_LABELS.get(o, o) for o in row.contrast.split(" - "))
        where = f"in {row.condition}, " if isinstance(row.condition, str) else ""
        parts.append(
            f"{where}{first} vs {second} OR {row.odds_ratio:.2f} [{row.or_low:.2f}, "
            f"{row.or_high:.2f}], {apa_p(row.p_tukey)}"
        )
    if len(opponents) == 2:
        return f" Significant contrasts of the two opponents: {'; '.join(parts)}."
    return f" Significant pairwise contrasts (Tukey): {'; '.join(parts)}."


def _survey_methods(tests) -> str:
    if is_paired(tests):
        return _paired_methods(tests)
    excluded = [t for t in tests if t.n_excluded]
    items = f"{len(tests)} five-point item{'s' if len(tests) > 1 else ''}"
    if excluded:
        who = (
            f"Participants rated each opponent they finished a block against on {items}; not "
            "everyone rated every opponent (some left early, some skipped an item), and each "
            "item was analysed as repeated measures over the participants who rated every "
            "opponent on it, the others left out of that item ("
            + ", ".join(f"{item_label(t.item).lower()}: {t.n_excluded}" for t in excluded)
            + ")"
        )
    else:
        who = (
            f"Each participant rated every opponent on {items}, so each item was analysed as "
            "repeated measures"
        )
    return (
        f"{who}: a one-way repeated-measures ANOVA with opponent within participant, Mauchly's "
        "test of sphericity and Greenhouse–Geisser-corrected p-values (Huynh–Feldt alongside); "
        "the Friedman test with Kendall's W for the ordinal reading; and Wilcoxon signed-rank "
        "tests between each pair of opponents, Holm-adjusted within the item. The omnibus "
        "(Greenhouse–Geisser) p-values were Holm-adjusted across the items."
    )


def _paired_methods(tests) -> str:
    (pair,) = next(t.paired_t for t in tests if t.paired_t)
    first, second = OPPONENT_LABELS.get(pair.a, pair.a), OPPONENT_LABELS.get(pair.b, pair.b)
    items = f"{len(tests)} five-point item{'s' if len(tests) > 1 else ''}"
    excluded = [t for t in tests if t.n_excluded]
    left = (
        " (participants who rated one policy only left out of that item: "
        + ", ".join(f"{item_label(t.item).lower()}: {t.n_excluded}" for t in excluded)
        + ")"
        if excluded
        else ""
    )
    return (
        f"Participants rated each of the two policies on {items} after its block. Each item was "
        f"compared between the policies within participant{left}: the paired t-test of the "
        f"differences ({first} − {second}) with the mean difference, its 95 % interval and "
        "d_z (the mean over the SD of the differences), and the Wilcoxon signed-rank test with "
        "the matched-pairs rank-biserial correlation r for the ordinal reading. Each test's "
        "p-values were Holm-adjusted across the items. With two policies an ANOVA or Friedman "
        "test would restate these tests (F = t²) and is not reported."
    )


def _number(value: float) -> str:
    return f"{value:.2f}" if value is not None and np.isfinite(value) else "n/a"


def _survey_results(tests) -> str:
    if _survey_untested(tests):
        return "Survey: too few participants rated every opponent for the within-subject tests."
    if is_paired(tests):
        return _paired_results(tests)
    results = "; ".join(
        f"{item_label(t.item).lower()} F({_number(t.rm_anova.epsilon_gg * t.rm_anova.df1)}, "
        f"{_number(t.rm_anova.epsilon_gg * t.rm_anova.df2)}) = {_number(t.rm_anova.F)}, "
        f"ε = {_number(t.rm_anova.epsilon_gg)}, {apa_p(t.rm_anova.p_gg)}, Holm "
        f"{apa_p(t.p_holm_items)}"
        for t in tests
    )
    significant = [item_label(t.item).lower() for t in tests if t.p_holm_items < ALPHA]
    verdict = (
        f"After Holm's adjustment across items, {_listing(significant)} differed between opponents."
        if significant
        else "After Holm's adjustment across items, no item differed between opponents."
    )
    return f"Survey: {results}. {verdict}"


def _paired_results(tests) -> str:
    table = paired_comparison(tests)
    results = "; ".join(
        f"{item_label(row.item).lower()} mean difference {_number(row.mean_difference)} "
        f"[{_number(row.ci_low)}, {_number(row.ci_high)}], t({row.df}) = {_number(row.t)}, "
        f"{apa_p(row.p_t)}, d_z = {_number(row.d_z)}; V = {row.v:g}, {apa_p(row.p_wilcoxon)}, "
        f"r = {_number(row.r)}"
        for row in table.itertuples()
    )
    significant = [
        item_label(row.item).lower()
        for row in table.itertuples()
        if row.p_t_holm_items < ALPHA or row.p_wilcoxon_holm_items < ALPHA
    ]
    verdict = (
        f"After Holm's adjustment across items, {_listing(significant)} differed between the "
        "policies (by either test)."
        if significant
        else "After Holm's adjustment across items, no item differed between the policies."
    )
    return f"Survey: {results}. {verdict}"
