import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd.barriers import aggregate_margin, barrier_cost
from ebmbd.diffusion import noise_schedule, progress, step_alpha_bar


def test_noise_schedule_is_linear_beta_with_cumulative_alpha_bar():
    sched = noise_schedule(100, 1e-4, 1e-2)
    np.testing.assert_allclose(sched.betas[0], 1e-4, rtol=1e-6)
    np.testing.assert_allclose(sched.betas[-1], 1e-2, rtol=1e-6)
    np.testing.assert_allclose(np.diff(sched.betas), (1e-2 - 1e-4) / 99, rtol=1e-4)
    np.testing.assert_allclose(sched.alpha_bars, np.cumprod(1 - np.asarray(sched.betas)), rtol=1e-6)


def test_first_reverse_step_uses_the_noisiest_level_and_last_the_cleanest():
    sched = noise_schedule(10, 1e-4, 1e-2)
    assert float(step_alpha_bar(sched, 0)) == pytest.approx(float(sched.alpha_bars[-1]))
    assert float(step_alpha_bar(sched, 9)) == pytest.approx(1 - 1e-4)


def test_offset_runs_from_c_max_to_exactly_zero_and_decreases():
    b = ebmbd.EmergingBarrier(c_max=0.8, kappa=0.31, mu=1.0)
    offsets = np.array([float(b.offset(k, 100)) for k in range(100)])
    assert offsets[0] == pytest.approx(0.8)
    assert offsets[-1] == 0.0
    assert np.all(np.diff(offsets) <= 0)
    # c = c_max (1 - p^kappa) with p = k / (S - 1)
    p = np.arange(100) / 99
    np.testing.assert_allclose(offsets, 0.8 * (1 - p**0.31), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("kappa", [0.05, 1.0, 10.0])
def test_kappa_trades_early_against_late_emergence(kappa):
    b = ebmbd.EmergingBarrier(c_max=1.0, kappa=kappa)
    half = float(b.offset(50, 101))
    # at half-way, c = 1 - 0.5^kappa: small kappa has tightened most of the way, large barely
    assert half == pytest.approx(1 - 0.5**kappa, rel=1e-5)


def test_hardness_constant_or_linear_decay():
    const = ebmbd.EmergingBarrier(mu=2.0)
    assert float(const.hardness(0, 10)) == float(const.hardness(9, 10)) == 2.0
    decay = ebmbd.EmergingBarrier(mu=2.0, mu_final=0.5)
    assert float(decay.hardness(0, 10)) == pytest.approx(2.0)
    assert float(decay.hardness(9, 10)) == pytest.approx(0.5)
    assert float(decay.hardness(3, 10)) == pytest.approx(2.0 - 1.5 * 3 / 9)


def test_progress_endpoints():
    assert float(progress(0, 50)) == 0.0
    assert float(progress(49, 50)) == 1.0
    # one step is both the first and the last: progress 1, so offsets reach 0 (c_0 = 0)
    assert float(progress(0, 1)) == 1.0


def test_barrier_value_inside_at_and_beyond_the_boundary():
    cons = jnp.array([[0.5], [0.0], [-0.1], [-0.3]])
    b = np.asarray(barrier_cost(cons, offset=0.2, hardness=2.0))
    assert b[0] == pytest.approx(-2.0 * np.log(0.7))
    assert b[1] == pytest.approx(-2.0 * np.log(0.2))
    assert b[2] == pytest.approx(-2.0 * np.log(0.1), rel=1e-5)
    assert np.isinf(b[3]) and b[3] > 0  # g + c < 0: dead
    at = np.asarray(barrier_cost(jnp.array([[-0.2]]), offset=0.2, hardness=1.0))
    assert np.isinf(at[0])  # exactly on the relaxed boundary: -log(0) = +inf


def test_sum_aggregation_adds_per_entry_barriers():
    cons = jnp.array([[0.5, 1.0], [0.5, -2.0]])
    b = np.asarray(barrier_cost(cons, offset=0.0, hardness=1.0, aggregation="sum"))
    assert b[0] == pytest.approx(-(np.log(0.5) + np.log(1.0)))
    assert np.isinf(b[1])
    m = np.asarray(barrier_cost(cons, offset=0.0, hardness=1.0, aggregation="min"))
    assert m[0] == pytest.approx(-np.log(0.5))


def test_margin_of_unconstrained_problem_is_infinite():
    assert np.isinf(np.asarray(aggregate_margin(jnp.zeros((3, 0))))).all()
