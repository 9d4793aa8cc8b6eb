"""The default EB-MBD's options: the spread temperature and the output rules, in closed form."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd.methods.mbd import spread_weights


def test_spread_weights_closed_form():
    # J = (3, 1, 2, dead); J_min = 1, median of (3, 1, 2) = 2, spread 1: w ∝ exp(-(J - 1) / λ)
    cost = jnp.array([3.0, 1.0, 2.0, 0.0])
    valid = jnp.array([True, True, True, False])
    w = np.asarray(spread_weights(cost, jnp.zeros(4), valid, 0.5, 0.5))
    expect = np.exp(-np.array([2.0, 0.0, 1.0]) / 0.5)
    np.testing.assert_allclose(w[:3], expect / expect.sum(), rtol=1e-6)
    assert w[3] == 0.0


@pytest.mark.parametrize("a, b", [(10.0, 0.0), (0.1, 0.0), (1.0, 1e3), (7.0, -5.0)])
def test_spread_weights_invariant_to_affine_cost(a, b):
    rng = np.random.default_rng(0)
    cost = rng.gamma(2.0, 3.0, 64).astype(np.float32)
    extra = -rng.uniform(0, 3, 64).astype(np.float32)  # the barrier term, unchanged by the cost's units
    valid = rng.uniform(size=64) > 0.2
    for q in (0.1, 0.5):
        w0 = spread_weights(jnp.asarray(cost), jnp.asarray(extra), jnp.asarray(valid), q, 0.05)
        w1 = spread_weights(jnp.asarray(a * cost + b), jnp.asarray(extra), jnp.asarray(valid), q, 0.05)
        np.testing.assert_allclose(np.asarray(w0), np.asarray(w1), atol=1e-5)


def test_spread_weights_equal_costs_and_nothing_valid():
    w = np.asarray(spread_weights(jnp.full(4, 5.0), jnp.zeros(4), jnp.ones(4, bool), 0.5, 0.05))
    np.testing.assert_allclose(w, 0.25)
    w = np.asarray(spread_weights(jnp.arange(4.0), jnp.zeros(4), jnp.zeros(4, bool), 0.5, 0.05))
    np.testing.assert_allclose(w, 0.25)


def test_spread_options_are_validated():
    with pytest.raises(ValueError, match="spread_quantile"):
        ebmbd.EBMBD(temperature="spread", spread_quantile=0.0)
    with pytest.raises(ValueError, match="spread_lambda"):
        ebmbd.EBMBD(temperature="spread", spread_lambda=-1.0)
