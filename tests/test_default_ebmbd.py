"""The default EB-MBD's options: the spread temperature and the output rules, in closed form."""

from __future__ import annotations

import dataclasses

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


def test_default_is_spread_temperature_with_iterate_output():
    m = ebmbd.EBMBD(num_samples=8, num_steps=4)
    assert (m.temperature, m.output_rule, m.fallback_window) == ("spread", "iterate", 1.0)
    assert ebmbd.EBMBD(temperature="auto").output_rule == "lowest-cost"
    paper = ebmbd.EBMBD(temperature=0.01, barrier=ebmbd.EmergingBarrier(c_max=0.8, kappa=0.31, mu=1.0))
    assert (paper.output_rule, paper.fallback_window) == ("iterate", 0.1)
    with pytest.raises(ValueError, match="temperature must be a positive number or one of"):
        ebmbd.EBMBD(temperature="spred")


def test_noise_mixture_options():
    m = ebmbd.EBMBD(num_samples=8, num_steps=4)
    assert (m.noise_correlation, m.correlated_fraction) == (10.0, "adaptive")  # the default: the mixture
    paper = ebmbd.EBMBD(num_samples=8, num_steps=4, temperature=0.01)
    assert (paper.noise_correlation, paper.correlated_fraction) == (0.0, 1.0)  # a numeric λ: white
    chains = ebmbd.EBMBD(num_samples=8, num_steps=4, chains=2)
    assert (chains.noise_correlation, chains.correlated_fraction) == (0.0, 1.0)
    white = ebmbd.EBMBD(num_samples=8, num_steps=4, noise_correlation=0.0)
    assert white.correlated_fraction == 1.0
    assert ebmbd.EBMBD(noise_correlation=5.0).correlated_fraction == "adaptive"
    assert ebmbd.EBMBD(noise_correlation=5.0, correlated_fraction=1.0).correlated_fraction == 1.0
    # dataclasses.replace carries the resolved values; naming both keeps it valid
    assert dataclasses.replace(m, noise_correlation=0.0, correlated_fraction=1.0).noise_correlation == 0.0
    with pytest.raises(ValueError, match="correlated_fraction"):
        ebmbd.EBMBD(correlated_fraction=1.5)
    assert (
        ebmbd.EBMBD(noise_correlation=10.0, correlated_fraction="adaptive").correlated_fraction == "adaptive"
    )


def _kernel(h: int, length: float) -> np.ndarray:
    t = np.arange(float(h))
    k = np.exp(-((t[:, None] - t[None, :]) ** 2) / (2 * length**2))
    return k / np.sqrt((k * k).sum(axis=1, keepdims=True))


def test_smoothing_basis_has_the_kernel_covariance():
    """A Aᵀ = K Kᵀ (K the unit-row-norm Gaussian kernel) to truncation, and the draws have it."""
    import jax

    from ebmbd.methods.mbd import correlated, smoothing_basis

    for h, length in ((30, 10.0), (70, 10.0), (120, 3.0), (5, 30.0)):
        a = smoothing_basis(h, length)
        k = _kernel(h, length)
        assert a.shape[1] < h or h <= 5
        np.testing.assert_allclose(a @ a.T, k @ k.T, atol=5e-6)
    z = jax.random.normal(jax.random.PRNGKey(0), (40000, 30, 1))
    eps = np.asarray(correlated(z, 10.0))[:, :, 0]
    k = _kernel(30, 10.0)
    np.testing.assert_allclose(np.cov(eps.T), k @ k.T, atol=0.03)  # Monte Carlo, 40000 draws


