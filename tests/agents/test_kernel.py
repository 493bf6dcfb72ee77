"""The compiled kernel against the plain reading of the method, and its determinism."""

import numpy as np
import pytest

from agents import kernel
from agents.opponent import shipped_artefacts
from agents.qtable import layout, load_artefact
from agents.selfplay import AgentSpec, TrainConfig, _stream_seed, evaluate, train_runs
from agents.te import LOG2_3
from tests.agents.reference import self_play


def _dense(q_dict, history):
    """A reference dict table laid out as the kernel's flat array."""
    lay = layout(history)
    flat = np.zeros(lay.q_size)
    for (objective, t, own, other), values in q_dict.items():
        lookup = lay.history.lookup[t]
        lay.block(flat, objective, t)[lookup[own], lookup[other]] = values
    return flat


@pytest.mark.parametrize(
    ("p1", "p2", "history", "te_marginal", "sf_walls"),
    [
        ("non_te", "pos_te", 5, "reachable", True),
        ("neg_te", "mixed_te", 2, "reachable", True),
        ("pos_h", "ipk_sf", 5, "reachable", True),
        ("neg_h", "pk_sf", 4, "reachable", True),  # n = 4: whole paths, as n = 5
        ("pos_te", "pure_sf", 1, "reachable", True),
        ("random", "ipk_sf", 3, "reachable", True),
        ("pos_te", "neg_te", 3, "flat", True),
        ("neg_te", "pos_te", 2, "all", True),  # P− over all 5^3 windows, summed one by one
        ("non_te", "ipk_sf", 2, "reachable", False),  # predictions through the walls
        ("pure_sf", "pos_te", 2, "all", False),
    ],
)
def test_kernel_matches_the_reference_reading(p1, p2, history, te_marginal, sf_walls):
    """Same trajectories, tables and logged TE, H(P+), H(P−), in training and in evaluation."""
    episodes, eval_episodes = 600, 200
    config = TrainConfig(episodes=episodes, eval_episodes=eval_episodes, history=history,
                         epsilon_horizon=300, te_marginal=te_marginal,
                         sf_walls=sf_walls)  # fmt: skip
    seats = (AgentSpec(p1), AgentSpec(p2))
    [run] = train_runs([seats], [3], config)
    q_ref, training, evaluation = self_play(
        [s.kind for s in seats], [s.bonus for s in seats], [s.effective_phi for s in seats],
        _stream_seed(3), episodes, eval_episodes, horizon=300, history=history,
        marginal=te_marginal, sf_walls=sf_walls,
    )  # fmt: skip
    for ours, ref in ((run.training, training), (run.evaluation, evaluation)):
        assert [tuple(o) for o in ours.objective] == ref.objective
        assert list(ours.met.astype(bool)) == ref.met
        for name in ("te", "h_plus", "h_minus"):
            np.testing.assert_allclose(getattr(ours, name), getattr(ref, name), atol=2e-6)
    for seat in range(2):
        np.testing.assert_allclose(run.q[seat], _dense(q_ref[seat], history), rtol=0, atol=1e-9)
        if seats[seat].kind == kernel.LEARNER:
            assert np.count_nonzero(run.q[seat]) > 50  # it did learn something
            assert np.ptp(run.evaluation.te[:, seat]) > 0.1  # TE varies: the check has teeth


def test_results_do_not_depend_on_chunking_or_batch_company():
    pair = (AgentSpec("non_te"), AgentSpec("pos_te"))
    alone = train_runs([pair], [5], TrainConfig(episodes=3000, eval_episodes=200, chunk=3000))[0]
    batch = train_runs(
        [(AgentSpec("neg_te"), AgentSpec("neg_te")), pair],
        [1, 5],
        TrainConfig(episodes=3000, eval_episodes=200, chunk=128),
    )[1]
    np.testing.assert_array_equal(alone.q, batch.q)
    np.testing.assert_array_equal(alone.evaluation.objective, batch.evaluation.objective)


def test_different_seeds_learn_different_tables():
    pair = (AgentSpec("non_te"), AgentSpec("non_te"))
    a, b = train_runs([pair, pair], [0, 1], TrainConfig(episodes=500, eval_episodes=10))
    assert not np.array_equal(a.q, b.q)


def test_evaluation_does_not_learn():
    pair = (AgentSpec("non_te"), AgentSpec("pos_te"))
    [run] = train_runs([pair], [0], TrainConfig(episodes=500, eval_episodes=10))
    tables = run.q[None].copy()
    evaluate([pair], tables, [9], 300)
    np.testing.assert_array_equal(tables[0], run.q)


def test_random_play_in_the_kernel_meets_one_round_in_five():
    pair = (AgentSpec("random"), AgentSpec("random"))
    [logs] = evaluate([pair], np.zeros((1, 2, layout(5).q_size)), [0], 40_000)
    assert logs.met.mean() == pytest.approx(0.2, abs=0.01)  # 5 SE


def test_the_literal_marginal_keeps_every_trained_agents_h_minus_at_log2_3():
    """The paper's Appendix E: H(P−) "is always at its maximum (i.e., 1.585)". With margin_Q's m
    read as every possible history (5^6), it is, to 1e-4 bits, for each of the 18 shipped agents
    (fully trained, both seats) in every evaluation round, and TE is log2 3 − H(P+); with SPEC's
    reachable m it is not (so the check has teeth)."""
    runs = {}
    for info in [*shipped_artefacts(role="p1"), *shipped_artefacts(role="p2")]:
        runs.setdefault((info.pair, info.seed), {})[info.role] = info
    keys = sorted(runs)
    assert len(keys) == 9
    seats = [tuple(AgentSpec(runs[k][role].agent_type) for role in ("p1", "p2")) for k in keys]
    tables = np.stack([[load_artefact(runs[k][role].path)[0] for role in ("p1", "p2")]
                       for k in keys])  # fmt: skip
    seeds = [seed for _, seed in keys]
    for logs in evaluate(seats, tables, seeds, 1000, te_marginal="all"):
        np.testing.assert_allclose(logs.h_minus, LOG2_3, atol=1e-4)
        np.testing.assert_allclose(logs.te, LOG2_3 - logs.h_plus, atol=1e-4)
        assert logs.h_plus.mean() < LOG2_3 - 0.1  # trained: P+ is far from uniform
    reachable = evaluate(seats, tables, seeds, 1000, te_marginal="reachable")
    assert min(logs.h_minus.mean() for logs in reachable) < LOG2_3 - 0.1
