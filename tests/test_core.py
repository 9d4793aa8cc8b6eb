"""The Monte-Carlo machinery against closed forms, the output rule, determinism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd.methods.mbd import MBDState, masked_softmax
from ebmbd.result import STATUS_FALLBACK_SAMPLE, STATUS_INFEASIBLE, STATUS_ITERATE


@pytest.mark.parametrize("noise", ebmbd.noise.GENERATORS)
def test_weighted_mean_matches_gaussian_posterior_for_quadratic_cost(noise):
    """For J = ½(x-a)ᵀA(x-a) and samples ~ N(m, σ²I), the softmax(-J/λ) mean → the posterior mean."""
    dim = 3
    a = jnp.array([0.4, -0.3, 0.2])
    A = jnp.diag(jnp.array([1.0, 2.0, 4.0]))
    lam = 0.5
    problem = ebmbd.Problem(cost=lambda x: 0.5 * (x - a) @ A @ (x - a), constraint=None, dim=dim)
    method = ebmbd.MBD(num_samples=400_000, num_steps=10, temperature=lam, noise=noise)
    k = 3
    x = jnp.array([0.3, 0.1, -0.2])
    state = MBDState(x)
    samples = method.sample(state, k, jax.random.PRNGKey(0), (dim,))
    ab = float(ebmbd.diffusion.step_alpha_bar(method.schedule, k))
    sigma2 = 1 / ab - 1
    # the samples have the documented centre and variance
    np.testing.assert_allclose(samples.mean(0), x / np.sqrt(ab), atol=4 * np.sqrt(sigma2 / 4e5))
    np.testing.assert_allclose(samples.var(0), sigma2, rtol=0.02)

    ev = problem.evaluate(samples)
    new = method.update(state, k, samples, ev, problem)
    mc_mean = np.asarray(new.x) / np.sqrt(ab)  # update is x_{s-1} = √ᾱ_{s-1} · weighted mean
    m = np.asarray(x) / np.sqrt(ab)
    prec = np.asarray(A) / lam + np.eye(dim) / sigma2
    exact = np.linalg.solve(prec, np.asarray(A) @ np.asarray(a) / lam + m / sigma2)
    post_sd = np.sqrt(np.diag(np.linalg.inv(prec)))
    # importance-sampling error of a self-normalised mean; generous 6-sigma-ish bound
    np.testing.assert_allclose(mc_mean, exact, atol=float(6 * post_sd.max() / np.sqrt(4e5) * 10))
    assert np.abs(mc_mean - exact).max() < 0.1 * np.abs(exact - m).max()


def test_masked_softmax_zero_weight_for_dead_and_uniform_fallback():
    logits = jnp.array([1.0, 5.0, 3.0, -2.0])
    alive = jnp.array([True, False, True, False])
    w = np.asarray(masked_softmax(logits, alive))
    assert w[1] == 0.0 and w[3] == 0.0
    np.testing.assert_allclose(w[[0, 2]], np.exp([1.0, 3.0]) / np.exp([1.0, 3.0]).sum(), rtol=1e-6)
    w_dead = np.asarray(masked_softmax(logits, jnp.zeros(4, bool)))
    np.testing.assert_allclose(w_dead, 0.25)


def test_masked_softmax_stable_for_costs_from_1e_minus6_to_1e9():
    costs = jnp.array([1e-6, 1e-3, 1.0, 1e3, 1e6, 1e9])
    w = np.asarray(masked_softmax(-costs / 0.01, jnp.ones(6, bool)))
    assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1.0)
    assert w[0] > w[1] > 0 and w[-1] == 0.0


def _ring_problem():
    """min ‖x‖² outside the unit disk: the feasible set is non-convex and the mean falls in the hole."""
    return ebmbd.Problem(cost=lambda x: jnp.sum(x**2), constraint=lambda x: jnp.sum(x**2) - 1.0, dim=2)


def _annulus_problem():
    """A thin ring 0.9 <= ‖x‖ <= 1.1: the mean of ring samples falls in the hole."""
    return ebmbd.Problem(
        cost=lambda x: 1e-3 * x[0],
        constraint=lambda x: jnp.stack([jnp.linalg.norm(x) - 0.9, 1.1 - jnp.linalg.norm(x)]),
        dim=2,
    )


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_output_rule_returns_a_feasible_sample_when_the_mean_is_infeasible(seed):
    problem = _annulus_problem()
    # two wide steps, nearly flat weights: the final iterate is the centroid of ring samples
    method = ebmbd.MBD(num_samples=400, num_steps=2, temperature=1e3, beta_start=0.5, beta_end=0.6)
    res = ebmbd.solve(problem, method, seed=seed)
    assert not res.iterate_feasible
    assert res.status == STATUS_FALLBACK_SAMPLE
    assert res.feasible and res.margin >= 0
    r = float(np.linalg.norm(res.x))
    assert res.margin == pytest.approx(min(r - 0.9, 1.1 - r), abs=1e-5)
    assert res.cost == pytest.approx(1e-3 * float(res.x[0]), rel=1e-4, abs=1e-9)
    assert "best feasible sample" in res.message


def test_iterate_returned_when_feasible():
    problem = ebmbd.Problem(cost=lambda x: jnp.sum((x - 2.0) ** 2), constraint=lambda x: x[0] + 5.0, dim=2)
    res = ebmbd.solve(problem, ebmbd.MBD(num_samples=100, num_steps=20, temperature=0.1), seed=0)
    assert res.status == STATUS_ITERATE and res.feasible and res.iterate_feasible
    np.testing.assert_allclose(res.x, [2.0, 2.0], atol=0.3)


def test_all_dead_problem_returns_infeasible_without_nan():
    problem = ebmbd.Problem(cost=lambda x: jnp.sum(x**2), constraint=lambda x: -1.0 - jnp.sum(x**2), dim=2)
    res = ebmbd.solve(problem, ebmbd.MBD(num_samples=32, num_steps=15), seed=0)
    assert res.status == STATUS_INFEASIBLE and not res.feasible
    assert res.dead_steps == 15 and np.all(res.history.alive_fraction == 0)
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.cost)
    assert "dead in 15 of 15 steps" in res.message


def test_nan_samples_are_dead_and_reported():
    # cost is NaN on half of the space; those samples must get zero weight and be counted
    problem = ebmbd.Problem(
        cost=lambda x: jnp.where(jnp.sin(37.0 * x[0]) > 0.5, jnp.nan, jnp.sum((x + 1.0) ** 2)),
        constraint=None,
        dim=2,
    )
    res = ebmbd.solve(problem, ebmbd.MBD(num_samples=64, num_steps=20, temperature=0.1), seed=0)
    assert res.nan_count > 0 and np.all(res.history.nan_fraction >= 0)
    assert res.history.nan_fraction.max() > 0
    assert "NaN" in res.message
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.cost)


def test_same_seed_same_result_and_different_seed_differs():
    problem = _ring_problem()
    method = ebmbd.EBMBD(num_samples=64, num_steps=20, barrier=ebmbd.EmergingBarrier(1.0, 1.0, 0.1))
    a = ebmbd.solve(problem, method, seed=3)
    b = ebmbd.solve(problem, method, seed=3)
    c = ebmbd.solve(problem, method, seed=4)
    assert np.array_equal(a.x, b.x) and a.cost == b.cost
    assert not np.array_equal(a.x, c.x)


def test_solve_batch_matches_individual_solves():
    problem = _ring_problem()
    method = ebmbd.MBD(num_samples=64, num_steps=20, temperature=0.5)
    batch = ebmbd.solve_batch(problem, method, seeds=[0, 5])
    single = ebmbd.solve(problem, method, seed=5)
    np.testing.assert_allclose(batch.x[1], single.x, rtol=1e-5, atol=1e-6)
    assert batch[1].feasible == single.feasible
    assert batch.history.alive_fraction.shape == (2, 20)
    assert len(batch.message) == 2


def test_history_has_one_entry_per_step_and_records_schedule():
    problem = _ring_problem()
    barrier = ebmbd.EmergingBarrier(c_max=0.5, kappa=1.0, mu=0.1)
    res = ebmbd.solve(problem, ebmbd.EBMBD(num_samples=32, num_steps=12, barrier=barrier), seed=0)
    h = res.history
    for f in ("alive_fraction", "feasible_fraction", "best_cost", "mean_cost", "offset", "hardness"):
        assert getattr(h, f).shape == (12,)
    np.testing.assert_allclose(h.offset, [float(barrier.offset(k, 12)) for k in range(12)], rtol=1e-6)
    relaxed = h.offset > 0  # with c_s > 0 every feasible sample is alive
    assert np.all(h.alive_fraction[relaxed] >= h.feasible_fraction[relaxed])
    assert np.all((h.alive_fraction >= 0) & (h.alive_fraction <= 1))


def test_relaxed_samples_count_as_alive_before_the_barrier_closes():
    # feasible only outside radius 5; the process starts near the origin, where nothing is feasible
    problem = ebmbd.Problem(cost=lambda x: jnp.sum(x**2), constraint=lambda x: jnp.sum(x**2) - 25.0, dim=2)
    barrier = ebmbd.EmergingBarrier(c_max=30.0, kappa=1.0, mu=0.01)
    res = ebmbd.solve(problem, ebmbd.EBMBD(num_samples=64, num_steps=10, barrier=barrier), seed=0)
    # with c = 30 > 25 every sample near the origin satisfies g + c > 0, yet none is feasible
    assert res.history.alive_fraction[0] == 1.0
    assert res.history.feasible_fraction[0] == 0.0


def test_every_registered_method_runs_and_reports_honest_feasibility():
    import dataclasses

    problem = ebmbd.Problem(
        cost=lambda x: jnp.sum((x - 1.5) ** 2), constraint=lambda x: jnp.sum(x**2) - 0.25, dim=2
    )
    for name, cls in ebmbd.REGISTRY.items():
        fields = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in (("num_samples", 32), ("num_steps", 8)) if k in fields}
        res = ebmbd.solve(problem, cls(**kw), seed=0)
        x = np.asarray(res.x, dtype=np.float64)
        g = float(np.sum(x**2) - 0.25)
        if abs(g) > 1e-5:  # away from the boundary, float32 rounding cannot flip the verdict
            assert bool(res.feasible) == (g >= 0), name
        assert res.margin == pytest.approx(g, abs=1e-4), name
        assert np.isfinite(res.cost), name


def test_lowest_cost_output_rule_returns_a_cheaper_feasible_sample_or_the_iterate():
    problem = ebmbd.Problem(
        cost=lambda x: jnp.sum((x - 1.5) ** 2), constraint=lambda x: jnp.sum(x**2) - 0.25, dim=2
    )
    kw = dict(num_samples=32, num_steps=10, temperature=0.5)
    replaced = 0
    for seed in range(6):
        it = ebmbd.solve(problem, ebmbd.EBMBD(**kw), seed=seed)
        lc = ebmbd.solve(problem, ebmbd.EBMBD(**kw, output_rule="lowest-cost"), seed=seed)
        assert lc.cost <= it.cost and (lc.feasible or not it.feasible)
        x = np.asarray(lc.x, np.float64)
        assert lc.cost == pytest.approx(float(np.sum((x - 1.5) ** 2)), rel=1e-5)  # recomputed on the answer
        if lc.status == 3:
            replaced += 1
            assert it.status == STATUS_ITERATE and lc.feasible and lc.cost < it.cost
            assert "lowest-cost" in lc.message
        else:
            np.testing.assert_array_equal(lc.x, it.x)
    assert replaced > 0
    with pytest.raises(ValueError, match="output_rule"):
        ebmbd.EBMBD(output_rule="best")
