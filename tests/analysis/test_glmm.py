"""The GLMM against lme4 (committed fixtures), and its behaviour on data it must refuse."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.data import DataError, load_rounds, validate_rounds
from analysis.glmm import FULL_TERMS, Model, _Deviance, design_matrix, formula
from analysis.synthetic import synthetic_rounds
from tests.analysis.reference import (
    DATASETS,
    ESTIMATE_TOL,
    FIXTURES,
    LME4_DEFAULT_SE_RTOL,
    SE_RTOL,
    python_analysis,
    reference,
)


@pytest.mark.parametrize("name", DATASETS)
def test_fixed_effects_match_lme4(name):
    ref = reference(name)
    ours = python_analysis(name).results.fixef_table()
    assert list(ours.index) == list(ref["fixef"])
    for term, expected in ref["fixef"].items():
        assert ours.loc[term, "estimate"] == pytest.approx(expected["estimate"], abs=ESTIMATE_TOL)
        assert ours.loc[term, "se"] == pytest.approx(expected["se"], rel=SE_RTOL)
        # z = estimate / SE carries both errors.
        se = expected["se"]
        assert ours.loc[term, "z"] == pytest.approx(
            expected["z"], rel=SE_RTOL, abs=ESTIMATE_TOL / se
        )


@pytest.mark.parametrize("name", DATASETS)
def test_standard_errors_match_what_lme4_reports_with_default_control(name):
    """lme4's own finite-difference vcov is noisy (see glmm_reference.R): within its noise."""
    ref = reference(name)
    default = ref["lme4_default"]["fixef"]
    stopped = max(abs(default[t]["estimate"] - ref["fixef"][t]["estimate"]) for t in default)
    if stopped > 1e-4:  # its vcov is then taken at another point: not comparable
        pytest.skip(f"lme4's default fit stopped {stopped:.1e} from the optimum")
    ours = python_analysis(name).results.bse
    for term, expected in default.items():
        assert ours[term] == pytest.approx(expected["se"], rel=LME4_DEFAULT_SE_RTOL)


@pytest.mark.parametrize("name", DATASETS)
def test_model_summary_numbers_match_lme4(name):
    ref = reference(name)
    results = python_analysis(name).results
    assert results.converged
    assert results.n_obs == ref["n_obs"]
    assert results.n_groups == ref["n_groups"]
    assert results.sd_participant == pytest.approx(ref["sd_participant"], abs=ESTIMATE_TOL)
    assert results.llf == pytest.approx(ref["loglik"], abs=ESTIMATE_TOL)
    # lme4 stops at its optimiser's tolerance: ours may only be higher, never lower.
    assert results.llf >= ref["loglik"] - 1e-9
    # The R script checks its Laplace deviance against lme4's devfun; the fixture must say so.
    assert abs(ref["laplace_check"]) < 1e-6


@pytest.mark.parametrize("name", DATASETS)
def test_adaptive_quadrature_matches_lme4_nagq5(name):
    ref = reference(name)["nagq5"]
    results = Model(python_analysis(name).rounds).fit(nagq=5)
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


def test_one_quadrature_node_through_the_quadrature_code_is_the_laplace_deviance():
    """The one-point Gauss–Hermite rule (node 0, weight 1 after normalising by sqrt(2 pi)) is the
    Laplace approximation, so the quadrature code run with one node must give the Laplace value
    and gradient exactly, away from the optimum too: a wrong weight normalisation, a sign slip in
    the -2 log-sum or node terms that do not cancel at the mode would show."""
    laplace = Model(load_rounds(FIXTURES / "high_variance.csv.gz")).fit()
    params = np.append(laplace.params.to_numpy(), laplace.sd_participant) + 0.05
    cells, groups = laplace.model._cells, laplace.n_groups
    one_node = _Deviance(cells, groups, 1, quadrature=True)
    assert one_node.quadrature and len(one_node.nodes) == 1
    value, gradient = one_node.value_and_gradient(params)
    expected_value, expected_gradient = _Deviance(cells, groups, 1).value_and_gradient(params)
    assert value == pytest.approx(expected_value, rel=1e-12)
    np.testing.assert_allclose(gradient, expected_gradient, rtol=1e-9, atol=1e-9)
    # and more nodes move it (the code path is live)
    assert _Deviance(cells, groups, 3).value(params) != pytest.approx(value, abs=1e-3)


def test_design_matrix_uses_r_names_and_treatment_contrasts():
    frame = pd.DataFrame(
        {
            "opponent": ["neg_te", "non_te", "pos_te", "pos_te"],
            "condition": ["collaboration", "competition", "competition", "collaboration"],
            "block_order": [1, 2, 3, 2],
        }
    )
    x, names, assign = design_matrix(frame, FULL_TERMS, ("neg_te", "non_te", "pos_te"))
    assert names == [
        "(Intercept)",
        "opponentnon_te",
        "opponentpos_te",
        "conditioncompetition",
        "block_order",
        "opponentnon_te:conditioncompetition",
        "opponentpos_te:conditioncompetition",
    ]
    assert assign == [0, 1, 1, 2, 3, 4, 4]
    np.testing.assert_array_equal(x[2], [1, 0, 1, 1, 3, 0, 1])
    assert formula(FULL_TERMS) == (
        "success ~ opponent * condition + block_order + (1 | participant_id)"
    )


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
    with pytest.raises(DataError, match="complete separation"):
        Model(rounds)


@pytest.mark.parametrize("nagq", [1, 7])
def test_deviance_gradient_matches_central_differences(nagq):
    """The exact gradient (modes depend on the parameters too) is what the optimiser trusts."""
    laplace = Model(load_rounds(FIXTURES / "high_variance.csv.gz")).fit()
    deviance = _Deviance(laplace.model._cells, laplace.n_groups, nagq)
    params = np.append(laplace.params.to_numpy(), laplace.sd_participant) + 0.05
    _, gradient = deviance.value_and_gradient(params)
    h = 1e-5
    for i in range(len(params)):
        step = np.zeros_like(params)
        step[i] = h
        numeric = (deviance.value(params + step) - deviance.value(params - step)) / (2 * h)
        assert gradient[i] == pytest.approx(numeric, rel=1e-5, abs=1e-4)