def test_the_default_smooth_draw_has_the_kernel_covariance_and_independent_rows():
    """The library's own draw (hash normals, Karhunen-Loève form), every sample smooth: the
    covariance along the horizon is K Kᵀ and samples, their partners of the hash's Box-Muller
    pairs (n and n + N/2, which read the two halves of the same pairs) and the coordinates are
    uncorrelated, all to Monte-Carlo error (120 keys x 350 samples x 70 steps x 2)."""
    import jax

    n, h, d = 350, 70, 2
    method = ebmbd.EBMBD(num_samples=n, num_steps=10, noise_correlation=10.0, correlated_fraction=1.0)
    keys = jnp.stack([jax.random.PRNGKey(i) for i in range(120)])
    e = np.asarray(jax.jit(jax.vmap(lambda key: method.draw_noise(key, (n, h, d))))(keys), np.float64)
    x = e.reshape(-1, h, d)
    k = _kernel(h, 10.0)
    cov = np.einsum("sti,sui->tu", x, x) / (x.shape[0] * d)
    np.testing.assert_allclose(cov, k @ k.T, atol=0.035)  # standard error about 0.005
    half = n // 2
    pairs = np.einsum("ksti,ksui->tu", e[:, :half], e[:, half:]) / (e.shape[0] * half * d)
    neighbours = np.einsum("ksti,ksui->tu", e[:, :-1], e[:, 1:]) / (e.shape[0] * (n - 1) * d)
    coords = np.einsum("st,su->tu", x[:, :, 0], x[:, :, 1]) / x.shape[0]
    for name, c in (("partner rows", pairs), ("neighbouring rows", neighbours), ("coordinates", coords)):
        assert np.abs(c).max() < 0.035, f"{name} correlated: {np.abs(c).max():.3f}"


