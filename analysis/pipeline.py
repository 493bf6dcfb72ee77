"""One call from validated frames to every number the paper reports (SPEC §5)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pandas as pd

from analysis.anova import likelihood_ratio_tests, wald_tests
from analysis.contrasts import estimated_marginal_means, opponent_contrasts
from analysis.glmm import Model, Results
from analysis.methods import methods_paragraph
from analysis.survey import ITEMS_ADJUSTED, ItemTests, survey_oneway, survey_tests


@dataclass
class StudyAnalysis:
    """The fitted GLMM, its tests, marginal means and contrasts, and (when surveys were given) the
    survey tests; ``warnings`` says what a reader must know before trusting them (lme4 warns of
    the same things, and so does the report, at its top)."""

    results: Results
    wald: pd.DataFrame
    lrt: pd.DataFrame
    contrasts: pd.DataFrame
    marginal_means: pd.DataFrame
    rounds: pd.DataFrame
    surveys: pd.DataFrame | None = None
    survey: list[ItemTests] | None = None
    survey_oneway: pd.DataFrame | None = None
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        """The machine-readable form `corridor analyze glmm --json` writes."""
        r = self.results
        data = {
            "formula": r.model.formula,
            "nagq": r.nagq,
            "loglik": r.llf,
            "sd_participant": r.sd_participant,
            "n_obs": r.n_obs,
            "n_groups": r.n_groups,
            "converged": r.converged,
            "convergence_message": r.convergence_message,
            "warnings": list(self.warnings),
            "fixef": {
                name: {k: float(v) for k, v in row.items()}
                for name, row in r.fixef_table().iterrows()
            },
            "anova": _records(self.wald),
            "lrt": _records(self.lrt),
            "contrasts": _records(self.contrasts),
            "marginal_means": _records(self.marginal_means),
            "methods": methods_paragraph(self),
        }
        if self.survey is not None:
            data["survey"] = survey_json(self.survey)
            data["survey_oneway"] = _records(self.survey_oneway)
        return json_safe(data)


def survey_json(tests: list[ItemTests]) -> dict:
    """What `corridor analyze survey --json` writes (and the report's JSON holds)."""
    return json_safe({"holm_items_of": ITEMS_ADJUSTED, "items": [t.to_json() for t in tests]})


def json_safe(value):
    """JSON has no NaN: undefined statistics (too few participants, no variance) become null."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _records(table: pd.DataFrame) -> list[dict]:
    return [
        {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
        for row in table.to_dict(orient="records")
    ]


def fit_warnings(results: Results, lrt: pd.DataFrame) -> list[str]:
    """lme4's warnings, in words: a fit that did not converge, a singular fit, failed refits."""
    warnings = []
    if not results.converged:
        warnings.append(
            f"The GLMM did not converge ({results.convergence_message}): its estimates, tests and "
            "contrasts are shown but may be unreliable."
        )
    if results.sd_participant == 0.0:
        warnings.append(
            "Boundary (singular) fit: the participant standard deviation is estimated as 0, so "
            "the random intercept adds nothing (lme4 reports this as a singular fit)."
        )
    for row in lrt.itertuples():
        if not row.converged:
            warnings.append(
                f"A likelihood-ratio refit for {row.term} did not converge: that test may be "
                "unreliable."
            )
    return warnings


def analyse(
    rounds: pd.DataFrame, surveys: pd.DataFrame | None = None, nagq: int = 1
) -> StudyAnalysis:
    results = Model(rounds).fit(nagq=nagq)
    lrt = likelihood_ratio_tests(results)
    analysis = StudyAnalysis(
        results=results,
        wald=wald_tests(results),
        lrt=lrt,
        contrasts=opponent_contrasts(results),
        marginal_means=estimated_marginal_means(results),
        rounds=rounds,
        warnings=fit_warnings(results, lrt),
    )
    if surveys is not None:
        analysis.surveys = surveys
        analysis.survey = survey_tests(surveys)
        analysis.survey_oneway = survey_oneway(surveys)
    return analysis
