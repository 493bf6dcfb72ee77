"""One call from validated frames to every number the paper reports (SPEC §5)."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from analysis.anova import likelihood_ratio_tests, survey_oneway, survey_repeated, wald_tests
from analysis.contrasts import opponent_contrasts
from analysis.glmm import Model, Results


@dataclass
class StudyAnalysis:
    """The fitted GLMM, its tests and contrasts, and (when surveys were given) the survey ANOVAs."""

    results: Results
    wald: pd.DataFrame
    lrt: pd.DataFrame
    contrasts: pd.DataFrame
    rounds: pd.DataFrame
    surveys: pd.DataFrame | None = None
    survey_oneway: pd.DataFrame | None = None
    survey_repeated: pd.DataFrame | None = None

    def to_json(self) -> dict:
        """The machine-readable form `corridor analyze glmm --json` writes."""
        r = self.results
        return {
            "formula": r.model.formula,
            "nagq": r.nagq,
            "loglik": r.llf,
            "sd_participant": r.sd_participant,
            "n_obs": r.n_obs,
            "n_groups": r.n_groups,
            "converged": r.converged,
            "convergence_message": r.convergence_message,
            "fixef": {
                name: {k: float(v) for k, v in row.items()}
                for name, row in r.fixef_table().iterrows()
            },
            "anova": _records(self.wald),
            "lrt": _records(self.lrt),
            "contrasts": _records(self.contrasts),
        }


def _records(table: pd.DataFrame) -> list[dict]:
    return [
        {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
        for row in table.to_dict(orient="records")
    ]


def analyse(
    rounds: pd.DataFrame, surveys: pd.DataFrame | None = None, nagq: int = 1
) -> StudyAnalysis:
    results = Model(rounds).fit(nagq=nagq)
    analysis = StudyAnalysis(
        results=results,
        wald=wald_tests(results),
        lrt=likelihood_ratio_tests(results),
        contrasts=opponent_contrasts(results),
        rounds=rounds,
    )
    if surveys is not None:
        analysis.surveys = surveys
        analysis.survey_oneway = survey_oneway(surveys)
        analysis.survey_repeated = survey_repeated(surveys)
    return analysis