def test_half_smooth_noise_smooths_every_other_sample():
    """Samples 1, 3, 5, ... get A w (w the sample's first r white draws along the horizon,
    A the kernel covariance's leading eigenvectors scaled); 0, 2, ... white."""
    import jax

    from ebmbd.methods.mbd import correlated
    from ebmbd.noise import standard_normal

    m = ebmbd.EBMBD(num_samples=6, num_steps=4, noise_correlation=10.0, correlated_fraction=0.5)
    key = jax.random.PRNGKey(3)
    eps = np.asarray(m.draw_noise(key, (6, 30, 2)))
    z = np.asarray(ebmbd.MBD(num_samples=6, num_steps=4, noise=m.noise).draw_noise(key, (6, 30, 2)))
    k = _kernel(30, 10.0)
    lam, vec = np.linalg.eigh(k @ k.T)
    r = int((lam > lam.max() * 1e-6).sum())
    top = np.argsort(lam)[::-1][:r]
    a = vec[:, top] * np.sqrt(lam[top])
    np.testing.assert_array_equal(eps[0::2], z[0::2])
    np.testing.assert_allclose(eps[1::2], np.einsum("tr,nrd->ntd", a, z[1::2, :r]), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(
        eps[1::2], np.asarray(correlated(jnp.asarray(z), 10.0))[1::2], rtol=1e-5, atol=1e-6
    )
    # a black-box decision (one axis) is left white
    np.testing.assert_array_equal(
        np.asarray(m.draw_noise(key, (6, 5))), np.asarray(standard_normal(key, (6, 5), m.noise))
    )


def test_adaptive_noise_mixture_is_validated():
    with pytest.raises(ValueError, match="noise_correlation > 0"):
        ebmbd.EBMBD(noise_correlation=0.0, correlated_fraction="adaptive")
    with pytest.raises(ValueError, match="chains=1"):
        ebmbd.EBMBD(num_samples=8, noise_correlation=10.0, correlated_fraction="adaptive", chains=2)
    for bad in ("adaptve", True, -0.1):
        with pytest.raises((ValueError, TypeError), match="correlated_fraction"):
            ebmbd.EBMBD(noise_correlation=10.0, correlated_fraction=bad)


def test_adaptive_fraction_moves_towards_the_smooth_samples_weight():
    """f' = clip((1 - r) f + r Σ_{smooth} w, f_min, 1 - f_min), closed form; no alive sample: f kept."""
    import jax

    from ebmbd.methods.mbd import MIX_MIN, MIX_RATE, MIX_START, smooth_rows

    m = ebmbd.EBMBD(num_samples=8, num_steps=4, noise_correlation=10.0, correlated_fraction="adaptive")
    state = m.init((30, 2), jax.random.PRNGKey(0))
    assert float(state.fraction) == MIX_START
    smooth = np.asarray(smooth_rows(8, jnp.float32(0.5)))
    np.testing.assert_array_equal(smooth, [False, True] * 4)  # every other sample at f = 0.5
    alive = jnp.ones(8, bool)
    for share in (0.0, 0.3, 1.0):
        w = jnp.asarray(np.where(smooth, share / 4, (1 - share) / 4), jnp.float32)
        f = float(m.next_fraction(state, w, alive))
        expect = np.clip((1 - MIX_RATE) * MIX_START + MIX_RATE * share, MIX_MIN, 1 - MIX_MIN)
        assert f == pytest.approx(expect, abs=1e-6)
    f = state.fraction
    for _ in range(20):  # the smooth samples carry every weight: f rises to 1 - f_min and stays
        rows = smooth_rows(8, f)
        f = m.next_fraction(state._replace(fraction=f), rows / jnp.sum(rows), alive)
    assert float(f) == pytest.approx(1 - MIX_MIN, abs=1e-6)
    assert float(m.next_fraction(state, jnp.full(8, 0.125), jnp.zeros(8, bool))) == MIX_START


def test_adaptive_mixture_draws_the_state_share_of_smooth_rows():
    """With f = 0.25 in the state every fourth sample (3, 7, ...) is smoothed, the others white."""
    import jax

    from ebmbd.methods.mbd import correlated

    m = ebmbd.EBMBD(num_samples=8, num_steps=4, noise_correlation=10.0, correlated_fraction="adaptive")
    key = jax.random.PRNGKey(5)
    eps = np.asarray(m.draw_noise(key, (8, 30, 2), jnp.float32(0.25)))
    z = ebmbd.MBD(num_samples=8, num_steps=4, noise=m.noise).draw_noise(key, (8, 30, 2))
    smooth = np.asarray(correlated(z, 10.0))
    rows = np.array([3, 7])
    np.testing.assert_array_equal(eps[rows], smooth[rows])
    np.testing.assert_array_equal(np.delete(eps, rows, axis=0), np.delete(np.asarray(z), rows, axis=0))


def test_adaptive_mixture_solves_and_keeps_the_fraction_in_range():
    import jax

    from ebmbd.envs import obstacles2d
    from ebmbd.methods.mbd import MIX_MIN
    from ebmbd.solver import step_fn

    m = ebmbd.EBMBD(num_samples=16, num_steps=6, noise_correlation=10.0, correlated_fraction="adaptive")
    problem = obstacles2d.problem()
    shape = tuple(problem.decision_shape)
    r = ebmbd.solve(problem, m, seed=0)
    assert r.decision.shape == shape
    assert np.all(np.isfinite(r.decision))
    body = step_fn(problem, m, 0)
    init = (
        m.init(shape, jax.random.PRNGKey(1)),
        jax.random.PRNGKey(2),
        jnp.float32(jnp.inf),
        jnp.zeros(shape),
    )

    def one(carry, k):
        carry = body(carry, k)[0]
        return carry, carry[0].fraction

    fractions = jax.lax.scan(one, init, jnp.arange(6))[1]
    assert np.all((np.asarray(fractions) >= MIX_MIN - 1e-6) & (np.asarray(fractions) <= 1 - MIX_MIN + 1e-6))
    assert len(set(np.round(np.asarray(fractions), 6))) > 1  # the share moves with the weights


def test_spread_temperature_weights_are_scale_free():
    """Default weights: J -> aJ leaves them unchanged, and so does a constant added to the barrier."""
    from ebmbd.problems import Evaluation

    rng = np.random.default_rng(1)
    cost = jnp.asarray(rng.gamma(3.0, 50.0, 32), jnp.float32)
    b = jnp.asarray(rng.uniform(0, 2, 32), jnp.float32).at[:5].set(jnp.inf)  # 5 dead samples
    m = ebmbd.EBMBD(num_samples=32, num_steps=4)
    cons = jnp.zeros((32, 1))

    def w(c, shift=0.0):
        return np.asarray(m.weights(None, 0, Evaluation(c, cons), c + b + shift))

    w0 = w(cost)
    assert np.all(w0[:5] == 0) and abs(w0.sum() - 1) < 1e-5
    np.testing.assert_allclose(w(10.0 * cost), w0, atol=1e-5)
    np.testing.assert_allclose(w(0.1 * cost), w0, atol=1e-5)
    np.testing.assert_allclose(w(cost, shift=4.6), w0, atol=1e-5)  # constraint x100: b shifts by μ log 100


def test_chains_option_is_validated():
    assert ebmbd.EBMBD().chains == 1
    with pytest.raises(ValueError, match="chains"):
        ebmbd.EBMBD(num_samples=8, chains=0)
    with pytest.raises(ValueError, match="multiple of chains"):
        ebmbd.EBMBD(num_samples=10, chains=3)


def test_chains_step_is_each_chain_on_its_own_samples():
    """chains=C on N samples: chain c's update is the one-chain update on its N / C samples alone."""
    from ebmbd.methods.mbd import MBDState
    from ebmbd.problems import Evaluation

    shape, n, c = (3, 2), 6, 2
    multi = ebmbd.EBMBD(num_samples=n * c, num_steps=5, chains=c)
    single = ebmbd.EBMBD(num_samples=n, num_steps=5, noise_correlation=0.0)  # chains draw white noise
    rng = np.random.default_rng(2)
    state = multi.init(shape, jnp.asarray(np.array([0, 1], np.uint32)))
    assert state.x.shape == (c, *shape)
    for k in range(3):  # k = 0 calibrates each chain's barrier, then the offsets differ per chain
        samples = jnp.asarray(rng.normal(size=(n * c, *shape)), jnp.float32)
        ev = Evaluation(
            jnp.asarray(rng.gamma(2.0, 5.0, n * c), jnp.float32),
            jnp.asarray(rng.normal(0.0, 1.0, (n * c, 2)) - [0.0, 2.0 * k], jnp.float32),
        )
        new, alive = multi.step(state, k, samples, ev, None)
        for i in range(c):
            part = slice(i * n, (i + 1) * n)
            own = MBDState(state.x[i], type(state.barrier)(*(v[i] for v in state.barrier)))
            expect, expect_alive = single.step(
                own, k, samples[part], Evaluation(ev.cost[part], ev.constraints[part]), None
            )
            np.testing.assert_allclose(np.asarray(new.x[i]), np.asarray(expect.x), rtol=1e-5, atol=1e-6)
            np.testing.assert_array_equal(np.asarray(alive[part]), np.asarray(expect_alive))
            np.testing.assert_allclose(
                [float(v[i]) for v in new.barrier], [float(v) for v in expect.barrier], rtol=1e-6
            )
        np.testing.assert_array_equal(np.asarray(multi.iterate(new)), np.asarray(new.x[int(new.chain)]))
        state = new


def test_chains_solve_returns_one_plan_of_the_right_shape():
    from problems import point_problem

    problem = point_problem(constraint=lambda x: jnp.linalg.norm(x - 1.5) - 0.5)
    r = ebmbd.solve(problem, ebmbd.EBMBD(num_samples=32, num_steps=10, chains=4), 0)
    assert np.asarray(r.decision).shape == tuple(problem.decision_shape)
    assert r.history.offset.shape == (10,)
    assert bool(r.feasible) == (float(r.margin) >= 0)
