"""Lemma 1 and Theorem 1 (paper §IV-D) against closed forms and Monte Carlo, on linear constraints."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import ndtr
from scipy.stats import binom

import ebmbd
from ebmbd import analysis as A

D = 3
W = np.array([1.0, 2.0, -2.0]) / 3.0  # ‖w‖ = 1 (Assumption 1)
B = 0.5
X_TARGET = -2.0 * W + np.array([0.3, 0.0, 0.3])  # the unconstrained optimum is infeasible


def _linear_problem(w=W, b=B, x_target=X_TARGET):
    wj, xt = jnp.asarray(w, jnp.float32), jnp.asarray(x_target, jnp.float32)
    return ebmbd.Problem(cost=lambda x: jnp.sum((x - xt) ** 2), constraint=lambda x: wj @ x + b, dim=len(w))


def _eb(**kw):
    base = dict(
        num_samples=64,
        num_steps=30,
        temperature=0.1,
        barrier=ebmbd.EmergingBarrier(c_max=1.0, kappa=2.0, mu=0.05),
    )
    base.update(kw)
    return ebmbd.EBMBD(**base)


PROBLEM = _linear_problem()


@pytest.fixture(scope="module")
def small_batch():
    """One cheap 4-seed solve shared by the tests that only need some history."""
    return ebmbd.solve_batch(PROBLEM, _eb(), seeds=range(4))


def _mc_alive(method, x, k, w, b, n, seed=0):
    """Monte Carlo alive fraction of the method's own sampler at step k around x."""
    m = dataclasses.replace(method, num_samples=n)
    state = m.init(x.shape, jax.random.PRNGKey(0))._replace(x=jnp.asarray(x, jnp.float32))
    samples = np.asarray(m.sample(state, k, jax.random.PRNGKey(seed), x.shape), dtype=np.float64)
    offset = A.step_schedule(method).offset[k]
    return float(np.mean(samples @ w + b + offset > 0))


# -- closed forms ------------------------------------------------------------


def test_sampling_std_matches_the_sampler():
    for variance in ("posterior", "algorithm"):
        m = _eb(sampling_variance=variance)
        s = A.step_schedule(m)
        expect = np.array([float(m.sampling_std(k)) for k in range(m.num_steps)])
        np.testing.assert_allclose(s.sigma, expect, rtol=1e-3)  # the sampler computes in float32
    ab = 0.64
    assert A.sampling_std(ab) == pytest.approx(np.sqrt(1 / 0.64 - 1))
    assert A.sampling_std(ab, "algorithm") == pytest.approx(np.sqrt(1 / 0.8 - 1))


def test_schedule_indexing():
    m = _eb()
    s = A.step_schedule(m)
    ab = np.asarray(m.schedule.alpha_bars, dtype=np.float64)
    S = m.num_steps
    assert s.alpha_bar[0] == pytest.approx(ab[S - 1]) and s.alpha_bar[-1] == pytest.approx(ab[0])
    assert np.isnan(s.alpha[0])
    alphas = np.asarray(m.schedule.alphas, np.float64)
    np.testing.assert_allclose(s.alpha[1:], alphas[S - 1 : 0 : -1], rtol=1e-6)
    assert s.offset[0] == pytest.approx(1.0) and s.offset[-1] == pytest.approx(0.0)
    np.testing.assert_allclose(s.hardness, 0.05, rtol=1e-6)
    mbd = A.step_schedule(ebmbd.MBD(num_steps=10))
    assert np.all(mbd.offset == 0) and np.all(mbd.hardness == 0)


def test_lemma1_closed_form_and_tight_case():
    """For x_s = -t w the Cauchy-Schwarz step is an equality: the bound equals the exact probability."""
    ab, c, t = 0.7, 0.2, 1.3
    x = -t * W
    g = W @ x + B
    lemma = A.lemma1_bound(x, g, c, ab)
    expect = ndtr((g + c - (1 - np.sqrt(ab)) / np.sqrt(ab) * t) / np.sqrt(1 / ab - 1))
    assert lemma == pytest.approx(expect, rel=1e-12)
    assert A.alive_probability_linear(x, W, B, c, ab) == pytest.approx(lemma, rel=1e-12)
    # orthogonal iterate: strictly loose, by exactly (1/√ᾱ - 1)‖x‖/σ in the Φ argument
    x_perp = np.array([2.0, -1.0, 0.0]) * 0.8
    assert abs(W @ x_perp) < 1e-12
    exact = A.alive_probability_linear(x_perp, W, B, c, ab)
    assert exact == pytest.approx(ndtr((B + c) / np.sqrt(1 / ab - 1)))
    assert A.lemma1_bound(x_perp, B, c, ab) < exact - 0.05


