"""Within-subject tests of the survey answers (SPEC §5).

Each participant rates every opponent on every item, so an item's ratings are repeated measures:
per item, a one-way repeated-measures ANOVA (opponent within participant) with Mauchly's test and
the Greenhouse–Geisser and Huynh–Feldt corrections, the Friedman test with Kendall's W (Likert
answers are ordinal), pairwise Wilcoxon signed-rank tests and paired t-tests, each with Holm's
adjustment within the item, and Holm across the items for the omnibus test (the Greenhouse–Geisser
p). A participant who did not rate every opponent on an item is left out of that item's tests and
counted. Effect sizes: partial and generalised eta squared and Kendall's W for the omnibus tests;
for each pair, d_z (the mean difference over its SD) beside the t-test and the matched-pairs
rank-biserial correlation r beside the Wilcoxon test. On request, the ordinal mixed model of
``analysis.clmm`` too (every answer of the item, incomplete participants included).

Every formula is written out on numpy/scipy to match R exactly (``aov`` with an error stratum,
``car::Anova`` on the multivariate lm, ``friedman.test``, ``wilcox.test(paired = TRUE)``,
``t.test(paired = TRUE)``, ``effectsize::rank_biserial``, ``p.adjust(method = "holm")``,
``ordinal::clmm``; see analysis/reference/survey_reference.R).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy import linalg, stats

from analysis.clmm import OrdinalFit, fit_clmm
from analysis.data import opponent_levels

#: The omnibus p that Holm's adjustment across items is applied to.
ITEMS_ADJUSTED = "rm_anova.p_gg"
_NAN = float("nan")


@dataclass(frozen=True)
class RepeatedAnova:
    F: float
    df1: int
    df2: int
    p: float
    partial_eta_sq: float
    generalized_eta_sq: float
    epsilon_gg: float
    p_gg: float
    epsilon_hf: float  # uncapped, as car reports it; p_hf uses min(1, epsilon_hf)
    p_hf: float
    mauchly_w: float  # NaN with two opponents (one contrast: nothing to test)
    mauchly_p: float


@dataclass(frozen=True)
class Friedman:
    chisq: float
    df: int
    p: float
    kendall_w: float


@dataclass(frozen=True)
class SignedRank:
    a: str
    b: str
    statistic: float  # R's V: the sum of the ranks of the positive differences a - b
    p: float
    p_holm: float  # Holm within the item
    exact: bool  # R's exact distribution (fewer than 50 pairs, no ties, no zero differences)
    # Matched-pairs rank-biserial correlation: (T+ - T-) / (T+ + T-), zero differences dropped as
    # the test drops them; -1..1, positive when a is rated above b.
    r: float


@dataclass(frozen=True)
class PairedT:
    a: str
    b: str
    t: float  # of the differences a - b
    df: int
    p: float
    p_holm: float  # Holm within the item
    d_z: float  # Cohen's d_z: mean difference / SD of the differences
    mean_difference: float  # of the answers, a - b
    ci_low: float  # t.test's 95 % interval of the mean difference
    ci_high: float


@dataclass(frozen=True)
class ItemTests:
    item: str
    n_participants: int  # who rated every opponent on this item (the ones tested)
    n_excluded: int  # who answered the item for some opponents only
    rm_anova: RepeatedAnova
    friedman: Friedman
    pairwise: tuple[SignedRank, ...]
    p_holm_items: float
    paired_t: tuple[PairedT, ...] = ()
    clmm: OrdinalFit | None = None  # with model="clmm" (None also when it cannot be fitted)

    def to_json(self) -> dict:
        """Plain types; undefined statistics stay NaN (see analysis.pipeline.json_safe). The
        ordinal model's key is there only when it was asked for."""
        data = asdict(self)
        data.pop("clmm")
        if self.clmm is not None:
            data["clmm"] = self.clmm.to_json()
        return data


#: The models ``survey_tests`` can add to the tests.
MODELS = ("clmm",)


