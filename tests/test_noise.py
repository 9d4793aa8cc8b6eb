"""The sampling-noise generators: distribution, independence, limits, and use by every method."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import ebmbd
from ebmbd.noise import GENERATORS, _sin_cos_quarter, hash_bits, standard_normal


@pytest.fixture(scope="module")
def hash_draw():
    return np.asarray(jax.jit(lambda k: standard_normal(k, (400_001,), "hash"))(jax.random.PRNGKey(7)))


def test_hash_normal_moments_and_kolmogorov_smirnov(hash_draw):
    z = hash_draw.astype(np.float64)
    n = z.size
    assert abs(z.mean()) < 5 / math.sqrt(n)
    assert abs(z.var() - 1) < 5 * math.sqrt(2 / n)
    assert abs(stats.skew(z)) < 5 * math.sqrt(6 / n)
    assert abs(stats.kurtosis(z)) < 5 * math.sqrt(24 / n)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    # tail mass beyond 3σ: 0.27 % for a normal
    assert np.mean(np.abs(z) > 3) == pytest.approx(2 * stats.norm.sf(3), rel=0.1)
    assert np.all(np.isfinite(z)) and np.abs(z).max() < 5.8


def test_hash_normal_has_no_lag_or_pair_dependence(hash_draw):
    z = hash_draw[:400_000].astype(np.float64)
    n = z.size
    tol = 5 / math.sqrt(n)
    for lag in (1, 2, 140, n // 2):  # n // 2 pairs each Box-Muller z₁ with its own z₂
        a, b = z[:-lag], z[lag:]
        assert abs(np.corrcoef(a, b)[0, 1]) < tol * math.sqrt(n / a.size), lag
        # dependence that correlation misses: Box-Muller partners share a radius
        assert abs(np.corrcoef(a**2, b**2)[0, 1]) < tol * math.sqrt(n / a.size) * 2, lag


def test_hash_streams_for_different_keys_are_uncorrelated():
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    z = np.stack([np.asarray(standard_normal(k, (50_000,), "hash")) for k in keys]).astype(np.float64)
    c = np.corrcoef(z)
    off = c[~np.eye(4, dtype=bool)]
    assert np.abs(off).max() < 5 / math.sqrt(50_000)


def test_hash_words_of_one_draw_never_repeat():
    words = np.asarray(hash_bits(jax.random.PRNGKey(3), 1 << 20))
    assert np.unique(words).size == words.size


def test_quarter_sin_cos_polynomials_match_float64():
    a = np.linspace(0.0, math.pi / 2, 100_001, endpoint=False)
    s, c = _sin_cos_quarter(jnp.asarray(a, jnp.float32))
    assert np.abs(np.asarray(s, np.float64) - np.sin(a)).max() < 3e-7
    assert np.abs(np.asarray(c, np.float64) - np.cos(a)).max() < 3e-7


@pytest.mark.parametrize("generator", GENERATORS)
@pytest.mark.parametrize("shape", [(3,), (5, 7), (4, 3, 2)])
def test_shapes_dtype_and_determinism(generator, shape):
    key = jax.random.PRNGKey(1)
    z = standard_normal(key, shape, generator)
    assert z.shape == shape and z.dtype == jnp.float32
    np.testing.assert_array_equal(z, standard_normal(key, shape, generator))
    assert not np.array_equal(z, standard_normal(jax.random.PRNGKey(2), shape, generator))


def test_unknown_generator_and_oversized_draw_raise():
    with pytest.raises(ValueError, match="noise must be one of"):
        ebmbd.EBMBD(noise="philox")
    with pytest.raises(ValueError, match="noise must be one of"):
        standard_normal(jax.random.PRNGKey(0), (3,), "mt19937")
    with pytest.raises(ValueError, match="at most 2\\*\\*32"):
        hash_bits(jax.random.PRNGKey(0), 2**32 + 1)


@pytest.mark.parametrize("name", ["mbd", "eb-mbd", "mppi", "cem"])
def test_every_sampling_method_runs_with_hash_noise(name):
    problem = ebmbd.Problem(
        cost=lambda x: jnp.sum((x - 1.5) ** 2), constraint=lambda x: jnp.sum(x**2) - 0.25, dim=2
    )
    cls = ebmbd.REGISTRY[name]
    a = ebmbd.solve(problem, cls(num_samples=64, num_steps=10, noise="hash"), seed=0)
    b = ebmbd.solve(problem, cls(num_samples=64, num_steps=10, noise="hash"), seed=0)
    c = ebmbd.solve(problem, cls(num_samples=64, num_steps=10, noise="threefry"), seed=0)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, c.x)
    g = float(np.sum(np.asarray(a.x, np.float64) ** 2) - 0.25)
    assert a.margin == pytest.approx(g, abs=1e-4)
    assert float(np.sum((np.asarray(a.x) - 1.5) ** 2)) < 2.0  # moved towards the optimum (1.5, 1.5)


def test_default_eb_mbd_draws_hash_noise_and_the_paper_form_threefry():
    """The default (a temperature rule) draws ``"hash"``; a numeric λ keeps JAX's threefry."""
    assert ebmbd.EBMBD().noise == "hash"
    assert ebmbd.EBMBD(temperature="auto").noise == "hash"
    assert ebmbd.EBMBD(temperature=0.01, barrier=ebmbd.presets.PAPER_2D_BARRIER).noise == "threefry"
    assert ebmbd.EBMBD(noise="threefry").noise == "threefry"
    assert ebmbd.MBD().noise == "threefry"
    with pytest.raises(ValueError, match="noise must be one of"):
        ebmbd.EBMBD(noise="philox")


