"""One call from validated frames to every number the paper reports (SPEC §5)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pandas as pd

from analysis.anova import likelihood_ratio_tests, model_comparison, nested_fits, wald_tests
from analysis.contrasts import estimated_marginal_means, opponent_contrasts
from analysis.data import DataError
from analysis.formula import DEFAULT_FORMULA, FormulaError
from analysis.glmm import Model, Results
from analysis.judged import JudgedOutcomes, judged_outcomes
from analysis.survey import (
    ITEMS_ADJUSTED,
    PAIRED_ADJUSTED,
    ItemTests,
    is_paired,
    paired_comparison,
    survey_oneway,
    survey_tests,
)


@dataclass
class StudyAnalysis:
    """The fitted GLMM, its tests, marginal means and contrasts, and (when surveys were given) the
    survey tests; ``warnings`` says what a reader must know before trusting them (lme4 warns of
    the same things, and so does the report, at its top).

    A study that cannot be modelled yet (one participant, complete separation) has no
    ``results`` and says why in ``model_error``: its report shows the descriptive part only."""

    rounds: pd.DataFrame
    formula: str = DEFAULT_FORMULA
    results: Results | None = None
    wald: pd.DataFrame | None = None
    lrt: pd.DataFrame | None = None
    comparison: pd.DataFrame | None = None
    contrasts: pd.DataFrame | None = None
    marginal_means: pd.DataFrame | None = None
    profile: pd.DataFrame | None = None
    model_error: str | None = None
    surveys: pd.DataFrame | None = None
    survey: list[ItemTests] | None = None
    survey_oneway: pd.DataFrame | None = None  # not with two opponents (an ANOVA of two levels)
    #: an in-person study's outcomes as judged from the track, beside the final ones
    judged: JudgedOutcomes | None = None
    warnings: list[str] = field(default_factory=list)
    #: rounds the model left out, per grouping factor blank in them (lme4's na.omit)
    dropped: dict[str, int] = field(default_factory=dict)

    @property
    def n_dropped(self) -> int:
        """Rounds the model left out: their grouping factor is blank (na.omit, as lme4)."""
        return len(self.rounds) - self.results.model.n_obs if self.results is not None else 0

    def to_json(self) -> dict:
        """The machine-readable form `corridor analyze glmm --json` writes: lme4's names for the
        coefficients, the random effects as ``VarCorr`` gives them (variances, SDs,
        correlations) with each term's profile interval, and the tests."""
        from analysis.methods import methods_paragraph, results_paragraph
        from analysis.paper import opponents_in, paper_json

        data = {
            "formula": self.formula,
            "n_obs": len(self.rounds) - self.n_dropped,
            "n_dropped": self.n_dropped,
            "dropped": dict(self.dropped),
            "n_participants": int(self.rounds["participant_id"].nunique()),
            "opponents": list(opponents_in(self.rounds)),
            "warnings": list(self.warnings),
            "model_error": self.model_error,
        }
        r = self.results
        if r is not None:
            data |= {
                "formula": r.model.formula,
                "nagq": r.nagq,
                "loglik": r.llf,
                "deviance": r.deviance,
                "aic": r.aic,
                "bic": r.bic,
                "npar": r.n_params,
                "sd_participant": r.sd_participant,
                "n_groups": r.n_groups,
                "groups": {t.group: len(t.levels) for t in r.model.random_terms},
                "converged": r.converged,
                "singular": r.singular,
                "convergence_message": r.convergence_message,
                "messages": r.messages,
                "fixef": {
                    name: {k: float(v) for k, v in row.items()}
                    for name, row in r.fixef_table().iterrows()
                },
                "theta": [float(t) for t in r.theta],
                "random_effects": random_effects_json(r, self.profile),
                "icc": r.icc(),
                "anova": _records(self.wald),
                "lrt": _records(self.lrt),
                "model_comparison": _records(self.comparison),
                "contrasts": _records(self.contrasts),
                "marginal_means": _records(self.marginal_means),
            }
        if self.judged is not None:
            data["judged_outcomes"] = self.judged.to_json()
        paper = paper_json(self)
        if paper is not None:
            data["paper"] = paper
        data["methods"] = methods_paragraph(self)
        data["results"] = results_paragraph(self)
        if self.survey is not None:
            data["survey"] = survey_json(self.survey)
            data["survey_oneway"] = _records(self.survey_oneway)
        return json_safe(data)


def random_effects_json(results: Results, profile: pd.DataFrame | None) -> list[dict]:
    """Per random-effect term: its group, columns, and per column the variance and SD (and the
    first column's profile interval), and each correlation."""
    var_corr = results.var_corr()
    terms = []
    for term in results.model.random_terms:
        rows = var_corr[var_corr["grp"] == term.name]
        variances = rows[rows["var2"].isna()]
        entry = {
            "group": term.name,
            "grouping": term.group,
            "levels": len(term.levels),
            "terms": list(term.columns),
            "variance": dict(zip(variances["var1"], variances["vcov"], strict=True)),
            "sd": dict(zip(variances["var1"], variances["sdcor"], strict=True)),
            "correlation": [
                {"var1": row.var1, "var2": row.var2, "corr": row.sdcor}
                for row in rows[rows["var2"].notna()].itertuples()
            ],
        }
        if profile is not None:
            match = profile[profile["grp"] == term.name]
            if len(match):
                entry["profile_ci"] = {
                    "term": match["var1"].iloc[0],
                    "low": float(match["low"].iloc[0]),
                    "high": float(match["high"].iloc[0]),
                }
        terms.append(entry)
    return terms


