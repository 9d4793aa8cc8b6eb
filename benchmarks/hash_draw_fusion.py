"""The hash generator's draw inside a fused sampling step: ``python benchmarks/hash_draw_fusion.py``.

``ebmbd.noise`` draws hash normals in pairs (Box-Muller) and concatenates the two halves.
Alone that costs about 1.5 ns a number, but when XLA fuses the draw with its consumer, the
samples ``x / sqrt(ᾱ) + σ z`` of ``MBD.sample`` (a broadcast add of the iterate), the fused loop
picks an operand of the concatenation per element and the draw runs several times slower. This
script prints, best of 30 calls, for the UVMS decision batch (700 x 100 x 11, Table II at the
paper's budget) and a Table I chunk (1750 x 70 x 2):

* the draw alone and fused with ``* σ + x``, as the library draws it (pairs);
* the same for an elementwise form defined here (every number computes its own pair and
  selects its half: twice the arithmetic, no concatenation; equal to the library's draw to
  5e-7, not bit for bit);
* and the 50-seed Table I batch of the default ``EBMBD(num_samples=350, num_steps=100)`` with
  each form, alternating, in one process (seconds per trajectory, best and median of 7).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import ebmbd
from ebmbd import noise, solver
from ebmbd.envs import obstacles2d

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time  # noqa: E402


def elementwise_normal(key, shape: tuple[int, ...]) -> jnp.ndarray:
    """The hash normals of ``noise`` for ``shape``, each number computing its own Box-Muller pair."""
    size = math.prod(shape)
    pairs = (size + 1) // 2
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    words = key.reshape(-1).astype(jnp.uint32)
    k1, k2 = words[0], words[-1]
    i = jax.lax.iota(jnp.uint32, size)
    second = i >= pairs
    p = jnp.where(second, i - pairs, i)

    def bits(c):
        return noise._lowbias32(noise._lowbias32(c ^ k1) ^ k2)

    w0, w1 = bits(p), bits(p + jnp.uint32(pairs))
    u = ((w0 >> 9) * 2 + 1).astype(jnp.float32) * jnp.float32(2.0**-24)
    angle = (w1 >> 10).astype(jnp.float32) * jnp.float32(0.5 * math.pi * 2.0**-22)
    sin, cos = noise._sin_cos_quarter(angle)
    radius = jnp.sqrt(-2.0 * jnp.log(u))
    z1 = jnp.where((w1 & 1) == 1, -radius, radius) * cos
    z2 = jnp.where((w1 & 2) == 2, -radius, radius) * sin
    return jnp.where(second, z2, z1).reshape(shape)


def best_ms(fn, *args, calls: int = 30) -> float:
    """Best of ``calls`` runs after a warm-up, in milliseconds."""
    return 1e3 * best_time(fn, *args, repeats=calls)


def main() -> None:
    key = jax.random.PRNGKey(3)
    forms = {"pairs (the library's)": noise._hash_normal, "elementwise": elementwise_normal}
    for shape in [(700, 100, 11), (1750, 70, 2)]:
        x = jnp.asarray(np.random.default_rng(0).normal(size=shape[1:]).astype(np.float32))
        diff = float(
            jnp.max(
                jnp.abs(
                    noise._hash_normal(key, shape) - jax.jit(elementwise_normal, static_argnums=1)(key, shape)
                )
            )
        )
        print(f"{shape}: the two forms differ by at most {diff:.1e}")
        for name, form in forms.items():
            alone = best_ms(jax.jit(lambda k, form=form, shape=shape: form(k, shape)), key)
            fused = best_ms(jax.jit(lambda k, x, form=form, shape=shape: form(k, shape) * 0.7 + x), key, x)
            print(f"   {name:22s} alone {alone:6.2f} ms, fused with * s + x {fused:6.2f} ms")

    problem, seeds = obstacles2d.problem(), list(range(50))
    method = ebmbd.EBMBD(num_samples=350, num_steps=100)
    runs, library = {}, noise._hash_normal
    for name, form in forms.items():
        noise._hash_normal = form
        solver.clear_cache()
        fn, _, sharding, batch = solver._compiled(problem, method, len(seeds), False)
        keys = solver._keys(seeds + [seeds[-1]] * (batch - len(seeds)))
        if sharding is not None:
            keys = jax.device_put(keys, sharding)
        out = jax.block_until_ready(fn(keys))
        runs[name] = (fn, keys, out)
    noise._hash_normal = library
    solver.clear_cache()
    times = {name: [] for name in runs}
    for _ in range(7):
        for name, (fn, keys, _) in runs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(keys))
            times[name].append((time.perf_counter() - t0) / len(seeds))
    for name, (_, _, out) in runs.items():
        t = times[name]
        print(
            f"Table I, the default, {name:22s}: {min(t):.4f} s/traj best, {np.median(t):.4f} median; "
            f"feasible {100 * np.mean(np.asarray(out['feasible'])[: len(seeds)]):.0f} %, "
            f"cost {np.mean(np.asarray(out['cost'])[: len(seeds)]):.2f}"
        )


if __name__ == "__main__":
    main()
