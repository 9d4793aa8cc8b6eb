"""ebmbd.quantiles returns jax.numpy's sort and quantile values (from integer-key sorts)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebmbd import quantiles


def _rows(seed: int, n: int = 37, rows: int = 64) -> np.ndarray:
    """Random rows with ties, zeros of both signs, infinities and NaN of both signs."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(rows, n)).astype(np.float32)
    x[:, :5] = np.round(x[:, :5], 1)  # ties
    specials = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, -np.nan], np.float32)
    mask = rng.random(x.shape) < 0.15
    x[mask] = rng.choice(specials, size=mask.sum())
    x[0] = np.nan  # a row of NaN only
    x[1] = -np.inf
    x[2] = np.where(rng.random(n) < 0.5, 0.0, -0.0)
    x[3] = 1.5  # all equal
    return x


def _same(a, b) -> None:
    """Equal values (NaN where NaN; -0.0 == +0.0)."""
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("seed", [0, 1])
def test_sort_returns_jnp_sort_values(seed):
    x = jnp.asarray(_rows(seed))
    _same(quantiles.sort(x), jnp.sort(x, axis=-1))
    # without signed zeros the bits agree too, NaN aside (every NaN comes back canonical)
    y = jnp.where(x == 0, 0.0, x)
    nan_bits = np.float32(np.nan).view(np.int32)

    def bits(a):
        a = np.asarray(a)
        return np.where(np.isnan(a), nan_bits, a.view(np.int32))

    np.testing.assert_array_equal(bits(quantiles.sort(y)), bits(jnp.sort(y, axis=-1)))


@pytest.mark.parametrize("q", [0.0, 0.1, 0.5, 0.9, 1.0, 1 / 3])
@pytest.mark.parametrize("method", ["linear", "lower", "midpoint"])
def test_quantiles_return_jax_numpy_values(q, method):
    x = jnp.asarray(_rows(2))
    finite_nan = jnp.where(jnp.isnan(x), -jnp.inf, x)  # as the adaptive barrier passes them
    _same(
        jax.jit(quantiles.quantile, static_argnums=(1, 2))(x, q, method),
        jnp.quantile(x, q, axis=-1, method=method),
    )
    _same(quantiles.quantile(finite_nan, q, method), jnp.quantile(finite_nan, q, axis=-1, method=method))
    _same(quantiles.nanquantile(x, q, method), jnp.nanquantile(x, q, axis=-1, method=method))
    one = x[7]
    _same(
        jax.vmap(lambda r: quantiles.nanquantile(r, q, method))(x),
        jnp.nanquantile(x, q, axis=-1, method=method),
    )
    _same(quantiles.nanquantile(one, q, method), jnp.nanquantile(one, q, method=method))


def test_nanmedian_and_float64():
    x = jnp.asarray(_rows(3))
    _same(quantiles.nanmedian(x), jnp.nanmedian(x, axis=-1))
    with jax.enable_x64(True):
        y = jnp.asarray(_rows(4).astype(np.float64))
        _same(quantiles.sort(y), jnp.sort(y, axis=-1))
        _same(quantiles.nanquantile(y, 0.5), jnp.nanquantile(y, 0.5, axis=-1))
        assert quantiles.sort(y).dtype == jnp.float64


def test_sort_rejects_integers():
    with pytest.raises(TypeError, match="floating-point"):
        quantiles.sort(jnp.arange(3))
