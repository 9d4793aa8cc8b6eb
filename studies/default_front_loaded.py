"""Research probe: the default EB-MBD with its samples front-loaded, at the same total budget.

    PYTHONPATH=src python studies/default_front_loaded.py --seeds 30 \\
        --families circles-cluttered/unicycle/dist-quad --configs default,front-a,front-b

The default spends N = 350 samples at each of its S = 100 steps. Where it misses, the
early steps (large noise) chose a corridor that the later ones cannot leave, and 10x the
samples finds arriving plans on most misses. A front-loaded schedule spends more samples
early and fewer late, with the same 35 000 evaluations in all:

* ``front-a``: 1400 samples for the first 10 steps, 700 for the next 10, 175 for the last 80;
* ``front-b``: 700 for the first 20 steps, 350 for the next 40, 175 for the last 40;
* ``front-c``: 3500 (10x) for the first 5 steps, 175 for the other 95 (34 125 evaluations);
* ``front-d``: 1750 for the first 10 steps, 175 for the other 90 (33 250 evaluations);

and, for reference, ``default-10x``: 3500 samples at every step (350 000 evaluations).

The probe draws the largest count at every step and keeps only the step's own: the n_k drawn
samples are repeated to fill the N_max rows (N_max / n_k copies of each, so the weighted mean
and the quantiles are those of the n_k samples, and the solver's best-sample record sees no
other sample). So its wall times are not those of a real front-loaded solve; only the
outcomes are measured. TUNE seeds only.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax.numpy as jnp
import numpy as np
from default_probe import report_missed  # studies/ is on the path when a study runs as a script

import ebmbd


@dataclasses.dataclass(frozen=True)
class FrontLoadedEBMBD(ebmbd.EBMBD):
    """EB-MBD whose step k uses n_k samples: ``phases`` = ((steps, samples), ...), N_max = num_samples."""

    phases: tuple = ((10, 1400), (10, 700), (80, 175))

    def __post_init__(self):
        super().__post_init__()
        if sum(s for s, _ in self.phases) != self.num_steps:
            raise ValueError("the phases' steps must add up to num_steps")
        if any(self.num_samples % n for _, n in self.phases):
            raise ValueError("every phase's sample count must divide num_samples")

    def sample(self, state, k, key, shape):
        x = super().sample(state, k, key, shape)
        ends = np.cumsum([s for s, _ in self.phases])
        counts = jnp.asarray([n for _, n in self.phases], jnp.int32)
        n_k = counts[jnp.minimum(jnp.searchsorted(jnp.asarray(ends), k, side="right"), len(ends) - 1)]
        return x[jnp.arange(x.shape[0]) % n_k]


def configs() -> dict:
    return {
        "default": ebmbd.EBMBD(num_samples=350, num_steps=100, noise_correlation=0.0),
        "front-a": FrontLoadedEBMBD(
            num_samples=1400, num_steps=100, noise_correlation=0.0, phases=((10, 1400), (10, 700), (80, 175))
        ),
        "front-b": FrontLoadedEBMBD(
            num_samples=700, num_steps=100, noise_correlation=0.0, phases=((20, 700), (40, 350), (40, 175))
        ),
        "front-c": FrontLoadedEBMBD(
            num_samples=3500, num_steps=100, noise_correlation=0.0, phases=((5, 3500), (95, 175))
        ),
        "front-d": FrontLoadedEBMBD(
            num_samples=1750, num_steps=100, noise_correlation=0.0, phases=((10, 1750), (90, 175))
        ),
        "default-10x": ebmbd.EBMBD(num_samples=3500, num_steps=100, noise_correlation=0.0),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--configs", default="default,front-a,front-b")
    ap.add_argument("--families", default="circles-cluttered/unicycle/dist-quad,narrow/point/dist-quad")
    ap.add_argument("--seeds", type=int, default=10, help="number of tune seeds per family")
    a = ap.parse_args()
    cfg = configs()
    for name in a.configs.split(","):
        m = cfg[name]
        phases = getattr(m, "phases", ((m.num_steps, m.num_samples),))
        total = sum(s * n for s, n in phases)
        print(f"{name}: phases {phases}, {total} evaluations", flush=True)
    report_missed(a.families, a.seeds, cfg, a.configs)


if __name__ == "__main__":
    main()