def test_lemma1_never_exceeds_exact_on_random_linear_cases():
    rng = np.random.default_rng(1)
    for _ in range(500):
        d = int(rng.integers(1, 8))
        w = rng.normal(size=d)
        w /= np.linalg.norm(w)
        x = rng.normal(size=d) * rng.uniform(0, 3)
        b, c, ab = rng.normal(), rng.uniform(0, 1), rng.uniform(0.05, 0.9999)
        for variance in ("posterior", "algorithm"):
            exact = A.alive_probability_linear(x, w, b, c, ab, sampling_variance=variance)
            bound = A.lemma1_bound(x, w @ x + b, c, ab, sampling_variance=variance)
            assert bound <= exact + 1e-12


def test_lemma1_batched_shapes():
    x = np.ones((4, 5, 2, 3))
    out = A.lemma1_bound(x, np.zeros((4, 5)), 0.1, 0.9, batch_dims=2)
    assert out.shape == (4, 5)
    np.testing.assert_allclose(out, A.lemma1_bound(x[0, 0], 0.0, 0.1, 0.9))


# -- Monte Carlo: Lemma 1 along real solves, 20 seeds, every step -----------------


@pytest.mark.parametrize("variance", ["posterior", "algorithm"])
def test_lemma1_holds_at_every_step_over_20_seeds(variance):
    problem, method = PROBLEM, _eb(sampling_variance=variance, num_samples=256)
    seeds = range(20)
    res = ebmbd.solve_batch(problem, method, seeds=seeds, diagnostics=True)
    x = A.sampling_iterates(problem, method, res)  # (20, S, D), the point each step samples around
    s = A.step_schedule(method)
    g = x @ W + B
    bound = A.lemma1_bound(x, g, s.offset, s.alpha_bar, sampling_variance=variance, batch_dims=2)
    exact = A.alive_probability_linear(x, W, B, s.offset, s.alpha_bar, sampling_variance=variance)
    n = method.num_samples
    count = np.rint(np.asarray(res.history.alive_fraction) * n)
    assert bound.shape == count.shape == (20, method.num_steps)
    # the bound must be informative here, not trivially 0 or 1
    assert 0.2 < float(np.mean(bound)) < 0.8
    # exact ≥ bound, always
    assert np.all(exact >= bound - 1e-12)
    # the alive count is Binomial(n, p) with p ≥ bound: one-sided test at every (seed, step),
    # Bonferroni-corrected to a family-wise level of 1e-3
    p_values = binom.cdf(count, n, bound)
    assert p_values.min() > 1e-3 / count.size, p_values.min()
    # and the counts agree with the exact probability overall (checks σ_s and the centre)
    z = (count.sum() - (n * exact).sum()) / np.sqrt((n * exact * (1 - exact)).sum())
    assert abs(z) < 4, z
    # negative control: the other σ rule gives probabilities the counts reject
    other = "algorithm" if variance == "posterior" else "posterior"
    wrong = A.alive_probability_linear(x, W, B, s.offset, s.alpha_bar, sampling_variance=other)
    z_wrong = (count.sum() - (n * wrong).sum()) / np.sqrt((n * wrong * (1 - wrong)).sum())
    assert abs(z_wrong) > 6, z_wrong


def test_lemma1_is_attained_when_the_iterate_is_anti_parallel_to_w():
    method = _eb()
    s = A.step_schedule(method)
    n = 20000
    for k in (0, 10, 20, 28):
        t = 1.5
        x = -t * W
        # choose b so that the bound is 0.5 + something non-trivial: argument 0.3 σ_s
        shift = (1 - np.sqrt(s.alpha_bar[k])) / np.sqrt(s.alpha_bar[k]) * t
        b = -(W @ x) - s.offset[k] + shift + 0.3 * s.sigma[k]
        bound = float(A.lemma1_bound(x, W @ x + b, s.offset[k], s.alpha_bar[k]))
        assert bound == pytest.approx(ndtr(0.3), abs=1e-9)
        mc = _mc_alive(method, x, k, W, b, n, seed=k)
        se = np.sqrt(bound * (1 - bound) / n)
        assert abs(mc - bound) < 4 * se, (k, mc, bound)
    # and loose (MC clearly above) for an orthogonal iterate
    k = 5
    x = np.array([2.0, -1.0, 0.0])
    b = s.sigma[k] * 0.0 - s.offset[k]
    bound = float(A.lemma1_bound(x, W @ x + b, s.offset[k], s.alpha_bar[k]))
    mc = _mc_alive(method, x, k, W, b, n, seed=99)
    assert mc > bound + 10 * np.sqrt(0.25 / n)