def survey_tests(surveys: pd.DataFrame, model: str | None = None) -> list[ItemTests]:
    """The tests of every item of a validated survey frame, in the frame's item order; with
    ``model="clmm"`` each item's ordinal mixed model too."""
    if model not in (None, *MODELS):
        raise ValueError(f"unknown survey model {model!r}")
    items = []
    levels = opponent_levels(surveys["opponent"])
    for item, answers in surveys.groupby("item", observed=True, sort=True):
        if answers.duplicated(["participant_id", "opponent"]).any():
            # several blocks of one opponent (human blocks, paired anew): their mean answer
            answers = (
                answers.groupby(["participant_id", "opponent"], observed=True)["response"]
                .mean()
                .reset_index()
            )
        wide = answers.pivot(index="participant_id", columns="opponent", values="response")
        opponents = [o for o in levels if o in wide.columns and wide[o].notna().any()]
        wide = wide[opponents]
        complete = wide.dropna()
        ratings = complete.to_numpy(float)
        items.append(
            (
                str(item),
                len(complete),
                len(wide) - len(complete),
                repeated_anova(ratings),
                friedman(ratings),
                signed_ranks(ratings, opponents),
                paired_t_tests(ratings, opponents),
                fit_clmm(answers) if model == "clmm" else None,
            )
        )
    adjusted = holm([anova.p_gg for _, _, _, anova, *_ in items])
    return [
        ItemTests(*fields[:6], p_holm_items=float(p), paired_t=fields[6], clmm=fields[7])
        for fields, p in zip(items, adjusted, strict=True)
    ]