def survey_json(tests: list[ItemTests]) -> dict:
    """What `corridor analyze survey --json` writes (and the report's JSON holds). With two
    opponents (``design: "paired"``) each item is one paired comparison: its t and Wilcoxon
    tests with effect sizes and Holm across items (``paired``), no ANOVA or Friedman test of two
    levels."""
    if is_paired(tests):
        items = []
        for t in tests:
            item = t.to_json()
            for key in ("rm_anova", "friedman", "p_holm_items"):
                item.pop(key)
            items.append(item)
        paired = _records(paired_comparison(tests))
        return json_safe(
            {
                "design": "paired",
                "holm_items_of": list(PAIRED_ADJUSTED),
                "items": items,
                "paired": paired,
            }
        )
    return json_safe(
        {
            "design": "repeated",
            "holm_items_of": ITEMS_ADJUSTED,
            "items": [t.to_json() for t in tests],
        }
    )


def json_safe(value):
    """JSON has no NaN: undefined statistics (too few participants, no variance) become null."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is pd.NA:
        return None
    return value


def _records(table: pd.DataFrame | None) -> list[dict]:
    if table is None:
        return []
    return [
        {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
        for row in table.astype(object).to_dict(orient="records")
    ]


def dropped_warning(analysis: StudyAnalysis) -> str:
    """What the model left out, in words (the JSON's ``n_dropped``; the CLI says it on stderr)."""
    blank = " or ".join(analysis.dropped)
    return (
        f"{analysis.n_dropped} of the {len(analysis.rounds)} rounds have a blank {blank} (rounds "
        "against an agent, such as the fallback agent of a human block, have no partner) and were "
        "left out of the GLMM, as lme4 leaves them out (na.action = na.omit)"
    )


def fit_warnings(results: Results, lrt: pd.DataFrame) -> list[str]:
    """lme4's warnings, in words: a fit that did not converge, a singular fit, failed refits."""
    warnings = []
    if not results.converged:
        warnings.append(
            f"The GLMM did not converge ({results.convergence_message}): its estimates, tests and "
            "contrasts are shown but may be unreliable."
        )
    if results.singular:
        zero = [
            f"{row.var1} ({row.grp})"
            for row in results.var_corr().itertuples()
            if row.var2 is None and row.sdcor < 1e-4
        ]
        edge = (
            f"the SD of {', '.join(zero)} is estimated as 0"
            if zero
            else "the covariance matrix of correlated random effects is estimated as singular "
            "(some combination of them has variance 0; for two, a correlation at ±1)"
        )
        warnings.append(
            f'Boundary (singular) fit: {edge}, the edge of the parameter space (lme4: "boundary '
            '(singular) fit"). The random-effects structure is more than these data support; '
            "its estimates and the tests that use it should be read with that in mind."
        )
    few = [(t.group, len(t.levels)) for t in results.model.random_terms if len(t.levels) < 5]
    for group, n in dict(few).items():
        warnings.append(
            f"Only {n} levels of {group}: the SD of its random effects is estimated from {n} "
            "values, so it (and every standard error that depends on it) is very uncertain; see "
            "its profile interval."
        )
    for row in lrt.itertuples():
        if not row.converged:
            warnings.append(
                f"A likelihood-ratio refit for {row.term} did not converge: that test may be "
                "unreliable."
            )
    return warnings


def analyse(
    rounds: pd.DataFrame,
    surveys: pd.DataFrame | None = None,
    nagq: int = 1,
    formula: str = DEFAULT_FORMULA,
    describe_if_unfit: bool = False,
) -> StudyAnalysis:
    """Fit the model and everything that follows from it. Data the model cannot be fitted to
    raise :class:`DataError` (or :class:`FormulaError`), unless ``describe_if_unfit``: then the
    analysis holds the descriptive part and the reason (the report of a pilot)."""
    analysis = StudyAnalysis(rounds=rounds, formula=" ".join(formula.split()))
    try:
        results = Model(rounds, formula).fit(nagq=nagq)
    except (DataError, FormulaError) as error:
        if not describe_if_unfit:
            raise
        analysis.model_error = str(error)
    else:
        pairs = nested_fits(results)
        analysis.results = results
        analysis.wald = wald_tests(results)
        analysis.lrt = likelihood_ratio_tests(pairs)
        analysis.comparison = model_comparison(pairs)
        analysis.contrasts = opponent_contrasts(results)
        analysis.marginal_means = estimated_marginal_means(results)
        analysis.profile = results.profile_intervals()
        analysis.warnings = fit_warnings(results, analysis.lrt)
        analysis.dropped = dict(results.model.dropped)
        if analysis.n_dropped:
            analysis.warnings.insert(0, dropped_warning(analysis))
    analysis.judged = judged_outcomes(rounds, formula, nagq=nagq, fit=analysis.results is not None)
    if surveys is not None:
        analysis.surveys = surveys
        if surveys["opponent"].nunique() < 2:
            # one opponent rated (a study of human blocks only): answers, nothing to compare
            analysis.survey = []
        else:
            analysis.survey = survey_tests(surveys)
            if not is_paired(analysis.survey):
                analysis.survey_oneway = survey_oneway(surveys)
    return analysis