def test_lemma1_for_problem_uses_the_problem_margin():
    problem, method = PROBLEM, _eb()
    x = np.array([0.2, -0.4, 0.1], dtype=np.float32)
    s = A.step_schedule(method)
    got = A.lemma1_for_problem(problem, method, x, 7)
    assert got == pytest.approx(float(A.lemma1_bound(x, W @ x + B, s.offset[7], s.alpha_bar[7])), rel=1e-5)
    with pytest.raises(ValueError, match="decision shape"):
        A.lemma1_for_problem(problem, method, np.zeros(4), 0)
    with pytest.raises(ValueError, match="reverse step"):
        A.lemma1_for_problem(problem, method, x, 30)


def test_initial_iterate_is_the_point_the_first_step_samples_around():
    """With uniform weights (no constraint, huge λ) the first update is √ᾱ·(sample mean) ≈ x_S."""
    problem = ebmbd.Problem(cost=lambda x: jnp.sum(x) * 0.0, constraint=None, dim=4)
    method = ebmbd.MBD(num_samples=4000, num_steps=5, temperature=1e6)
    res = ebmbd.solve_batch(problem, method, seeds=[3, 11], diagnostics=True)
    s = A.step_schedule(method)
    for i, seed in enumerate((3, 11)):
        x0 = A.initial_iterate(problem, method, seed)
        after = np.asarray(res.history.iterates[i, 0])
        tol = 5 * np.sqrt(s.alpha_bar[0]) * s.sigma[0] / np.sqrt(method.num_samples)
        np.testing.assert_allclose(after, x0, atol=tol)
        other = A.initial_iterate(problem, method, seed + 1)
        assert np.max(np.abs(after - other)) > tol


# -- Theorem 1 -----------------------------------------------------------------------


def test_lipschitz_bound():
    assert A.lipschitz_bound(2.0, 0.5, 3.0) == pytest.approx(3.5)
    with pytest.raises(ValueError, match="radius"):
        A.lipschitz_bound(1.0, 1.0, -1.0)


def test_theorem1_is_attained_where_the_proof_is_tight():
    """J = L wᵀx, x* = -R w on the boundary layer g(x*) + c_{s+1} = μ/L: every step of the proof is
    an equality, so the Monte Carlo alive fraction at x_s = x* equals the bound."""
    L, R = 2.0, 1.2
    method = _eb(barrier=ebmbd.EmergingBarrier(c_max=1.0, kappa=2.0, mu=0.15))
    s = A.step_schedule(method)
    theorem = A.theorem1_schedule(method, L, R)
    assert np.isnan(theorem[0])
    n = 20000
    for k in (3, 15, 25, 29):
        mu, c_prev = s.hardness[k - 1], s.offset[k - 1]
        b = R + mu / L - c_prev
        x_star = -R * W

        grad = L * W - mu * W / (W @ x_star + b + c_prev)  # ∇Ĵ(x*, s+1), closed form
        assert np.max(np.abs(grad)) < 1e-12  # x* is the stationary point (Assumption 3)
        assert np.linalg.norm(L * W) == pytest.approx(L)  # ‖∇J(x*)‖ = L_J
        mc = _mc_alive(method, x_star, k, W, b, n, seed=100 + k)
        bound = theorem[k]
        assert 0.01 < bound < 0.99
        assert abs(mc - bound) < 4 * np.sqrt(bound * (1 - bound) / n), (k, mc, bound)


