"""The GLMM against lme4 (committed fixtures: the paper's model on every dataset, and random
slopes, ||, factor(), crossed random intercepts on held-out ones), and its behaviour on data it
must refuse."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis.data import DataError, load_rounds, validate_rounds
from analysis.glmm import SINGULAR_TOLERANCE, Model, _Deviance
from analysis.synthetic import paired_rounds, synthetic_rounds
from tests.analysis.reference import (
    ALL_CASES,
    CASES,
    ESTIMATE_TOL,
    FIXTURES,
    LME4_DEFAULT_SE_RTOL,
    PROFILE_MISS,
    SE_RTOL,
    current,
    python_analysis,
    reference,
    written,
)

#: The cases lme4 fits with one scalar random intercept (nAGQ > 1 allowed).
SCALAR = [c for c in CASES if reference(c)["nagq5"] is not None]


@pytest.mark.parametrize("name", ALL_CASES)
def test_fixed_effects_match_lme4(name):
    ref = written(name)
    ours = python_analysis(name).results.fixef_table()
    assert list(ours.index) == list(ref["fixef"])  # lme4's coefficient names, in its order
    for term, expected in ref["fixef"].items():
        assert ours.loc[term, "estimate"] == pytest.approx(expected["estimate"], abs=ESTIMATE_TOL)
        assert ours.loc[term, "se"] == pytest.approx(expected["se"], rel=SE_RTOL)
        # z = estimate / SE carries both errors.
        se = expected["se"]
        assert ours.loc[term, "z"] == pytest.approx(
            expected["z"], rel=SE_RTOL, abs=ESTIMATE_TOL / se
        )


@pytest.mark.parametrize("name", CASES)
def test_standard_errors_match_what_lme4_reports_with_default_control(name):
    """lme4's own finite-difference vcov is noisy (see glmm_reference.R): within its noise."""
    ref = reference(name)
    default = ref["lme4_default"]["fixef"]
    stopped = max(abs(default[t]["estimate"] - ref["fixef"][t]["estimate"]) for t in default)
    if stopped > 1e-4:  # its vcov is then taken at another point: not comparable
        pytest.skip(f"lme4's default fit stopped {stopped:.1e} from the optimum")
    # lme4 then falls back to another vcov (RX); fixtures of older versions of the R script do
    # not say, and none of their default fits was singular
    if ref["lme4_default"].get("singular"):
        pytest.skip("lme4's default fit is singular")
    ours = python_analysis(name).results.bse
    for term, expected in default.items():
        assert ours[term] == pytest.approx(expected["se"], rel=LME4_DEFAULT_SE_RTOL)


@pytest.mark.parametrize("name", CASES)
def test_model_summary_numbers_match_lme4(name):
    ref = reference(name)
    results = python_analysis(name).results
    assert results.converged
    assert results.n_obs == ref["n_obs"]
    assert results.n_groups == ref["n_groups"]
    assert results.llf == pytest.approx(ref["loglik"], abs=ESTIMATE_TOL)
    # lme4 stops at its optimiser's tolerance: ours may only be higher, never lower.
    assert results.llf >= ref["loglik"] - 1e-9
    # The R script checks its Laplace deviance against lme4's devfun; the fixture must say so.
    assert abs(ref["laplace_check"]) < 1e-6
    ref = current(name)  # what only today's R script writes
    assert_singular_as_lme4(results, ref)
    assert {t.group: len(t.levels) for t in results.model.random_terms} == ref["groups"]
    assert results.n_params == ref["npar"]
    for ours, key in ((results.aic, "aic"), (results.bic, "bic"), (results.deviance, "deviance")):
        assert ours == pytest.approx(ref[key], abs=2 * ESTIMATE_TOL)


