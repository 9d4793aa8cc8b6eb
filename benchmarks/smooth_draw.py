"""What smooth sampling noise costs: ``python benchmarks/smooth_draw.py``.

Times one step's noise draw, vmapped over ``--seeds`` seeds of N x H x d (Table I's 350 x 70 x 2
by default), on one CPU device, best of ``--repeats``:

* ``white``: hash normals only (``EBMBD(noise_correlation=0.0)``);
* ``mixture (library)``: the default ``EBMBD``'s draw at f = 0.5: the white normals, the smooth
  rows drawn in Karhunen-Loeve form A w (``ebmbd.methods.mbd.correlated``: w the first r normals of
  each sample along the horizon, A (H x r) the kernel covariance's leading eigenvectors scaled by
  the square roots of their eigenvalues), and the smooth rows selected;
* ``mixture, kernel K z``: the same mixture with every sample smoothed by the H x H unit-norm
  Gaussian kernel itself (ℓ = 10; the same covariance, 2 H² instead of 2 H r multiply-adds per
  coordinate). The largest difference of the two covariances is printed;
* two other forms of the library's A w (the same numbers up to float32 rounding): a broadcast
  multiply and sum over r, which XLA can fuse with the selection, and one GEMM of the samples'
  first r steps against kron(Aᵀ, I_d), which needs no transpose.

Prints milliseconds per draw and the ratio to ``white``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import ebmbd
from ebmbd.methods.mbd import smooth_rows, smoothing_basis, smoothing_kernel

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=25)
    p.add_argument("--samples", type=int, default=350)
    p.add_argument("--horizon", type=int, default=70)
    p.add_argument("--dim", type=int, default=2)
    p.add_argument("--length", type=float, default=10.0, help="ℓ of the kernel")
    p.add_argument("--repeats", type=int, default=30)
    a = p.parse_args()
    n, h, d = a.samples, a.horizon, a.dim
    white = ebmbd.EBMBD(num_samples=n, num_steps=100, noise_correlation=0.0)
    mix = ebmbd.EBMBD(
        num_samples=n, num_steps=100, noise_correlation=a.length, correlated_fraction="adaptive"
    )
    keys = jnp.stack([jax.random.PRNGKey(i) for i in range(a.seeds)])
    half = jnp.full((a.seeds,), 0.5, jnp.float32)

    k = smoothing_kernel(h, a.length)
    basis = smoothing_basis(h, a.length)
    covariance_error = float(np.max(np.abs(basis @ basis.T - k @ k.T)))
    r = basis.shape[1]
    kernel = jnp.asarray(k, jnp.float32)
    a32 = jnp.asarray(basis, jnp.float32)
    kron = jnp.asarray(np.kron(basis.T, np.eye(d)), jnp.float32)  # (r d, H d)

    def mixture(smooth):
        """A draw: white normals z, the rows ``smooth_rows`` picks replaced by ``smooth(z)``."""

        def draw(key, f):
            z = white.draw_noise(key, (n, h, d))
            return jnp.where(smooth_rows(n, f)[:, None, None], smooth(z), z)

        return draw

    draws = {
        "white": lambda key, f: white.draw_noise(key, (n, h, d)),
        f"mixture (library, r = {r})": lambda key, f: mix.draw_noise(key, (n, h, d), f),
        "mixture, kernel K z": mixture(lambda z: jnp.einsum("tj,njd->ntd", kernel, z)),
        "A w as broadcast and sum": mixture(
            lambda z: jnp.sum(a32[None, :, :, None] * z[:, None, :r, :], axis=2)
        ),
        "A w as one GEMM, kron(Aᵀ, I)": mixture(
            lambda z: (z[:, :r, :].reshape(n, r * d) @ kron).reshape(n, h, d)
        ),
    }
    print(
        f"noise draw, {a.seeds} seeds x {n} x {h} x {d}, {jax.devices()[0]}, best of {a.repeats}; "
        f"largest covariance difference, Karhunen-Loeve against K Kᵀ: {covariance_error:.1e}"
    )
    base = None
    for name, draw in draws.items():
        fn = jax.jit(jax.vmap(draw))
        ms = 1e3 * best_time(fn, keys, half, repeats=a.repeats)
        base = base or ms
        print(f"  {name:30s} {ms:7.3f} ms   {ms / base:5.2f} x white")


if __name__ == "__main__":
    main()
