"""Research probe: a portfolio of reverse processes, one with white and one with smooth noise.

    PYTHONPATH=src python studies/default_portfolio.py --seeds 20 \\
        --families circles-cluttered/unicycle/dist-quad,narrow/point/dist-quad --configs default,port-w-s10

``EBMBD(chains=2)`` runs two independent reverse processes on N / 2 samples each and returns
the chain whose feasible last-step samples are cheapest. Here each chain gets its own noise:
the first white (as the default), the second smoothed along the horizon with a kernel of ℓ
steps (``ebmbd.methods.mbd.correlated``). Unlike ``correlated_fraction=0.5``, whose smooth and
white samples share one weighted mean, the two kinds never mix: the white chain is the
default at half the samples, the smooth one a second opinion, and J picks. TUNE seeds only.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax.numpy as jnp
from default_probe import report_missed  # studies/ is on the path when a study runs as a script

import ebmbd
from ebmbd.envs import families as F
from ebmbd.methods.mbd import MBD, correlated


@dataclasses.dataclass(frozen=True)
class PortfolioEBMBD(ebmbd.EBMBD):
    """``chains`` reverse processes; chain c draws noise smoothed over ``chain_correlation[c]`` steps."""

    chain_correlation: tuple = (0.0, 10.0)

    def __post_init__(self):
        super().__post_init__()
        if len(self.chain_correlation) != self.chains:
            raise ValueError("chain_correlation needs one length per chain")

    def draw_noise(self, key, shape, fraction=()):
        z = MBD.draw_noise(self, key, shape)
        m = shape[0] // self.chains
        chain = jnp.arange(shape[0]) // m
        out = z
        for c, ell in enumerate(self.chain_correlation):
            if ell > 0:
                pick = (chain == c).reshape(-1, *([1] * (z.ndim - 1)))
                out = jnp.where(pick, correlated(z, float(ell)), out)
        return out


def configs(n: int, s: int) -> dict:
    size = dict(num_samples=n, num_steps=s)
    return {
        "default": ebmbd.EBMBD(**size, noise_correlation=0.0),
        "chains2": ebmbd.EBMBD(**size, chains=2),
        **{
            f"port-w-s{ell:g}": PortfolioEBMBD(**size, chains=2, chain_correlation=(0.0, ell))
            for ell in (5.0, 10.0, 20.0)
        },
        "port-s10-s10": PortfolioEBMBD(**size, chains=2, chain_correlation=(10.0, 10.0)),
        "smooth-half": ebmbd.EBMBD(**size, noise_correlation=10.0, correlated_fraction=0.5),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--configs", default="default,port-w-s10")
    ap.add_argument("--families", default=",".join(F.family_names(scale_variants=False, blackbox=False)))
    ap.add_argument("--seeds", type=int, default=10, help="number of tune seeds per family")
    ap.add_argument("--samples", type=int, default=350)
    ap.add_argument("--steps", type=int, default=100)
    a = ap.parse_args()
    cfg = configs(a.samples, a.steps)
    report_missed(a.families, a.seeds, cfg, a.configs)


if __name__ == "__main__":
    main()
