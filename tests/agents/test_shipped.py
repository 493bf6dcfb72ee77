"""The shipped study opponents: hashes, bit-for-bit regeneration, the server's loader."""

import json

import numpy as np
import pytest

from agents import shipped
from agents.opponent import MANIFEST, QTableOpponent, RandomOpponent, shipped_artefacts
from agents.qtable import layout, load_artefact, save_artefact
from agents.rules import OBJECTIVES, TURNS, next_column
from agents.te import softmax, transfer_entropy


def test_manifest_hashes_match_the_files():
    assert shipped.verify() == []


def test_manifest_lists_three_opponent_types_with_several_seeds_and_their_partners():
    for agent_type in shipped.OPPONENT_TYPES:
        opponents = shipped_artefacts(agent_type)
        assert len(opponents) >= 2
        assert {o.pair for o in opponents} == {f"non_te-{agent_type}"}
        partners = [p for p in shipped_artefacts(role="p1") if p.pair == f"non_te-{agent_type}"]
        assert {p.seed for p in partners} == {o.seed for o in opponents}
        for o in opponents:
            assert o.episodes == 30_000 and o.history == 5
            assert o.metrics["srcl"] is not None


def test_total_size_is_a_few_megabytes():
    total = sum(p.stat().st_size for p in MANIFEST.parent.glob("*.npz"))
    assert total < 4 * 2**20


@pytest.mark.slow
def test_regenerating_from_the_seeds_gives_the_same_bytes(tmp_path):
    manifest = shipped.build(tmp_path)
    shipped_manifest = json.loads(MANIFEST.read_text())
    assert [e["sha256"] for e in manifest["artefacts"]] == [
        e["sha256"] for e in shipped_manifest["artefacts"]
    ]


def test_verify_names_a_tampered_file(tmp_path):
    for path in MANIFEST.parent.iterdir():
        (tmp_path / path.name).write_bytes(path.read_bytes())
    victim = shipped_artefacts("pos_te")[0].file
    (tmp_path / victim).write_bytes(b"not an artefact")
    assert shipped.verify(tmp_path) == [f"{victim}: sha256 differs from the manifest"]


def test_opponent_decision_is_the_softmax_policy_of_its_table():
    info = shipped_artefacts("pos_te")[0]
    opponent = info.load()
    assert opponent.sha256 == info.sha256
    q, meta = load_artefact(info.path)
    lay = layout(meta["history"])
    own, other = (2, 2, 3), (1, 2, 2)  # the opponent's path and the participant's, at turn 2
    h = lay.history
    block = lay.block(q, 1, 2)
    row = block[h.id_of(2, own), h.id_of(2, other)]
    decision = opponent.decide("meet", own, other, np.random.default_rng(0))
    np.testing.assert_allclose(decision.probabilities, softmax(row))
    te, _, _ = transfer_entropy(row, block[h.id_of(2, own)].mean(axis=0))
    assert decision.te == pytest.approx(te)
    assert decision.action in ("left", "straight", "right")


def test_opponent_policies_worked_out_at_load_are_each_states_softmax_and_te():
    """The whole-table policies equal the per-state softmax and TE of agents.te, every
    state of a turn's table (the table worked out at load has its own axis order)."""
    info = shipped_artefacts("neg_te")[0]
    opponent = info.load()
    q, meta = load_artefact(info.path)
    lay = layout(meta["history"])
    for o, t in ((0, 2), (1, 3)):
        block = lay.block(q, o, t)
        marginal = block.sum(axis=1) / lay.history.sizes[t]
        probabilities, te, cdf = opponent._policies[o][t]
        for own in range(block.shape[0]):
            for other in range(block.shape[1]):
                row = block[own, other]
                p = softmax(row)
                np.testing.assert_allclose(probabilities[:, own, other], p, rtol=1e-12)
                expected_te, _, _ = transfer_entropy(row, marginal[own])
                assert te[own, other] == pytest.approx(expected_te, rel=1e-12, abs=1e-15)
                np.testing.assert_allclose(cdf[:, own, other], (p.cumsum() / p.sum())[:2],
                                           rtol=1e-12)  # fmt: skip


@pytest.mark.parametrize("te_marginal", ["all", "flat"])
def test_an_opponent_trained_with_another_marginal_reports_te_as_it_was_trained(
    tmp_path, te_marginal
):
    """An artefact names its TE reading (`corridor train --te-marginal`); the server's TE of a
    decision reads P− the same way: every possible history (5^6) for all, uniform for flat."""
    info = shipped_artefacts("pos_te")[0]
    q, meta = load_artefact(info.path)
    path = tmp_path / "opponent.npz"
    save_artefact(path, q, {**meta, "te_marginal": te_marginal})
    own, other = (2, 2, 3), (1, 2, 2)
    decision = QTableOpponent(path).decide("meet", own, other, np.random.default_rng(0))
    h = layout(meta["history"]).history
    block = layout(meta["history"]).block(q, 1, 2)
    row = block[h.id_of(2, own), h.id_of(2, other)]
    marginal = block[h.id_of(2, own)].sum(axis=0) / 5**6
    expected = transfer_entropy(row, marginal if te_marginal == "all" else np.zeros(3))[0]
    assert decision.te == pytest.approx(expected, rel=1e-12)
    reachable = info.load().decide("meet", own, other, np.random.default_rng(0))
    assert decision.te != pytest.approx(reachable.te)  # the reading made a difference


def test_opponent_samples_from_its_probabilities():
    opponent = shipped_artefacts("non_te")[0].load()
    own, other = (0, 1), (4, 3)
    probabilities = opponent.decide("pass", own, other, np.random.default_rng(0)).probabilities
    rng = np.random.default_rng(1)
    actions = [opponent.decide("pass", own, other, rng).action for _ in range(6000)]
    freq = [actions.count(a) / len(actions) for a in ("left", "straight", "right")]
    np.testing.assert_allclose(freq, probabilities, atol=0.025)


def test_opponent_draws_the_action_rng_choice_would_draw():
    """The action comes from one uniform number, as ``rng.choice(3, p=...)`` makes it: the
    same seed gives the same action as before the policies were worked out at load."""
    opponent = shipped_artefacts("pos_te")[0].load()
    rng = np.random.default_rng(3)
    states = []
    for _ in range(300):  # reachable states at random turns
        turn = int(rng.integers(TURNS))
        paths = [[int(rng.integers(5))] for _seat in range(2)]
        for path in paths:
            for _ in range(turn):
                path.append(next_column(path[-1], int(rng.integers(3))))
        states.append((OBJECTIVES[int(rng.integers(2))], *paths))
    for k, (objective, own, other) in enumerate(states * 4):  # each state with 4 seeds
        decision = opponent.decide(objective, own, other, np.random.default_rng([k, 7]))
        p = np.array(decision.probabilities)
        expected = ("left", "straight", "right")[np.random.default_rng([k, 7]).choice(3, p=p)]
        assert decision.action == expected, (objective, own, other)


@pytest.mark.parametrize(
    ("objective", "own", "other", "message"),
    [
        ("win", (1,), (1,), "unknown objective"),
        ("meet", (1, 2), (1,), "same number of columns"),
        ("meet", (1, 3), (1, 1), "not reachable"),
    ],
)
def test_bad_states_are_refused_clearly(objective, own, other, message):
    for opponent in (shipped_artefacts("neg_te")[0].load(), RandomOpponent()):
        if message == "not reachable" and isinstance(opponent, RandomOpponent):
            continue
        with pytest.raises(ValueError, match=message):
            opponent.decide(objective, own, other, np.random.default_rng(0))
