"""Vector constraints g(x) in R^K: both aggregations of the barrier, the 2D per-circle option."""

import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd.barriers import barrier_cost
from ebmbd.envs import obstacles2d


def test_min_and_sum_aggregation_values():
    cons = jnp.asarray([[0.5, 1.0], [0.2, -0.1], [2.0, 3.0]], jnp.float32)
    c, mu = 0.2, 2.0
    b_min = np.asarray(barrier_cost(cons, c, mu, "min"))
    b_sum = np.asarray(barrier_cost(cons, c, mu, "sum"))
    np.testing.assert_allclose(b_min[[0, 2]], [-mu * np.log(0.7), -mu * np.log(2.2)], rtol=1e-6)
    np.testing.assert_allclose(
        b_sum[[0, 2]], [-mu * (np.log(0.7) + np.log(1.2)), -mu * (np.log(2.2) + np.log(3.2))], rtol=1e-6
    )
    # the second sample has an entry at g + c = 0.1 > 0: alive in both; a dead entry kills it in both
    assert np.isfinite(b_min[1]) and np.isfinite(b_sum[1])
    dead = barrier_cost(cons, 0.05, mu, "min"), barrier_cost(cons, 0.05, mu, "sum")
    assert np.isinf(np.asarray(dead[0])[1]) and np.isinf(np.asarray(dead[1])[1])


def test_obstacles2d_vector_option_keeps_the_scalar_default():
    scalar = obstacles2d.problem()
    vector = obstacles2d.problem(vector_constraint=True)
    assert scalar.num_constraints == 1
    assert vector.num_constraints == 48
    y = np.random.default_rng(0).normal(size=(16, 70, 2)).astype(np.float32)
    es, ev = scalar.evaluate(jnp.asarray(y)), vector.evaluate(jnp.asarray(y))
    assert ev.constraints.shape == (16, 48)
    np.testing.assert_allclose(
        np.asarray(es.constraints)[:, 0], np.asarray(ev.constraints).min(axis=1), atol=1e-6
    )
    np.testing.assert_allclose(es.cost, ev.cost, rtol=1e-6)


def test_vector_option_rejects_non_bool():
    with pytest.raises(TypeError):
        obstacles2d.problem(vector_constraint="yes")


@pytest.mark.parametrize("aggregation", ["min", pytest.param("sum", marks=pytest.mark.slow)])
def test_adaptive_barrier_solves_the_vector_2d_task(aggregation):
    p = obstacles2d.problem(horizon=15, target=(1.0, 0.0), vector_constraint=True)
    m = ebmbd.EBMBD(
        num_samples=32, num_steps=15, temperature=0.01, barrier=ebmbd.AdaptiveBarrier(aggregation=aggregation)
    )
    res = ebmbd.solve_batch(p, m, seeds=range(2))
    ev = p.evaluate(jnp.asarray(res.decision))
    np.testing.assert_allclose(res.margin, np.asarray(ev.constraints).min(axis=1), atol=1e-6)
    assert np.array_equal(res.feasible, np.asarray(ev.constraints).min(axis=1) >= 0)
    np.testing.assert_allclose(res.cost, np.asarray(ev.cost), rtol=1e-5)
    assert np.all(res.history.offset[:, -1] == 0.0)


def test_min_aggregation_on_vector_equals_scalar_problem():
    """Same seeds, same method: the min barrier sees identical numbers on both forms."""
    centres = jnp.asarray([[1.0, 0.0], [0.0, 1.2], [1.5, 1.5]])

    def dists(x):
        return jnp.linalg.norm(x[None] - centres, axis=1) - 0.5

    cost = lambda x: 100.0 * jnp.sum((x - 1.0) ** 2)  # noqa: E731
    vec = ebmbd.Problem(cost=cost, constraint=dists, dim=2)
    sca = ebmbd.Problem(cost=cost, constraint=lambda x: jnp.min(dists(x)), dim=2)
    m = ebmbd.EBMBD(num_samples=64, num_steps=25, temperature=0.01, barrier=ebmbd.AdaptiveBarrier())
    a, b = ebmbd.solve_batch(sca, m, seeds=range(4)), ebmbd.solve_batch(vec, m, seeds=range(4))
    np.testing.assert_allclose(a.x, b.x, atol=1e-6)
    assert np.all(a.feasible) and np.array_equal(a.feasible, b.feasible)
    s = ebmbd.solve_batch(
        vec,
        ebmbd.EBMBD(
            num_samples=64, num_steps=25, temperature=0.01, barrier=ebmbd.AdaptiveBarrier(aggregation="sum")
        ),
        seeds=range(4),
    )
    assert np.all(s.feasible)


def test_random_field_vector_constraint():
    from ebmbd.envs import random_field

    p = random_field.problem(seed=1, vector_constraint=True)
    assert p.num_constraints == 30
    u = random_field.problem(seed=1, dynamics="unicycle", vector_constraint=True)
    assert u.num_constraints == 30
