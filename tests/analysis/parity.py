"""The parity table: the largest difference from R of every quantity the tests compare, over every
committed fixture (every model case: the paper's model on every dataset, and the formulas of the
held-out ones). ``python -m tests.analysis.parity`` prints it as Markdown (docs/analysis.md
quotes it); the tolerances in tests/analysis/reference.py are set just above these."""

from __future__ import annotations

from scipy import stats

from analysis.data import load_surveys
from analysis.glmm import Model
from analysis.survey import survey_tests
from tests.analysis.reference import (
    CASES,
    FIXTURES,
    PROFILE_MISS,
    SURVEY_DATASETS,
    python_analysis,
    reference,
    survey_reference,
)


def _relative(ours: float, theirs: float) -> float:
    return abs(ours - theirs) / abs(theirs) if theirs else abs(ours - theirs)


def glmm_differences() -> dict[str, tuple[float, str]]:
    """quantity -> (largest difference, dataset where it occurs)."""
    worst: dict[str, tuple[float, str]] = {}

    def note(quantity: str, difference: float, name: str) -> None:
        if difference > worst.get(quantity, (-1.0, ""))[0]:
            worst[quantity] = (difference, name)

    for name in CASES:
        ref, analysis = reference(name), python_analysis(name)
        fixef = analysis.results.fixef_table()
        for term, row in ref["fixef"].items():
            note("estimate (abs)", abs(fixef.loc[term, "estimate"] - row["estimate"]), name)
            note("SE (rel)", _relative(fixef.loc[term, "se"], row["se"]), name)
            note("z (rel)", _relative(fixef.loc[term, "z"], row["z"]), name)
            default = ref["lme4_default"]["fixef"]
            stopped = max(
                abs(default[t]["estimate"] - ref["fixef"][t]["estimate"]) for t in default
            )
            # as the test: lme4's default fit stopped at the optimum, and not singular
            if stopped < 1e-4 and not ref["lme4_default"].get("singular"):
                quantity = "SE vs lme4's default vcov (rel; not agq, see the test)"
                note(quantity, _relative(fixef.loc[term, "se"], default[term]["se"]), name)
        results = analysis.results
        if ref["sd_participant"] is not None:
            note("sd participant (abs)", abs(results.sd_participant - ref["sd_participant"]), name)
        note("log-likelihood (abs)", abs(results.llf - ref["loglik"]), name)
        # fixtures of older versions of glmm_reference.R (no "case" key) lack what follows
        current = "case" in ref
        for ours, key in ((results.aic, "aic"), (results.bic, "bic")) if current else ():
            note("AIC and BIC (abs)", abs(ours - ref[key]), name)
        for row, theirs in (
            zip(results.var_corr().itertuples(), ref["var_corr"], strict=True) if current else ()
        ):
            note("random-effect variance or covariance (abs)", abs(row.vcov - theirs["vcov"]), name)
            if theirs.get("var2") is None:
                note("random-effect SD (abs)", abs(row.sdcor - theirs["sdcor"]), name)
            elif theirs["sdcor"] is not None and theirs["sdcor"] ** 2 < 1 - 1e-6:
                note("random-effect correlation (abs)", abs(row.sdcor - theirs["sdcor"]), name)
        # as the test: lme4's spline ends are compared where no other SD is at 0 and R's exact
        # profile puts them on the profile; the exact profile at those ends is compared with R's
        at_bound = bool((results.theta[results.model._effects.diagonal] < 1e-3).any())
        for index, (row, theirs) in enumerate(
            zip(analysis.profile.itertuples(), ref["profile"], strict=True) if current else ()
        ):
            for ours, key in ((row.low, "low"), (row.high, "high")):
                note("profile CI of an SD (abs)", abs(ours - theirs[key]), name)
                spline, miss = theirs[f"lme4_{key}"], theirs.get(f"lme4_{key}_miss")
                if spline is None or at_bound or (key == "low" and spline <= 0):
                    continue
                if miss is not None:
                    rise = results.profile_rise(index, spline) - stats.chi2.ppf(0.95, 1)
                    note("profile deviance at lme4's spline ends (abs)", abs(rise - miss), name)
                if miss is None or abs(miss) <= PROFILE_MISS:
                    quantity = "profile CI vs lme4's confint spline (abs)"
                    note(quantity, abs(ours - spline), name)
        for group, value in results.icc().items() if current else ():
            note("ICC (abs)", abs(value - ref["icc"][group]), name)
        models = [m for row in ref["lrt"] for m in row["models"]] if current else []
        for row, theirs in zip(analysis.comparison.itertuples(), models, strict=current):
            for key in ("aic", "bic", "loglik", "deviance"):
                note(
                    "model comparison AIC, BIC, logLik (abs)",
                    abs(getattr(row, key) - theirs[key]),
                    name,
                )
        for table, key in ((analysis.wald, "anova"), (analysis.lrt, "lrt")):
            for row, theirs in zip(table.itertuples(), ref[key], strict=True):
                if theirs["chisq"] > 0.01:
                    note(f"{key} χ² (rel)", _relative(row.chisq, theirs["chisq"]), name)
                else:
                    note(f"{key} χ² < 0.01 (abs)", abs(row.chisq - theirs["chisq"]), name)
        for row, theirs in zip(analysis.contrasts.itertuples(), ref["contrasts"], strict=True):
            note("contrast estimate (abs)", abs(row.estimate - theirs["estimate"]), name)
            note("contrast SE (rel)", _relative(row.se, theirs["se"]), name)
            note(
                "contrast Tukey p (rel, p > 1e-8)",
                _relative(row.p_tukey, theirs["p_tukey"]) if theirs["p_tukey"] > 1e-8 else 0,
                name,
            )
            for ours, key in ((row.ci_low, "ci_low"), (row.ci_high, "ci_high")):
                note("contrast 95 % CI, Tukey (abs)", abs(ours - theirs[key]), name)
            for ours, key in (
                (row.odds_ratio, "odds_ratio"),
                (row.or_low, "or_low"),
                (row.or_high, "or_high"),
            ):
                note("odds ratio and its CI (rel)", _relative(ours, theirs[key]), name)
        for row, theirs in zip(
            analysis.marginal_means.itertuples(), ref["marginal_means"], strict=True
        ):
            note("EMM log-odds (abs)", abs(row.emmean - theirs["emmean"]), name)
            for key in ("prob", "prob_low", "prob_high"):
                note("EMM probability and CI (abs)", abs(getattr(row, key) - theirs[key]), name)
            note("EMM probability SE (rel)", _relative(row.prob_se, theirs["prob_se"]), name)
        if ref["nagq5"] is None:  # not a single random intercept: lme4 has no nAGQ > 1
            continue
        nagq5 = Model(analysis.rounds, analysis.formula).fit(nagq=5)
        for term, row in ref["nagq5"]["fixef"].items():
            note("nAGQ = 5 estimate (abs)", abs(nagq5.params[term] - row["estimate"]), name)
        note("nAGQ = 5 log-likelihood (abs)", abs(nagq5.llf - ref["nagq5"]["loglik"]), name)
    return worst