@pytest.mark.parametrize("name", ALL_CASES)
def test_random_effects_match_lme4_varcorr(name):
    """Variances, SDs and correlations, named and ordered as as.data.frame(VarCorr(m)) (lme4
    orders the terms by decreasing number of levels and names a repeated group "g.1")."""
    ref = current(name)
    ours = python_analysis(name).results.var_corr()
    expected = ref["var_corr"]
    assert [(r.grp, r.var1, None if pd.isna(r.var2) else r.var2) for r in ours.itertuples()] == [
        (r["grp"], r["var1"], r["var2"]) for r in expected
    ]
    for row, theirs in zip(ours.itertuples(), expected, strict=True):
        assert row.vcov == pytest.approx(theirs["vcov"], abs=2 * ESTIMATE_TOL)
        if theirs["sdcor"] is None:  # a correlation beside an SD of 0: NaN in lme4
            assert np.isnan(row.sdcor)
        elif pd.isna(row.var2) or theirs["sdcor"] ** 2 < 1 - 1e-6:
            # a correlation at ±1 (a boundary) is as flat as it gets: compared on its SDs alone
            assert row.sdcor == pytest.approx(theirs["sdcor"], abs=10 * ESTIMATE_TOL)
    sd = python_analysis(name).results.sd_participant
    if ref["sd_participant"] is None:
        assert np.isnan(sd)
    elif ref["sd_participant"] < 10 * SINGULAR_TOLERANCE:
        # lme4 stopped within its optimiser's precision of the bound 0 (uncorrelated_factor:
        # 1.2e-4, a direction the opponent columns make nearly flat): ours no further from it
        assert 0 <= sd <= ref["sd_participant"] + ESTIMATE_TOL
    else:
        assert sd == pytest.approx(ref["sd_participant"], abs=ESTIMATE_TOL)


@pytest.mark.parametrize("name", ALL_CASES)
def test_profile_intervals_of_the_sds_match_rs(name):
    """The exact profile interval of each term's first SD (R: bobyqa on lme4's devfun at each
    SD, uniroot for the ends), and lme4's confint(method = "profile") within its spline, except
    where another SD sits at the bound 0: there lme4's profile misses (slopes: its lower end
    0.3997 where the profile crosses at 0.3696), and where R's own exact profile shows that the
    spline's end is off the profile (agq, an SD of 2.3: lme4's upper end 3.1447 is 2.9e-3 below
    the crossing at 3.1476; the deviance rise there falls short of the quantile by 0.021), where
    the profile at lme4's end is compared with R's instead."""
    expected = current(name)["profile"]
    analysis = python_analysis(name)
    ours = analysis.profile
    diagonal = analysis.results.theta[analysis.results.model._effects.diagonal]
    at_bound = bool((diagonal < 1e-3).any())
    assert list(zip(ours["grp"], ours["var1"], strict=True)) == [
        (p["grp"], p["var1"]) for p in expected
    ]
    quantile = stats.chi2.ppf(0.95, 1)
    for index, (row, theirs) in enumerate(zip(ours.itertuples(), expected, strict=True)):
        assert row.low == pytest.approx(theirs["low"], abs=1e-5)
        assert row.high == pytest.approx(theirs["high"], abs=1e-5)
        for end in ("low", "high"):
            spline = theirs[f"lme4_{end}"]
            if spline is None or at_bound or (end == "low" and spline <= 0):
                continue
            # R's exact profile at lme4's end, less the quantile (fixtures of today's script)
            miss = theirs.get(f"lme4_{end}_miss")
            if miss is not None:  # the profile agrees with R's at lme4's end too
                ours_miss = analysis.results.profile_rise(index, spline) - quantile
                assert ours_miss == pytest.approx(miss, abs=1e-5)
                if abs(miss) > PROFILE_MISS:  # lme4's spline end is off its own profile
                    continue
            assert getattr(row, end) == pytest.approx(spline, abs=2e-3)


@pytest.mark.parametrize("name", ALL_CASES)
def test_icc_is_the_latent_scale_one_of_r(name):
    expected = current(name)["icc"]
    ours = python_analysis(name).results.icc()
    assert set(ours) == set(expected or {})
    for group, value in ours.items():
        assert value == pytest.approx(expected[group], abs=ESTIMATE_TOL)


