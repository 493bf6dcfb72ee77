"""r_TE of a Q-network: the Monte-Carlo marginal of `eq:Monte-Carlo-estimation` (§6.1).

The policy is the softmax of the Q-values at a temperature (1 in the paper's reading). The
policy without the others' part, π(a | o\\s), is estimated by putting N samples s⁽ⁱ⁾ of the
others' part into the observation and averaging the N action distributions; then

    r_TE = (H(π(a | o\\s)) − H(π(a | o))) / log |A|,

which lies in [−1, 1] and is 0 wherever the policy does not look at the others.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

QFunction = Callable[[jax.Array], jax.Array]  # (n, observation size) -> (n, |A|)


def policy(q_values: jax.Array, temperature: float = 1.0) -> jax.Array:
    return jax.nn.softmax(q_values / temperature, axis=-1)


def entropy(p: jax.Array) -> jax.Array:
    """Shannon entropy in nats along the last axis (0 log 0 = 0)."""
    return -jnp.sum(jnp.where(p > 0, p * jnp.log(jnp.where(p > 0, p, 1.0)), 0.0), axis=-1)


def with_others(observation: jax.Array, samples: jax.Array, others: jax.Array) -> jax.Array:
    """N copies of ``observation`` whose others' part (indices ``others``) is each sample's."""
    copies = jnp.broadcast_to(observation, (samples.shape[0], observation.shape[-1]))
    return copies.at[:, others].set(samples)


class TEReading(NamedTuple):
    """What one forward pass of N + 1 rows gives at an observation."""

    r_te: jax.Array  # (H(π̂(a | o\\s)) − H(π(a | o))) / log |A|
    q_values: jax.Array  # Q(o, ·), for acting
    marginal: jax.Array  # π̂(a | o\\s) = (1/N) Σᵢ π(a | o\\s, s⁽ⁱ⁾): distributions averaged


def te_reward(q: QFunction, observation, samples, others, temperature: float = 1.0) -> TEReading:
    """r_TE at ``observation``, the others' part replaced by each of ``samples`` in turn."""
    rows = jnp.concatenate([observation[None], with_others(observation, samples, others)])
    q_values = q(rows)
    p = policy(q_values, temperature)
    marginal = p[1:].mean(axis=0)
    r_te = (entropy(marginal) - entropy(p[0])) / jnp.log(q_values.shape[-1])
    return TEReading(r_te, q_values[0], marginal)