def survey_differences() -> dict[str, tuple[float, str]]:
    worst: dict[str, tuple[float, str]] = {}
    for name in SURVEY_DATASETS:
        surveys = load_surveys(FIXTURES / f"{name}.csv.gz")
        ours = {t.item: t for t in survey_tests(surveys, model="clmm")}
        for theirs in survey_reference(name)["items"]:
            mine = ours[theirs["item"]]
            pairs = [
                (f"rm_anova {k}", getattr(mine.rm_anova, k), v)
                for k, v in theirs["rm_anova"].items()
            ]
            pairs += [
                (f"friedman {k}", getattr(mine.friedman, k), v)
                for k, v in theirs["friedman"].items()
            ]
            for a, b in zip(mine.pairwise, theirs["pairwise"], strict=True):
                pairs += [
                    (f"wilcoxon {k}", getattr(a, k), b[k]) for k in ("statistic", "p", "p_holm")
                ]
                pairs.append(("wilcoxon rank-biserial r", a.r, b["r"]))
            for a, b in zip(mine.paired_t, theirs["paired_t"], strict=True):
                pairs += [
                    (f"paired t {k}", getattr(a, k), b[k])
                    for k in ("t", "p", "p_holm", "d_z", "ci_low", "ci_high")
                ]
            pairs.append(("Holm across items", mine.p_holm_items, theirs["p_holm_items"]))
            fit, reference = mine.clmm, theirs["clmm"]
            pairs += [("clmm coefficient (abs)", fit.coef[k], v, True)
                      for k, v in reference["coef"].items()]  # fmt: skip
            pairs += [("clmm SE", fit.se[k], v) for k, v in reference["se"].items()]
            pairs.append(("clmm sd participant (abs)", fit.sd_participant,
                          reference["sd_participant"], True))  # fmt: skip
            pairs.append(("clmm log-likelihood (abs)", fit.loglik, reference["loglik"], True))
            for quantity, a, b, *absolute in pairs:
                if b is None:
                    continue
                relative = abs(b) > 1e-12 and not absolute
                difference = _relative(a, b) if relative else abs(a - b)
                if difference > worst.get(quantity, (-1.0, ""))[0]:
                    worst[quantity] = (difference, name)
    return worst


def markdown() -> str:
    lines = ["| quantity | largest difference from R | dataset |", "|---|---|---|"]
    for part in (glmm_differences(), survey_differences()):
        for quantity, (difference, name) in part.items():
            shown = "0" if difference == 0 else f"{difference:.1e}"
            lines.append(f"| {quantity} | {shown} | {name} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())