@pytest.mark.parametrize("name", SCALAR)
def test_adaptive_quadrature_matches_lme4_nagq5(name):
    ref = reference(name)["nagq5"]
    analysis = python_analysis(name)
    results = Model(analysis.rounds, analysis.formula).fit(nagq=5)
    assert results.llf == pytest.approx(ref["loglik"], abs=ESTIMATE_TOL)
    assert results.sd_participant == pytest.approx(ref["sd_participant"], abs=ESTIMATE_TOL)
    for term, expected in ref["fixef"].items():
        assert results.params[term] == pytest.approx(expected["estimate"], abs=ESTIMATE_TOL)
        # lme4's nAGQ > 1 SEs come from its noisy finite-difference Hessian only.
        assert results.bse[term] == pytest.approx(expected["se"], rel=LME4_DEFAULT_SE_RTOL)


def test_quadrature_differs_from_laplace_where_lme4s_do():
    """On `agq` (participant sd 3, 24 rounds each) the Laplace approximation is visibly off: our
    nAGQ = 5 fit must land on lme4's nAGQ = 5 fit, far (in tolerances) from both Laplace fits. A
    quadrature that quietly fell back to the Laplace rule would fail here."""
    ref = reference("agq")
    rounds = python_analysis("agq").rounds
    laplace, quadrature = Model(rounds).fit(), Model(rounds).fit(nagq=5)
    assert abs(ref["nagq5"]["loglik"] - ref["loglik"]) > 1000 * ESTIMATE_TOL
    assert quadrature.llf == pytest.approx(ref["nagq5"]["loglik"], abs=ESTIMATE_TOL)
    assert laplace.llf == pytest.approx(ref["loglik"], abs=ESTIMATE_TOL)
    for term, expected in ref["nagq5"]["fixef"].items():
        assert quadrature.params[term] == pytest.approx(expected["estimate"], abs=ESTIMATE_TOL)
    differences = [
        abs(ref["nagq5"]["fixef"][t]["estimate"] - ref["fixef"][t]["estimate"])
        for t in ref["fixef"]
    ]
    assert max(differences) > 100 * ESTIMATE_TOL
    assert quadrature.sd_participant - laplace.sd_participant == pytest.approx(
        ref["nagq5"]["sd_participant"] - ref["sd_participant"], abs=2 * ESTIMATE_TOL
    )


def _away_from_the_optimum(name: str, nagq: int = 1):
    results = python_analysis(name).results
    model = results.model
    params = np.r_[results.theta, results.params.to_numpy()] + 0.05
    return _Deviance(model._cells, model._effects, nagq), params


def test_two_quadrature_nodes_differ_from_laplace_and_one_would_not():
    """Gauss–Hermite with more nodes moves the deviance away from Laplace (the code path is
    live); the gradient test below holds its derivatives."""
    laplace, params = _away_from_the_optimum("high_variance")
    quadrature = _Deviance(laplace.cells, laplace.effects, 3)
    assert quadrature.value(params) != pytest.approx(laplace.value(params), abs=1e-3)


@pytest.mark.parametrize(
    ("name", "nagq"),
    [
        ("high_variance", 1),
        ("high_variance", 7),
        ("slopes", 1),
        ("uncorrelated", 1),
        ("crossed", 1),
        ("cell_means", 1),
    ],
)
def test_deviance_gradient_matches_central_differences(name, nagq):
    """The exact gradient (modes and curvature depend on the parameters too) is what the
    optimiser trusts, for each structure: a random intercept (Laplace and quadrature),
    correlated slopes (the per-level blocks), uncorrelated terms, crossed intercepts (the
    dense system)."""
    deviance, params = _away_from_the_optimum(name, nagq)
    _, gradient = deviance.value_and_gradient(params)
    h = 1e-5
    for i in range(len(params)):
        step = np.zeros_like(params)
        step[i] = h
        numeric = (deviance.value(params + step) - deviance.value(params - step)) / (2 * h)
        assert gradient[i] == pytest.approx(numeric, rel=1e-5, abs=1e-4), i


