"""r_TE on toy Q-networks whose marginal is known in closed form."""

import jax.numpy as jnp
import numpy as np
import pytest

from agents.deep.observation import ObservationSplit
from agents.deep.te import entropy, te_reward, with_others

# Observations (ego e, other s); Q(o) = (s, 0, 0): only the first action's value reads s.
OTHERS = jnp.array([1])


def q_reads_others(rows):
    return jnp.stack([rows[:, 1], jnp.zeros(len(rows)), jnp.zeros(len(rows))], axis=1)


def softmax_row(s, temperature=1.0):
    z = np.exp(np.array([s, 0.0, 0.0]) / temperature)
    return z / z.sum()


def h(p):
    return -sum(x * np.log(x) for x in p)


@pytest.mark.parametrize("temperature", [1.0, 0.5, 3.0])
def test_marginal_averages_the_action_distributions_over_the_samples(temperature):
    # Samples s ∈ {0, 2} in equal parts: π̂ = (softmax(0) + softmax(2)) / 2. Averaging the
    # Q-values instead would give softmax(1), and keeping the observation's own s softmax(5).
    observation = jnp.array([0.3, 5.0])
    samples = jnp.array([[0.0], [2.0]] * 16)
    reading = te_reward(q_reads_others, observation, samples, OTHERS, temperature)
    marginal = (softmax_row(0.0, temperature) + softmax_row(2.0, temperature)) / 2
    np.testing.assert_allclose(reading.marginal, marginal, rtol=1e-5)
    np.testing.assert_allclose(reading.q_values, [5.0, 0.0, 0.0])
    expected = (h(marginal) - h(softmax_row(5.0, temperature))) / np.log(3)
    assert float(reading.r_te) == pytest.approx(expected, rel=1e-5)


def test_te_is_zero_when_the_network_ignores_the_others():
    # The ego's part alone sets the Q-values: every sample gives the same distribution.
    def q_reads_ego(rows):
        return jnp.stack([3 * rows[:, 0], -rows[:, 0], jnp.zeros(len(rows))], axis=1)

    rng = np.random.default_rng(0)
    for observation in rng.normal(size=(5, 2)):
        samples = rng.normal(size=(32, 1)) * 10
        reading = te_reward(q_reads_ego, jnp.array(observation), samples, OTHERS)
        assert float(reading.r_te) == pytest.approx(0.0, abs=1e-6)


def test_te_is_negative_when_the_others_make_the_policy_surer():
    # At s = 0 the policy is uniform (H = log 3); samples far from 0 give sure policies, whose
    # average is less uniform: H(π̂) < H(π(o)), so r_TE < 0, and r_TE ≥ −1 by normalisation.
    reading = te_reward(q_reads_others, jnp.array([0.0, 0.0]), jnp.full((8, 1), 40.0), OTHERS)
    assert -1.0 <= float(reading.r_te) < -0.9


def test_with_others_replaces_only_the_others_part():
    observation = jnp.arange(6.0)
    rows = with_others(observation, jnp.array([[10.0, 11.0], [20.0, 21.0]]), jnp.array([2, 5]))
    np.testing.assert_array_equal(rows, [[0, 1, 10, 3, 4, 11], [0, 1, 20, 3, 4, 21]])


def test_entropy_takes_0_log_0_as_0():
    assert float(entropy(jnp.array([1.0, 0.0, 0.0]))) == 0.0
    assert float(entropy(jnp.array([0.5, 0.5]))) == pytest.approx(np.log(2))


def test_split_of_vehicle_rows_and_its_checks():
    split = ObservationSplit.leading_rows((5, 5))
    assert split.size == 25 and split.others == tuple(range(5, 25))
    np.testing.assert_array_equal(split.others_of(np.arange(25.0)), np.arange(5.0, 25.0))
    with pytest.raises(ValueError, match="empty"):
        ObservationSplit.leading_rows((1, 5))
    with pytest.raises(ValueError, match="lie in"):
        ObservationSplit(4, (1, 4))
