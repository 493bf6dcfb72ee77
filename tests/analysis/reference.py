"""The committed R reference fixtures (analysis/reference/glmm_reference.R, survey_reference.R)
and the tolerances the parity tests hold Python to: just above what is achieved (the parity table,
``python -m tests.analysis.parity``), inside SPEC §5's bounds."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import pytest

from analysis.data import load_rounds, load_surveys
from analysis.glmm import LME4_PARITY
from analysis.pipeline import StudyAnalysis, analyse

FIXTURES = Path(__file__).parent / "fixtures"
# The model cases (a dataset and a formula each, analysis/reference/make_datasets.py) whose
# reference R wrote (<case>.json), and the survey datasets (<name>_surveys.json).
MANIFEST = json.loads((FIXTURES / "models.json").read_text())
SURVEY_DATASETS = sorted(p.name.removesuffix(".json") for p in FIXTURES.glob("*_surveys.json"))
CASES = sorted(c for c in MANIFEST["cases"] if (FIXTURES / f"{c}.json").exists())
#: The cases of the paper's model (the default formula), one per round dataset.
DATASETS = [c for c in CASES if "formula" not in MANIFEST["cases"][c]]
#: The cases of other formulas (random slopes, ||, factor(), crossed random intercepts, ...).
FORMULA_CASES = [c for c in CASES if c not in DATASETS]
#: Every case of the manifest, written by R or not: the tests of what only today's
#: glmm_reference.R writes (VarCorr, AIC, profile intervals, anova() tables, ...) run on these
#: through current(), which skips, naming the command, a case R has not (re)written yet.
ALL_CASES = sorted(MANIFEST["cases"])

# absolute: estimates, the participant sd, log-likelihoods, contrasts, EMMs (the footnote of every
# report quotes these two: analysis.methods.software_note)
ESTIMATE_TOL = LME4_PARITY["estimate"]
SE_RTOL = LME4_PARITY["se"]  # relative: standard errors (against the exact Laplace Hessian)
CHISQ_RTOL = 3e-4  # relative: Wald and likelihood-ratio chi-square
# ... with this absolute floor: a chi-square near 0 (block order in `dropouts`, 8e-5) carries the
# estimates' absolute error, so its relative error can exceed CHISQ_RTOL.
CHISQ_ATOL = 1e-6
# lme4's own (default) vcov comes from a finite-difference Hessian with about 1e-3 relative noise.
LME4_DEFAULT_SE_RTOL = 2e-3
# How far (deviance rise less the chi-square quantile) R's exact profile may be from the quantile
# at lme4's confint spline end for that end to be compared with ours at 2e-3 (at agq's upper end
# the rise grows by 7.4 per unit of SD: 2e-3 off in SD misses by 0.015).
PROFILE_MISS = 1e-2
STATISTIC_RTOL = 1e-3  # relative: p-values (they amplify the statistics' error)
SURVEY_RTOL = 1e-6  # relative: every survey statistic (closed forms, as R computes them)
# The ordinal mixed model (ordinal::clmm, polished as survey_reference.R says) carries the error
# of ordinal's Laplace objective, whose log-determinant comes from the Newton iterate before the
# last: up to 1.2e-7 in the log-likelihood and 1.5e-4 in the SEs on the fixtures.
CLMM_ESTIMATE_TOL = 3e-6  # absolute: thresholds and coefficients
CLMM_SD_TOL = 1e-4  # absolute: the participant SD (R stops at 3e-5-7e-5 on a boundary, we at 0)
CLMM_LOGLIK_TOL = 3e-7  # absolute
CLMM_SE_RTOL = 3e-4  # relative
# Below this a p-value's relative error is its statistic's error times the statistic (d log p /
# d chi2 = -1/2): lme4's optimum is only good to ~1e-6, so tiny p-values are compared on the log
# scale instead.
P_FLOOR = 1e-8


# R's ptukey(lower.tail = FALSE) is 1 minus the lower tail, so its tiny values are good to about
# 1e-14 absolute and no better: Tukey p-values below P_FLOOR are compared on that absolute scale.
TUKEY_P_ATOL = 1e-12


@functools.cache
def reference(name: str) -> dict:
    return json.loads((FIXTURES / f"{name}.json").read_text())


survey_reference = reference


def _rerun(name: str) -> str:
    return f"Rscript analysis/reference/glmm_reference.R {name}"


def written(name: str) -> dict:
    """The case's R fixture; skips, naming the command that writes it, where R has not yet (the
    suite needs no R)."""
    if not (FIXTURES / f"{name}.json").exists():
        pytest.skip(f"no R reference for {name!r} yet: {_rerun(name)}")
    return reference(name)


def current(name: str) -> dict:
    """The case's fixture as today's glmm_reference.R writes it (with a "case" key; those of older
    versions of the script lack it and most of today's keys: VarCorr, AIC, profiles, anova()
    tables). Skips, naming the command, where R has not (re)written it."""
    ref = written(name)
    if "case" not in ref:
        pytest.skip(f"{name}.json predates today's glmm_reference.R: {_rerun(name)}")
    return ref


def formula(case: str) -> str:
    return MANIFEST["cases"][case].get("formula", MANIFEST["default_formula"])


@functools.cache
def python_analysis(case: str) -> StudyAnalysis:
    dataset = MANIFEST["cases"][case]["dataset"] if case in MANIFEST["cases"] else case
    surveys = FIXTURES / f"{dataset}_surveys.csv.gz"
    return analyse(
        load_rounds(FIXTURES / f"{dataset}.csv.gz"),
        load_surveys(surveys) if surveys.exists() and dataset == case else None,
        formula=formula(case) if case in MANIFEST["cases"] else MANIFEST["default_formula"],
    )


def close_p(ours: float, theirs: float) -> bool:
    if theirs >= P_FLOOR:
        return math.isclose(ours, theirs, rel_tol=STATISTIC_RTOL)
    if min(ours, theirs) == 0.0:  # underflow on one side: both must be far below any threshold
        return max(ours, theirs) < 1e-250
    return ours < P_FLOOR and math.isclose(math.log(ours), math.log(theirs), rel_tol=STATISTIC_RTOL)


def close_tukey_p(ours: float, theirs: float) -> bool:
    if theirs >= P_FLOOR:
        return math.isclose(ours, theirs, rel_tol=STATISTIC_RTOL)
    return abs(ours - theirs) < TUKEY_P_ATOL