def test_crossed_grouping_factors_of_equal_size_keep_the_formulas_order():
    """lme4 reorders its terms by decreasing levels only when one has more levels than the
    term before it (mkReTrms); with 40 participants and 40 partners the order stays."""
    rounds = validate_rounds(paired_rounds(6, 8, seed=2))
    model = Model(rounds, "success ~ condition + (1 | partner_id) + (1 | participant_id)")
    assert [t.name for t in model.random_terms] == ["partner_id", "participant_id"]
    # a grouping factor with fewer levels than the next one goes after it
    fewer = rounds.assign(partner_id=rounds["partner_id"].replace({"P002": "P001"}))
    model = Model(fewer, "success ~ condition + (1 | partner_id) + (1 | participant_id)")
    assert [t.name for t in model.random_terms] == ["participant_id", "partner_id"]


def test_two_opponents_fit_with_one_contrast_per_condition():
    """The human-robot study had two opponents only; the model must handle that design."""
    rounds = synthetic_rounds(12, 40, seed=5)
    rounds = rounds[rounds["opponent"] != "non_te"].copy()
    rounds["block_order"] = rounds.groupby("participant_id")["block_order"].rank(method="dense")
    results = Model(validate_rounds(rounds)).fit()
    assert results.converged
    assert "opponentpos_te" in results.params.index
    assert "opponentnon_te" not in results.params.index


def test_refuses_a_single_opponent():
    rounds = validate_rounds(synthetic_rounds(6, 20, seed=1))
    with pytest.raises(DataError, match="one opponent level only"):
        Model(rounds[rounds["opponent"] == "pos_te"])


def test_refuses_complete_separation():
    rounds = validate_rounds(synthetic_rounds(6, 20, seed=1))
    rounds.loc[rounds["opponent"] == "neg_te", "success"] = 1
    with pytest.raises(DataError, match="opponent neg_te is one of the successes: complete"):
        Model(rounds)
    # separation within one cell of an interaction the model has
    rounds = validate_rounds(synthetic_rounds(6, 20, seed=1))
    cell = (rounds["opponent"] == "pos_te") & (rounds["condition"] == "competition")
    rounds.loc[cell, "success"] = 0
    with pytest.raises(DataError, match="opponent pos_te, condition competition is one of the"):
        Model(rounds)


def test_refuses_one_participant_and_too_many_random_effects():
    rounds = validate_rounds(synthetic_rounds(1, 20, seed=1))
    with pytest.raises(DataError, match="one participant_id only"):
        Model(rounds)
    # 3 participants x 6 columns: 18 random effects for 18 rounds (lme4: nobs <= nRE, an error)
    few = validate_rounds(synthetic_rounds(3, 2, seed=1))
    with pytest.raises(DataError, match="18 random effects for 18 rounds"):
        Model(few, "success ~ 1 + (opponent * condition | participant_id)")
    Model(few, "success ~ 1 + (opponent | participant_id)")  # 9 for 18: allowed


def test_a_singular_fit_with_slopes_is_reported_as_lme4_reports_it():
    """The maximal model on data whose opponent effects do not vary per participant (dropouts):
    lme4 calls it a boundary (singular) fit; so must the fit, its message and the warnings."""
    ref = current("slopes_dropouts")
    analysis = python_analysis("slopes_dropouts")
    assert ref["singular"] and analysis.results.singular
    assert "boundary (singular) fit" in analysis.results.convergence_message
    lme4_says = "boundary (singular) fit: see help('isSingular')"
    assert lme4_says in ref["messages"]
    assert analysis.results.messages == [lme4_says]
    assert analysis.results.summary().endswith(lme4_says)
    assert any(w.startswith("Boundary (singular) fit") for w in analysis.warnings)
    # slopes: lme4 stops with T's last diagonal at 1.9e-4, just above its tolerance 1e-4 (so not
    # singular); the optimum is at 0 (a log-likelihood 1.6e-8 higher): that case is compared by
    # assert_singular_as_lme4's near-boundary rule.