def test_theorem1_below_exact_for_quadratic_costs_at_their_minimisers():
    """J = ½xᵀAx + aᵀx, g = wᵀx + b: solve the stationarity condition exactly, check exact P ≥ bound."""
    rng = np.random.default_rng(7)
    method = _eb(barrier=ebmbd.EmergingBarrier(c_max=0.8, kappa=1.5, mu=0.1))
    s = A.step_schedule(method)
    checked = 0
    for _ in range(200):
        d = int(rng.integers(1, 6))
        q = rng.normal(size=(d, d))
        a_mat = q @ q.T + 0.1 * np.eye(d)
        a = rng.normal(size=d) * 2
        w = rng.normal(size=d)
        w /= np.linalg.norm(w)
        b = rng.normal()
        k = int(rng.integers(1, method.num_steps))
        mu, c_prev = s.hardness[k - 1], s.offset[k - 1]
        a_inv = np.linalg.inv(a_mat)
        # x(τ) = A⁻¹(τ w - a), stationarity τ (g(x(τ)) + c) = μ with τ > 0, g(x(τ)) + c > 0
        u, v = w @ a_inv @ w, -(w @ a_inv @ a) + b + c_prev
        tau = (-v + np.sqrt(v * v + 4 * u * mu)) / (2 * u)
        x_star = a_inv @ (tau * w - a)
        assert tau * (w @ x_star + b + c_prev) == pytest.approx(mu, rel=1e-6)
        radius = np.linalg.norm(x_star) * rng.uniform(1, 2)
        lj = A.lipschitz_bound(np.linalg.norm(a), np.linalg.norm(a_mat, 2), radius)
        assert np.linalg.norm(a_mat @ x_star + a) <= lj + 1e-9
        for assumption, centre_iterate in (("iterate", x_star), ("weighted_mean", None)):
            if centre_iterate is None:  # x̄ = x*, so x_s = √ᾱ_s x* and the centre is √α_s x*
                centre_iterate = np.sqrt(s.alpha[k]) * np.sqrt(s.alpha_bar[k]) * x_star
            exact = A.alive_probability_linear(centre_iterate, w, b, s.offset[k], s.alpha_bar[k])
            bound = A.theorem1_bound(
                mu, lj, radius, s.offset[k], c_prev, s.alpha_bar[k], s.alpha[k], assumption=assumption
            )
            assert bound <= exact + 1e-12
            checked += 1
    assert checked == 400


def test_theorem1_monotone_in_its_parameters():
    base = dict(hardness_prev=0.1, lipschitz=2.0, radius=1.0, offset=0.2, offset_prev=0.25, alpha_bar=0.98)
    p = A.theorem1_bound(**base)
    assert A.theorem1_bound(**{**base, "hardness_prev": 0.2}) > p  # larger μ: more alive
    assert A.theorem1_bound(**{**base, "offset": 0.1}) < p  # faster emergence: fewer alive
    assert A.theorem1_bound(**{**base, "radius": 3.0}) < p


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="lipschitz"):
        A.theorem1_bound(0.1, 0.0, 1.0, 0.1, 0.1, 0.9)
    with pytest.raises(ValueError, match="alpha"):
        A.theorem1_bound(0.1, 1.0, 1.0, 0.1, 0.1, 0.9, assumption="weighted_mean")
    with pytest.raises(ValueError, match="assumption"):
        A.theorem1_bound(0.1, 1.0, 1.0, 0.1, 0.1, 0.9, assumption="x")
    with pytest.raises(ValueError, match="alpha_bar"):
        A.lemma1_bound(np.zeros(2), 0.0, 0.0, 1.5)
    with pytest.raises(ValueError, match="sampling_variance"):
        A.sampling_std(0.5, "sqrt")
    with pytest.raises(ValueError, match="w must be"):
        A.alive_probability_linear(np.zeros(3), np.ones(2), 0.0, 0.0, 0.5)
    with pytest.raises(TypeError, match="MBD"):
        A.step_schedule(object())


def test_history_helpers_reject_bad_input(small_batch):
    with pytest.raises(ValueError, match="diagnostics=True"):
        A.sampling_iterates(PROBLEM, _eb(), small_batch)
    with pytest.raises(ValueError, match="outside"):
        A.liveliness_table(small_batch.history, [30])


def test_liveliness_table_averages_over_seeds(small_batch):
    res = small_batch
    t = A.liveliness_table(res.history, [0, 29])
    a = np.asarray(res.history.alive_fraction)
    assert t["dead_pct"][1] == pytest.approx(100 * (1 - a[:, 29].mean()))
    assert t["alive_pct"][0] + t["dead_pct"][0] == pytest.approx(100)
    f = np.asarray(res.history.feasible_fraction)
    assert t["violating_pct"][0] == pytest.approx(100 * (1 - f[:, 0].mean()))