def test_hash_bits_are_balanced_in_every_position():
    """Each of the 32 bit positions of the hashed words is 1 half the time (5σ bound)."""
    words = np.asarray(hash_bits(jax.random.PRNGKey(11), 1 << 20)).astype(np.uint64)
    ones = np.array([np.mean((words >> np.uint64(b)) & np.uint64(1)) for b in range(32)])
    assert np.abs(ones - 0.5).max() < 5 * 0.5 / math.sqrt(words.size)


def test_hash_pairs_fill_the_unit_square_uniformly(hash_draw):
    """Consecutive normals mapped through Φ fall uniformly on a 16 x 16 grid (chi-square),
    which also catches a lattice or a dependence between Box-Muller partners."""
    u = stats.norm.cdf(hash_draw[:400_000].astype(np.float64)).reshape(-1, 2)
    counts, _, _ = np.histogram2d(u[:, 0], u[:, 1], bins=16, range=[[0, 1], [0, 1]])
    assert stats.chisquare(counts.ravel()).pvalue > 1e-4


def test_hash_draw_in_the_solvers_shape_has_chi_square_norms():
    """A step's draw (N samples x H x d, here 350 x 70 x 2): each sample's ‖ε‖² is chi-square
    with H·d degrees of freedom, and the samples are uncorrelated with each other."""
    z = np.asarray(standard_normal(jax.random.PRNGKey(5), (350, 70, 2), "hash"), np.float64)
    sq = np.sum(z.reshape(350, -1) ** 2, axis=1)
    assert stats.kstest(sq, stats.chi2(140).cdf).pvalue > 1e-3
    c = np.corrcoef(z.reshape(350, -1))
    off = c[~np.eye(350, dtype=bool)]
    assert np.abs(off).max() < 5.5 / math.sqrt(140)
    assert abs(off.mean()) < 5 / math.sqrt(140 * off.size / 2)


def test_hash_noise_is_the_same_batched_over_seeds():
    """vmapped over keys (as ``solve_batch`` runs seeds) each key draws what it draws alone."""
    keys = jax.random.split(jax.random.PRNGKey(9), 3)
    batched = np.asarray(jax.vmap(lambda k: standard_normal(k, (6, 5), "hash"))(keys))
    for k, b in zip(keys, batched, strict=True):
        np.testing.assert_array_equal(b, np.asarray(standard_normal(k, (6, 5), "hash")))
