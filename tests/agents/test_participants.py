"""Minds for the participant's seat: the matched partner, seeding, reaction times, surveys."""

from __future__ import annotations

import numpy as np
import pytest

from agents.opponent import shipped_artefacts
from agents.participants import POLICIES, Timing, Turn, partner_of, survey_answers
from agents.rules import ACTIONS


@pytest.mark.parametrize("opponent", shipped_artefacts(), ids=lambda i: i.file)
def test_the_matched_partner_is_the_p1_trained_with_that_opponent(opponent):
    partner = partner_of(opponent.sha256)
    assert (partner.role, partner.agent_type) == ("p1", "non_te")
    assert (partner.pair, partner.seed) == (opponent.pair, opponent.seed)


def test_an_unknown_opponent_has_no_partner():
    with pytest.raises(LookupError, match="not a shipped artefact"):
        partner_of("0" * 64)


@pytest.mark.parametrize("name", list(POLICIES))
def test_every_policy_plays_legal_moves_and_is_seeded(name):
    policy = POLICIES[name]
    sha = shipped_artefacts("pos_te")[0].sha256
    turns = [Turn("meet", [2, 3], [1, 1], sha), Turn("pass", [0], [4], sha)]
    first = [policy.choose(t, np.random.default_rng(5)) for t in turns for _ in range(20)]
    again = [policy.choose(t, np.random.default_rng(5)) for t in turns for _ in range(20)]
    assert first == again and set(first) <= set(ACTIONS)


def test_the_matched_policy_plays_the_partner_of_the_opponent_faced():
    """Same state, same draws: the co-trained partners of different opponents differ somewhere."""
    choose = POLICIES["non_te"].choose
    shas = [i.sha256 for i in shipped_artefacts() if i.seed == 0]
    rng = np.random.default_rng(0)
    states = [Turn("meet", [int(rng.integers(5))], [int(rng.integers(5))]) for _ in range(50)]
    plays = {
        sha: [choose(Turn(t.objective, t.own_path, t.other_path, sha), np.random.default_rng(i))
              for i, t in enumerate(states)]
        for sha in shas
    }  # fmt: skip
    assert len({tuple(p) for p in plays.values()}) > 1


def test_reaction_times_are_ex_gaussian():
    timing = Timing(mu_ms=450, sigma_ms=80, tau_ms=250)
    rng = np.random.default_rng(1)
    draws = np.array([timing.reaction_ms(rng) for _ in range(20_000)])
    assert abs(draws.mean() - 700) < 10  # mu + tau
    assert abs(draws.std() - np.hypot(80, 250)) < 10  # sqrt(sigma² + tau²)
    assert draws.min() >= 100


def test_survey_answers_rise_with_how_the_block_went():
    items = ["a", "b", "c", "d", "e"]
    rng = np.random.default_rng(2)
    good = [np.mean(list(survey_answers(items, 0.9, 0.0, rng).values())) for _ in range(200)]
    bad = [np.mean(list(survey_answers(items, 0.1, 0.0, rng).values())) for _ in range(200)]
    assert np.mean(good) > np.mean(bad) + 1
    assert all(1 <= v <= 5 for v in survey_answers(items, 1.0, 3.0, rng).values())


@pytest.mark.parametrize("agent_type", ["pos_te", "neg_te"])
def test_typed_policies_play_the_p1_agent_of_their_type_against_the_opponent_faced(agent_type):
    from agents.p1_types import p1_policy

    opponent = shipped_artefacts("neg_te")[1]
    agent = p1_policy(agent_type, opponent.sha256)
    assert agent.agent_type == agent_type and agent.meta["opponent_sha256"] == opponent.sha256
    rng = np.random.default_rng(3)
    for _ in range(30):
        turn = Turn(("meet", "pass")[int(rng.integers(2))], [int(rng.integers(5))],
                    [int(rng.integers(5))], opponent.sha256)  # fmt: skip
        seed = int(rng.integers(1000))
        got = POLICIES[agent_type].choose(turn, np.random.default_rng(seed))
        want = agent.decide(turn.objective, turn.own_path, turn.other_path,
                            np.random.default_rng(seed)).action  # fmt: skip
        assert got == want
    assert POLICIES[agent_type].needs_opponent
