"""What smooth sampling noise costs: ``python benchmarks/smooth_draw.py``.

Times one step's noise draw, vmapped over ``--seeds`` seeds of N x H x d (Table I's 350 x 70 x 2
by default), on one CPU device, best of ``--repeats``:

* ``white``: the default's hash normals;
* ``mixture (library)``: ``EBMBD(noise_correlation=10.0, correlated_fraction="adaptive")``'s draw at
  f = 0.5: the white normals, every sample smoothed by the H x H unit-norm Gaussian kernel (ℓ = 10),
  and the smooth rows selected;
* ``Karhunen-Loeve r``: a draw with the same covariance to truncation, not in the library: the
  smooth rows are A w, w the first r normals of each sample along the horizon and A (H x r) the
  kernel covariance's leading eigenvectors scaled by the square roots of their eigenvalues
  (r = the count above 1e-6 of the largest eigenvalue), so a smooth row costs 2 H r
  multiply-adds per coordinate instead of 2 H². Its largest relative variance error is printed.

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
from ebmbd.methods.mbd import smooth_rows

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
    white = ebmbd.EBMBD(num_samples=n, num_steps=100)
    mix = ebmbd.EBMBD(
        num_samples=n, num_steps=100, noise_correlation=a.length, correlated_fraction="adaptive"
    )
    keys = jnp.stack([jax.random.PRNGKey(i) for i in range(a.seeds)])
    half = jnp.full((a.seeds,), 0.5, jnp.float32)

    t = np.arange(h, dtype=np.float64)
    k = np.exp(-((t[:, None] - t[None, :]) ** 2) / (2.0 * a.length**2))
    k /= np.sqrt((k * k).sum(axis=1, keepdims=True))
    lam, vec = np.linalg.eigh(k @ k.T)
    lam, vec = lam[::-1], vec[:, ::-1]
    r = int((lam > lam[0] * 1e-6).sum())
    basis = vec[:, :r] * np.sqrt(lam[:r])
    variance_error = float(np.max(np.abs((basis**2).sum(axis=1) - 1.0)))
    a_kl = jnp.asarray(basis, jnp.float32)

    def kl(key, f):
        z = white.draw_noise(key, (n, h, d))
        smooth = jnp.einsum("tr,nrd->ntd", a_kl, z[:, :r])
        return jnp.where(smooth_rows(n, f)[:, None, None], smooth, z)

    draws = {
        "white": lambda key, f: white.draw_noise(key, (n, h, d)),
        "mixture (library)": lambda key, f: mix.draw_noise(key, (n, h, d), f),
        f"Karhunen-Loeve r = {r}": kl,
    }
    print(
        f"noise draw, {a.seeds} seeds x {n} x {h} x {d}, {jax.devices()[0]}, best of {a.repeats}; "
        f"Karhunen-Loeve largest relative variance error {variance_error:.1e}"
    )
    base = None
    for name, draw in draws.items():
        fn = jax.jit(jax.vmap(draw))
        ms = 1e3 * best_time(fn, keys, half, repeats=a.repeats)
        base = base or ms
        print(f"  {name:28s} {ms:7.3f} ms   {ms / base:5.2f} x white")


if __name__ == "__main__":
    main()
