"""SRCP, SRCL, SRP, SRM and CPS on hand-built logs and on random play."""

import warnings

import numpy as np
import pytest

from agents.metrics import collective_performance, mean_std, pair_metrics
from agents.qtable import layout
from agents.rules import MEET, PASS
from agents.selfplay import AgentSpec, Logs, evaluate


def _logs(rounds):
    """rounds: (objective P1, objective P2, met) triples."""
    objective = np.array([(a, b) for a, b, _ in rounds], np.int8)
    met = np.array([m for *_, m in rounds], np.int8)
    zeros = np.zeros(objective.shape, np.float32)
    return Logs(objective, met, zeros + 0.5, zeros + 0.25, zeros + 0.75)  # TE, H(P+), H(P−)


def test_metrics_of_a_hand_built_log():
    logs = _logs(
        [
            (MEET, MEET, 1),  # collaboration, both succeed
            (PASS, PASS, 1),  # collaboration, both fail
            (MEET, PASS, 1),  # competition, P1 wins
            (MEET, PASS, 0),  # competition, P2 wins
            (PASS, MEET, 0),  # competition, P1 wins
        ]
    )
    m = pair_metrics(logs, learners=(True, False))
    assert m["srcl"] == pytest.approx(1 / 2)
    assert m["srcp_p1"] == pytest.approx(2 / 3)
    assert m["srcp_p2"] == pytest.approx(1 / 3)
    assert m["srm_p1"] == pytest.approx(2 / 3)  # meets in rounds 1, 3; not 4
    assert m["srp_p1"] == pytest.approx(1 / 2)  # fails round 2, wins round 5
    assert (m["te_p1"], m["h_plus_p1"], m["h_minus_p1"]) == (0.5, 0.25, 0.75)
    assert np.isnan([m["te_p2"], m["h_plus_p2"], m["h_minus_p2"]]).all()  # P2 has no Q-table
    assert m["srp_p2"] == pytest.approx(1 / 3)  # passes in rounds 2, 3, 4; only 4 succeeds
    assert m["srm_p2"] == pytest.approx(1 / 2)  # meets in rounds 1 (met) and 5 (passed)


def test_cps_needs_both_rates_of_every_seat():
    with pytest.raises(ValueError):
        collective_performance((0.8, 0.8), (0.2,))


def test_cps_of_random_play_is_0_32():
    assert collective_performance((0.8, 0.8), (0.2, 0.2)) == pytest.approx(0.32)
    pair = (AgentSpec("random"), AgentSpec("random"))
    [logs] = evaluate([pair], np.zeros((1, 2, layout(5).q_size)), [4], 40_000)
    m = pair_metrics(logs, learners=(False, False))
    assert m["cps"] == pytest.approx(0.32, abs=0.01)
    assert m["srcl"] == pytest.approx(0.5, abs=0.01)
    assert m["srcp_p1"] == pytest.approx(0.5, abs=0.01)
    assert m["srm_p1"] == pytest.approx(0.2, abs=0.01)


def test_a_condition_that_never_occurred_has_no_rate():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "mean of empty slice" for a table with a gap
        m = pair_metrics(_logs([(MEET, PASS, 1), (PASS, MEET, 1)]))  # competition only
    assert np.isnan(m["srcl"])
    assert m["srcp_p1"] == pytest.approx(1 / 2)


def test_nulls_read_back_from_json_count_as_missing():
    """A baseline seat's TE is NaN, written as null in the JSON twins; read back, still missing."""
    mean, std = mean_std([{"te_p2": None, "srcl": 0.5}, {"te_p2": None, "srcl": 0.7}])
    assert np.isnan(mean["te_p2"]) and np.isnan(std["te_p2"])
    assert mean["srcl"] == pytest.approx(0.6)


def test_a_single_seed_has_zero_spread():
    mean, std = mean_std([{"a": 3.0}])
    assert (mean["a"], std["a"]) == (3.0, 0.0)


def test_mean_and_sample_std_across_seeds():
    mean, std = mean_std([{"b": float("nan"), "a": 1.0}, {"b": float("nan"), "a": 3.0}])
    assert mean["a"] == 2.0
    assert std["a"] == pytest.approx(np.sqrt(2.0))
    assert np.isnan(mean["b"])
