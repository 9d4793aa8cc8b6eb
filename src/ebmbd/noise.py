"""Standard-normal noise for the sampling methods, from one of two generators.

* ``"threefry"``: ``jax.random.normal``, JAX's threefry-2x32 counter-based
  generator (20 rounds per 64 bits). On a CPU it is about half of an EB-MBD
  step on the 2D task (see ``benchmarks/run.py``). The methods' default, and
  every configuration with a numeric temperature (the paper's form).
* ``"hash"``: a counter-based generator about 2.5x faster end to end on the
  2D task on a CPU; the default of ``ebmbd.EBMBD()`` (a temperature rule).
  Word i of a draw takes the 32-bit counter i through two keyed rounds of the
  ``lowbias32`` integer hash (C. Wellons' hash-prospector constants,
  avalanche bias about 0.17 %)::

      b_i = H(H(i ^ k₁) ^ k₂),    H = lowbias32, (k₁, k₂) = key data

  H is a bijection of 32-bit words, so for a fixed key no two words of a draw
  repeat. Pairs of words become pairs of normals by Box-Muller,
  (z₁, z₂) = r (±cos a, ±sin a) with r = √(-2 log u), u ∈ (0, 1) from the
  first word's top 23 bits (odd points of a 2⁻²⁴ grid, so |z| <= 5.8), and
  a ∈ [0, π/2) from the second word's top 22 bits with its two low bits as
  the signs. Reflecting a uniform quarter-circle angle into a random
  quadrant gives a uniform angle on the circle, so z₁ and z₂ are independent
  standard normals exactly as in Box-Muller. sin and cos on [0, π/2) are
  Taylor polynomials of degree 11 and 12 (error <= 2e-7, below float32
  rounding of the result); XLA's generic ``sin``, ``cos`` and ``erf_inv``
  cost several times more here. Keys still come from ``jax.random.split``,
  so streams for different seeds and steps are as independent as
  threefry's keys.

  It is not a cryptographic generator and it is not threefry: results differ
  from ``"threefry"`` runs of the same seed (statistically, not
  systematically; ``tests/test_noise.py`` checks moments, a Kolmogorov-Smirnov
  test, lag and cross-key correlations). Draws of more than 2³² words are
  rejected.
"""

from __future__ import annotations

import math
from typing import Literal

import jax
import jax.numpy as jnp

Generator = Literal["threefry", "hash"]
GENERATORS: tuple[str, ...] = ("threefry", "hash")


def check_generator(name: object) -> None:
    """Raise a ``ValueError`` naming the choices unless ``name`` is a known generator."""
    if name not in GENERATORS:
        raise ValueError(f"noise must be one of {GENERATORS}, got {name!r}")


def _lowbias32(x: jnp.ndarray) -> jnp.ndarray:
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def hash_bits(key, size: int) -> jnp.ndarray:
    """(size,) uint32 words b_i = H(H(i ^ k₁) ^ k₂) for a raw or typed PRNG key."""
    if size > 2**32:
        raise ValueError(f"the 'hash' generator draws at most 2**32 numbers at once, asked for {size}")
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    words = key.reshape(-1).astype(jnp.uint32)
    k1, k2 = words[0], words[-1]
    counter = jax.lax.iota(jnp.uint32, size)
    return _lowbias32(_lowbias32(counter ^ k1) ^ k2)


def _sin_cos_quarter(a: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(sin a, cos a) for a ∈ [0, π/2): Taylor polynomials of degree 11 and 12 in Horner form."""
    a2 = a * a
    sin = a * (
        1 + a2 * (-1 / 6 + a2 * (1 / 120 + a2 * (-1 / 5040 + a2 * (1 / 362880 + a2 * (-1 / 39916800)))))
    )
    cos = 1 + a2 * (
        -1 / 2 + a2 * (1 / 24 + a2 * (-1 / 720 + a2 * (1 / 40320 + a2 * (-1 / 3628800 + a2 / 479001600))))
    )
    return sin, cos


def _hash_normal(key, shape: tuple[int, ...]) -> jnp.ndarray:
    size = math.prod(shape)
    pairs = (size + 1) // 2
    words = hash_bits(key, 2 * pairs).reshape(2, pairs)
    u = ((words[0] >> 9) * 2 + 1).astype(jnp.float32) * jnp.float32(2.0**-24)  # (0, 1), exact
    angle = (words[1] >> 10).astype(jnp.float32) * jnp.float32(0.5 * math.pi * 2.0**-22)
    sin, cos = _sin_cos_quarter(angle)
    radius = jnp.sqrt(-2.0 * jnp.log(u))
    z1 = jnp.where((words[1] & 1) == 1, -radius, radius) * cos
    z2 = jnp.where((words[1] & 2) == 2, -radius, radius) * sin
    # z1 then z2, flat; jnp.stack([z1, z2]).reshape(-1) holds the same numbers, but under vmap
    # XLA's CPU code for that stack (a transposed concatenation) took twice as long as this
    return jnp.concatenate([z1, z2])[:size].reshape(shape)


def standard_normal(key, shape: tuple[int, ...], generator: Generator = "threefry") -> jnp.ndarray:
    """N(0, I) draws of ``shape`` in the default float dtype, generated in float32.

    With ``jax_enable_x64`` the iterate and samples are float64, but drawing in
    float32 first keeps the random numbers the same as in float32 mode, so
    float32 and float64 solves of the same seed differ only by rounding.
    """
    check_generator(generator)
    if generator == "threefry":
        z = jax.random.normal(key, shape, jnp.float32)
    else:
        z = _hash_normal(key, tuple(shape))
    return z.astype(jnp.result_type(float))
