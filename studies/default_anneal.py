"""The spread temperature's λ_q annealed over the reverse process, on the suite's 2D families.

The default weights the samples by ``temperature="spread"`` with a fixed λ_q = 0.1 (the sample
at the median has logit -1/λ_q). Here λ_q runs geometrically from λ₀ at the first reverse step
to λ₁ at the last, λ_q(p) = λ₀^(1 - p^a) λ₁^(p^a) (p the progress, a = ``power``): soft weights
early (λ₀ > λ₁, an iterate that averages more of the samples while the noise is large) or
greedy ones (λ₀ < λ₁). Everything else is the default's. Configurations are named
``ann<λ₀>/<λ₁>/<a>``; the measure is ``studies/default_probe.py``'s (tune seeds, 350 x 100).

Usage::

    python studies/default_anneal.py --seeds 20 --configs 1/0.1/1,0.3/0.1/1,1/0.1/0.5 \\
        --families circles-cluttered/unicycle/dist-quad,narrow/point/dist-quad
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp

import ebmbd
from ebmbd.diffusion import progress
from ebmbd.envs import families as F
from ebmbd.methods.mbd import EBMBD, rescaled_cost, spread_weights
from ebmbd.problems import Evaluation

sys.path.insert(0, str(Path(__file__).parent))
import default_probe  # noqa: E402


@dataclass(frozen=True)
class AnnealedSpread(EBMBD):
    """The default EB-MBD with λ_q annealed from ``lam_start`` to ``lam_end`` (module doc)."""

    lam_start: float = 1.0
    lam_end: float = 0.1
    power: float = 1.0

    def weights(self, state, k: jax.Array, evaluation: Evaluation, j_hat: jax.Array) -> jax.Array:
        alive = jnp.isfinite(j_hat)
        p = progress(k, self.num_steps) ** self.power
        lam = self.lam_start ** (1.0 - p) * self.lam_end**p
        j_auto = rescaled_cost(evaluation.cost, j_hat, alive)
        return spread_weights(j_auto, jnp.zeros_like(j_auto), alive, self.spread_quantile, lam)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=20, help="the first N tune seeds of each family")
    p.add_argument("--configs", default="1/0.1/1,0.3/0.1/1,1/0.1/0.5", help="λ₀/λ₁/a, comma-separated")
    p.add_argument("--families", default=",".join(F.family_names(scale_variants=False, blackbox=False)))
    a = p.parse_args()
    size = {"num_samples": 350, "num_steps": 100}
    table = {"default": ebmbd.EBMBD(**size, noise_correlation=0.0)}
    for spec in a.configs.split(","):
        lam0, lam1, power = (float(v) for v in spec.split("/"))
        table[f"ann{spec}"] = AnnealedSpread(
            **size, noise_correlation=0.0, lam_start=lam0, lam_end=lam1, power=power
        )
    default_probe.report_missed(a.families, a.seeds, table, ",".join(table))


if __name__ == "__main__":
    main()
