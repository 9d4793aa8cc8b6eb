"""Sorts and quantiles along the last axis that return ``jnp.sort``'s and ``jnp.quantile``'s values.

XLA's CPU sort of floating-point numbers maps both operands of every comparison to
integers (JAX's total order on floats) inside the comparator; sorting those integers
directly is several times faster (25 rows of 350 float32 numbers: 5-6x, ``python
benchmarks/default_step_parts.py``). :func:`sort` sorts order-preserving integer keys of
the floats and turns them back into the same floats; :func:`quantile`,
:func:`nanquantile` and :func:`nanmedian` read the sorted values with the index
arithmetic of ``jax.numpy``'s quantile, so they return the same
numbers as ``jnp.quantile(x, q, axis=-1, method=...)`` and the ``nan`` variants. Two
differences, neither of which changes a comparison or a sum: -0.0 sorts before +0.0 (a
quantile can be -0.0 where ``jax.numpy`` returns +0.0, or the reverse), and every NaN
comes back as the canonical NaN. ``tests/test_quantiles.py`` checks the values against
``jax.numpy`` on ties, infinities, NaN and zeros of both signs.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

Method = Literal["linear", "lower", "midpoint"]

_INT = {2: jnp.int16, 4: jnp.int32, 8: jnp.int64}


def _flip(dtype) -> jnp.ndarray:
    """The integer of the float dtype's width with every bit but the sign set."""
    int_dtype = _INT[jnp.dtype(dtype).itemsize]
    return jnp.asarray(np.iinfo(int_dtype).max, int_dtype)


def sort_keys(x: jnp.ndarray) -> jnp.ndarray:
    """Integers ordered as the floats ``x``: IEEE total order with every NaN last (NaN -> max).

    A float's bits read as a signed integer already order the non-negative floats; for
    negative ones flipping every bit but the sign reverses their order, as it must.
    """
    flip = _flip(x.dtype)
    bits = jax.lax.bitcast_convert_type(x, flip.dtype)
    keys = jnp.where(bits < 0, bits ^ flip, bits)
    return jnp.where(jnp.isnan(x), flip, keys)


def sort(x: jnp.ndarray) -> jnp.ndarray:
    """``jnp.sort(x, axis=-1)`` for a float array, through :func:`sort_keys` (see the module doc)."""
    if not jnp.issubdtype(x.dtype, jnp.floating):
        raise TypeError(f"sort needs a floating-point array, got {x.dtype}")
    flip = _flip(x.dtype)
    keys = jnp.sort(sort_keys(x), axis=-1)
    return jax.lax.bitcast_convert_type(jnp.where(keys < 0, keys ^ flip, keys), x.dtype)


def _interpolate(low_value, high_value, low_weight, high_weight, method: Method, dtype):
    if method == "lower":
        return low_value
    if method == "linear":
        return low_value.astype(dtype) * low_weight + high_value.astype(dtype) * high_weight
    if method == "midpoint":
        return (low_value + high_value) * jnp.asarray(0.5, low_value.dtype)
    raise ValueError(f"method must be 'linear', 'lower' or 'midpoint', got {method!r}")


def _positions(q: float, count):
    """jax.numpy's fractional position q (count - 1): (low, high, low weight, high weight)."""
    pos = q * (count - 1)
    low, high = jnp.floor(pos), jnp.ceil(pos)
    high_weight = pos - low
    return low, high, 1 - high_weight, high_weight


def quantile(x: jnp.ndarray, q: float, method: Method = "linear") -> jnp.ndarray:
    """``jnp.quantile(x, q, axis=-1, method=method)``: NaN wherever a row holds a NaN."""
    s = sort(x)
    qf = jnp.asarray(q)
    n = x.shape[-1]
    low, high, lw, hw = _positions(qf, jnp.asarray(n, qf.dtype))
    low = jnp.clip(low, 0, n - 1).astype(int)
    high = jnp.clip(high, 0, n - 1).astype(int)
    value = _interpolate(s[..., low], s[..., high], lw, hw, method, qf.dtype)
    value = jnp.where(jnp.any(jnp.isnan(x), axis=-1), jnp.nan, value)
    return value.astype(x.dtype)


def nanquantile(x: jnp.ndarray, q: float, method: Method = "linear") -> jnp.ndarray:
    """``jnp.nanquantile(x, q, axis=-1, method=method)``: the NaN entries left out (NaN if all are)."""
    s = sort(x)  # NaN last
    qf = jnp.asarray(q)
    count = jnp.sum(~jnp.isnan(s), axis=-1, dtype=qf.dtype)
    low, high, lw, hw = _positions(qf, count)
    low = jnp.maximum(0, jnp.minimum(low, count - 1)).astype(int)
    high = jnp.maximum(0, jnp.minimum(high, count - 1)).astype(int)

    def take(i):
        return jnp.take_along_axis(s, i[..., None], axis=-1)[..., 0]

    return _interpolate(take(low), take(high), lw, hw, method, qf.dtype).astype(x.dtype)


def nanmedian(x: jnp.ndarray) -> jnp.ndarray:
    """``jnp.nanmedian(x, axis=-1)`` (the midpoint of the two middle values)."""
    return nanquantile(x, 0.5, "midpoint")