def repeated_anova(ratings: np.ndarray) -> RepeatedAnova:
    """One-way repeated-measures ANOVA of an n participants x k opponents matrix."""
    n, k = ratings.shape
    if n < 2 or k < 2:
        return RepeatedAnova(_NAN, k - 1, (k - 1) * (n - 1), *[_NAN] * 9)
    grand = ratings.mean()
    ss_subjects = k * np.sum((ratings.mean(axis=1) - grand) ** 2)
    ss_effect = n * np.sum((ratings.mean(axis=0) - grand) ** 2)
    residual = ratings - ratings.mean(axis=1, keepdims=True) - ratings.mean(axis=0) + grand
    ss_error = np.sum(residual**2)
    df1, df2 = k - 1, (k - 1) * (n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (ss_effect / df1) / (ss_error / df2)
    gg, hf, mauchly_w, mauchly_p = _sphericity(ratings)
    return RepeatedAnova(
        F=float(f),
        df1=df1,
        df2=df2,
        p=float(stats.f.sf(f, df1, df2)),
        partial_eta_sq=_ratio(ss_effect, ss_effect + ss_error),
        generalized_eta_sq=_ratio(ss_effect, ss_effect + ss_subjects + ss_error),
        epsilon_gg=gg,
        p_gg=float(stats.f.sf(f, gg * df1, gg * df2)),
        epsilon_hf=hf,
        p_hf=float(stats.f.sf(f, min(1.0, hf) * df1, min(1.0, hf) * df2)),
        mauchly_w=mauchly_w,
        mauchly_p=mauchly_p,
    )


def _sphericity(ratings: np.ndarray) -> tuple[float, float, float, float]:
    """Greenhouse–Geisser and Huynh–Feldt epsilons, Mauchly's W and p, from the participants'
    orthonormal contrasts between opponents (car's GG, HF and mauchly for a one-way design)."""
    n, k = ratings.shape
    p = k - 1
    if p == 1:
        return 1.0, 1.0, _NAN, _NAN
    contrasts = linalg.null_space(np.ones((1, k)))  # k x p, orthonormal, orthogonal to the mean
    scores = ratings @ contrasts
    centred = scores - scores.mean(axis=0)
    sspe = centred.T @ centred
    eigenvalues = np.linalg.eigvalsh(sspe)
    with np.errstate(divide="ignore", invalid="ignore"):
        gg = float(eigenvalues.sum() ** 2 / (p * np.sum(eigenvalues**2)))
        error_df = n - 1
        # undefined (0 / 0) for two participants, whose contrasts leave GG at 1 / p
        hf = float(np.divide(n * p * gg - 2, p * (error_df - p * gg)))
        log_w = np.sum(np.log(eigenvalues)) - p * np.log(eigenvalues.sum() / p)
        rho = 1 - (2 * p**2 + p + 2) / (6 * p * error_df)
        # car's mauchly (from stats:::mauchly.test.SSD): a second-order term, 0 for 3 opponents
        w2 = (p + 2) * (p - 1) * (p - 2) * (2 * p**3 + 6 * p**2 + 3 * k + 2)
        w2 = float(np.divide(w2, 288 * (error_df * p * rho) ** 2)) if w2 else 0.0  # rho 0: n 2
        z = -error_df * rho * log_w
    df = p * (p + 1) / 2 - 1
    below = stats.chi2.sf(z, df)
    mauchly_p = below + w2 * (stats.chi2.sf(z, df + 4) - below)
    return gg, hf, float(np.exp(log_w)), float(mauchly_p)


def friedman(ratings: np.ndarray) -> Friedman:
    """Friedman's rank test across opponents, corrected for ties (``friedman.test``)."""
    n, k = ratings.shape
    if n < 1 or k < 2:
        return Friedman(_NAN, k - 1, _NAN, _NAN)
    ranks = stats.rankdata(ratings, axis=1)
    ties = sum(
        np.sum(counts**3 - counts)
        for counts in (np.unique(row, return_counts=True)[1] for row in ratings)
    )
    deviation = np.sum((ranks.sum(axis=0) - n * (k + 1) / 2) ** 2)
    chisq = _ratio(12 * deviation, n * k * (k + 1) - ties / (k - 1))
    return Friedman(
        chisq=chisq,
        df=k - 1,
        p=float(stats.chi2.sf(chisq, k - 1)),
        kendall_w=chisq / (n * (k - 1)),
    )


def signed_ranks(ratings: np.ndarray, opponents: list[str]) -> tuple[SignedRank, ...]:
    """Wilcoxon's signed-rank test for every pair of opponents, Holm-adjusted within the item."""
    tests = [(a, b, *wilcoxon(differences)) for a, b, differences in _pairs(ratings, opponents)]
    adjusted = holm([test[3] for test in tests])
    return tuple(
        SignedRank(a, b, statistic, p, float(p_holm), exact, r)
        for (a, b, statistic, p, exact, r), p_holm in zip(tests, adjusted, strict=True)
    )


def paired_t_tests(ratings: np.ndarray, opponents: list[str]) -> tuple[PairedT, ...]:
    """The paired t-test for every pair of opponents (``t.test(paired = TRUE)``) with the mean
    difference, its 95 % interval and d_z, Holm-adjusted within the item. Differences without
    variance have no test (R refuses them as "essentially constant")."""
    tests = []
    for a, b, differences in _pairs(ratings, opponents):
        n = len(differences)
        sd = float(np.std(differences, ddof=1)) if n > 1 else _NAN
        mean = float(np.mean(differences)) if n else _NAN
        if sd > 0:
            se = sd / math.sqrt(n)
            t, d_z, half = mean / se, mean / sd, float(stats.t.ppf(0.975, n - 1)) * se
        else:
            t = d_z = half = _NAN
        p = float(2 * stats.t.sf(abs(t), n - 1))
        tests.append((a, b, t, n - 1, p, d_z, mean, mean - half, mean + half))
    adjusted = holm([test[4] for test in tests])
    return tuple(
        PairedT(a, b, t, df, p, float(p_holm), d_z, mean, low, high)
        for (a, b, t, df, p, d_z, mean, low, high), p_holm in zip(tests, adjusted, strict=True)
    )


def _pairs(ratings: np.ndarray, opponents: list[str]):
    """Every pair of opponents with the participants' differences a - b."""
    for (i, a), (j, b) in itertools.combinations(enumerate(opponents), 2):
        yield a, b, ratings[:, i] - ratings[:, j]


def wilcoxon(differences: np.ndarray) -> tuple[float, float, bool, float]:
    """R's paired ``wilcox.test`` (two-sided, defaults): V, p, whether p is exact, and the
    rank-biserial r. Zero differences are dropped; the exact null distribution is used only below
    50 pairs with no ties and no zeros, otherwise the normal approximation with tie-corrected
    variance and continuity correction."""
    zeros = bool(np.any(differences == 0))
    d = differences[differences != 0]
    n = len(d)
    ranks = stats.rankdata(np.abs(d))
    statistic = float(ranks[d > 0].sum())
    r = _ratio(2 * statistic - ranks.sum(), ranks.sum())  # (T+ - T-) / (T+ + T-)
    _, counts = np.unique(ranks, return_counts=True)
    ties = bool(np.any(counts > 1))
    if n < 50 and not ties and not zeros:
        p = stats.wilcoxon(d, method="exact").pvalue
        return statistic, float(p), True, r
    z = statistic - n * (n + 1) / 4
    sigma = math.sqrt(n * (n + 1) * (2 * n + 1) / 24 - np.sum(counts**3 - counts) / 48)
    if sigma == 0:  # every difference zero: no test (R returns NaN as well)
        return statistic, _NAN, False, r
    z = (z - 0.5 * np.sign(z)) / sigma
    return statistic, float(2 * stats.norm.sf(abs(z))), False, r


def holm(p_values) -> np.ndarray:
    """Holm's step-down adjustment (``p.adjust(method = "holm")``); NaNs stay NaN and do not count
    towards the family size."""
    p = np.asarray(p_values, dtype=float)
    adjusted = np.full_like(p, np.nan)
    present = np.flatnonzero(~np.isnan(p))
    order = present[np.argsort(p[present], kind="stable")]
    m = len(order)
    scaled = np.maximum.accumulate((m - np.arange(m)) * p[order])
    adjusted[order] = np.minimum(scaled, 1.0)
    return adjusted


def _ratio(numerator: float, denominator: float) -> float:
    return float(numerator / denominator) if denominator else _NAN


def survey_oneway(surveys: pd.DataFrame) -> pd.DataFrame:
    """The paper's test: a one-way ANOVA of each item's answers across opponents, every answer an
    independent observation. Kept to compare with the paper; it leaves the between-participant
    variance in its error (df n - k instead of (k - 1)(n - 1)), so the repeated-measures ANOVA
    above is the test to report."""
    rows = []
    for item, answers in surveys.groupby("item", observed=True):
        groups = [
            g["response"].to_numpy(float) for _, g in answers.groupby("opponent", observed=True)
        ]
        f, p = stats.f_oneway(*groups)
        n = sum(len(g) for g in groups)
        rows.append((item, float(f), len(groups) - 1, n - len(groups), float(p)))
    return pd.DataFrame(rows, columns=["item", "f", "df_between", "df_within", "p"])


def is_paired(tests: list[ItemTests]) -> bool:
    """Two opponents (the paper's in-person study): each item is one paired comparison, and its
    repeated-measures ANOVA and Friedman test only restate the paired t-test (F = t²) and a sign
    test; the report shows the paired tests instead."""
    return (
        bool(tests) and all(len(t.paired_t) <= 1 for t in tests) and any(t.paired_t for t in tests)
    )


#: The p-values Holm's adjustment across items is applied to, with two opponents.
PAIRED_ADJUSTED = ("paired_t.p", "wilcoxon.p")


def paired_comparison(tests: list[ItemTests]) -> pd.DataFrame:
    """Per item, the two policies compared as R's ``t.test(paired = TRUE)`` and
    ``wilcox.test(paired = TRUE)`` compare them (differences first minus second opponent, in R's
    order): the mean difference with its 95 % interval, t, df, p and d_z; V, p and the
    rank-biserial r; and each test's p Holm-adjusted across the items."""
    rows = []
    for t in tests:
        if not t.paired_t:
            continue
        (pair,), (rank,) = t.paired_t, t.pairwise
        rows.append(
            {
                "item": t.item,
                "a": pair.a,
                "b": pair.b,
                "n_participants": t.n_participants,
                "n_excluded": t.n_excluded,
                "mean_difference": pair.mean_difference,
                "ci_low": pair.ci_low,
                "ci_high": pair.ci_high,
                "t": pair.t,
                "df": pair.df,
                "p_t": pair.p,
                "d_z": pair.d_z,
                "v": rank.statistic,
                "p_wilcoxon": rank.p,
                "exact": rank.exact,
                "r": rank.r,
            }
        )
    table = pd.DataFrame(rows)
    if len(table):
        table["p_t_holm_items"] = holm(table["p_t"])
        table["p_wilcoxon_holm_items"] = holm(table["p_wilcoxon"])
    return table