def test_a_singular_covariance_of_three_terms_is_not_called_a_correlation_at_one():
    """slopes: T's last diagonal is 0 at the optimum, yet no SD is 0 and no correlation is near
    ±1 (-0.65, 0.94, -0.35): the warning names a singular covariance matrix, not a ±1 one."""
    analysis = python_analysis("slopes")
    table = analysis.results.var_corr()
    correlations = table.loc[table["var2"].notna(), "sdcor"]
    assert analysis.results.singular and len(correlations) == 3
    assert (correlations.abs() < 0.95).all() and (
        table.loc[table["var2"].isna(), "sdcor"] > 0.1
    ).all()
    (warning,) = [w for w in analysis.warnings if w.startswith("Boundary (singular) fit")]
    assert "covariance matrix of correlated random effects is estimated as singular" in warning
    assert "estimated as 0," not in warning


def assert_singular_as_lme4(results, ref):
    """isSingular as lme4 says, except where lme4 stopped within 10 tolerances of the bound (its
    optimiser's precision): there the fit must be at least as good and its diagonal no larger."""
    theirs = np.atleast_1d(ref["theta"])[results.model._effects.diagonal]
    if ref["singular"] or theirs.min() >= 10 * SINGULAR_TOLERANCE:
        assert results.singular == ref["singular"]
    else:
        ours = results.theta[results.model._effects.diagonal]
        assert results.llf >= ref["loglik"] - 1e-9
        assert ours.min() <= theirs.min()


def test_the_cells_are_the_rounds_collapsed():
    """Rounds alike in every column the model reads are one binomial cell; more columns, more
    cells; the trials add up to the rounds."""
    rounds = load_rounds(FIXTURES / "paper.csv.gz")
    default = Model(rounds)._cells
    assert default.trials.sum() == len(rounds)
    assert len(default.trials) == 26 * 6  # participant x opponent x condition (block follows)
    finer = Model(rounds, "success ~ condition * own_objective + (1 | participant_id)")._cells
    assert len(finer.trials) == 26 * 4
    assert finer.successes.sum() == rounds["success"].sum()


def test_a_formula_the_data_cannot_support_is_a_data_error():
    rounds = validate_rounds(synthetic_rounds(6, 12, seed=4))
    with pytest.raises(DataError, match="partner_id, which the rounds lack"):
        Model(rounds, "success ~ condition + (1 | participant_id) + (1 | partner_id)")
    blank = validate_rounds(synthetic_rounds(6, 12, seed=4).assign(partner_id=None))
    with pytest.raises(DataError, match="every one of the 216 rounds has a blank partner_id"):
        Model(blank, "success ~ condition + (1 | participant_id) + (1 | partner_id)")
    # a blank outside the grouping factors is still refused (lme4 would drop it silently)
    with pytest.raises(DataError, match="partner_id, which is blank in 216 of the 216"):
        Model(blank, "success ~ partner_id + (1 | participant_id)")
    # two participants play 5 of the 9 opponent x block order pairs
    two = validate_rounds(synthetic_rounds(2, 12, seed=4))
    with pytest.raises(DataError, match="rank deficient"):
        Model(two, "success ~ opponent * factor(block_order) + (1 | participant_id)")
    with pytest.raises(DataError, match="nAGQ > 1"):
        Model(rounds, "success ~ condition + (1 + condition | participant_id)").fit(nagq=3)


def test_rounds_with_a_blank_partner_are_left_out_as_lme4_leaves_them():
    """na.omit on the grouping factors: the fit of a raw export with fallback rounds is the fit
    of its rounds with a partner, and says how many it left out (the parity with lme4 itself:
    the crossed_fallback case)."""
    from analysis.reference.make_datasets import with_fallbacks
    from analysis.synthetic import paired_rounds

    raw = validate_rounds(with_fallbacks(paired_rounds(12, 16, seed=5), seed=5, pairs=3))
    blank = int(raw["partner_id"].isna().sum())
    assert 0 < blank < len(raw)
    crossed = "success ~ condition + (1 | participant_id) + (1 | partner_id)"
    model = Model(raw, crossed)
    assert model.dropped == {"partner_id": blank} and model.n_obs == len(raw) - blank
    kept = Model(raw[raw["partner_id"].notna()].reset_index(drop=True), crossed)
    assert kept.dropped == {}
    assert model.fit().llf == pytest.approx(kept.fit().llf, abs=1e-9)
