"""ShootingNLP: the multi-start SLSQP baseline, against closed forms."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd.methods.shooting import ShootingNLP


def _outside_unit_ball(anchor):
    """min ‖x - a‖² s.t. ‖x‖ >= 1, a inside the ball: x* = a / ‖a‖, J* = (1 - ‖a‖)²."""
    a = jnp.asarray(anchor, jnp.float32)
    return ebmbd.Problem(
        cost=lambda x: jnp.sum((x - a) ** 2),
        constraint=lambda x: jnp.sqrt(jnp.sum(x**2) + 1e-12) - 1.0,
        dim=len(anchor),
    )


@pytest.mark.parametrize("scale", [1.0, 1000.0])
def test_reaches_the_closed_form_minimiser_whatever_the_cost_units(scale):
    anchor = np.array([0.3, -0.2, 0.1])
    base = _outside_unit_ball(anchor)
    problem = ebmbd.Problem(cost=lambda x: scale * base.cost(x), constraint=base.constraint, dim=3)
    res = ShootingNLP(starts=3).solve(problem, seed=0)
    expected = anchor / np.linalg.norm(anchor)
    assert res.feasible
    np.testing.assert_allclose(res.x, expected, atol=2e-3)
    np.testing.assert_allclose(res.cost, scale * (1 - np.linalg.norm(anchor)) ** 2, rtol=1e-2)
    assert res.margin >= 0


def test_batch_has_a_seed_axis_and_the_feasible_best_start_wins():
    problem = _outside_unit_ball([0.5, 0.0])
    res = ShootingNLP(starts=2).solve_batch(problem, [0, 1])
    assert res.cost.shape == (2,) and res.x.shape == (2, 2)
    assert np.all(res.feasible)
    np.testing.assert_allclose(res.cost, 0.25, rtol=1e-2)


def test_warm_start_is_used_and_checked():
    problem = _outside_unit_ball([0.5, 0.0])
    calls = []

    def init(p, seed):
        calls.append(seed)
        return np.array([1.0, 0.0])

    res = ShootingNLP(starts=1, init=init).solve(problem, seed=7)
    assert calls == [7] and res.feasible
    with pytest.raises(ValueError, match="shape"):
        ShootingNLP(starts=1, init=lambda p, s: np.zeros(3)).solve(problem, seed=0)


def test_bad_arguments_and_non_differentiable_problems_are_named():
    with pytest.raises(ValueError, match="starts"):
        ShootingNLP(starts=0)
    with pytest.raises(ValueError, match="init"):
        ShootingNLP(init="eb-mbd")

    class HostProblem:
        decision_shape = (2,)

        def evaluate(self, y):
            import jax

            out = jax.ShapeDtypeStruct((y.shape[0],), y.dtype)
            cost = jax.pure_callback(lambda v: np.sum(np.asarray(v) ** 2, -1), out, y)
            return ebmbd.problems.Evaluation(cost, jnp.zeros((y.shape[0], 0), y.dtype))

        def outputs(self, y):
            return {"x": y}

    with pytest.raises(TypeError, match="differentiable JAX"):
        ShootingNLP().solve(HostProblem())
