"""White and smooth sampling noise in a proportion the samples set, on the suite's 2D families.

``EBMBD(noise_correlation=10.0, correlated_fraction=0.5)`` draws half its samples with noise
smoothed over ℓ steps and half white; on the suite it finds the side gap of the narrow point
mass's wall and loses arrival on the cluttered unicycle (docs/suite-studies.md). Here the fraction f of
smooth samples is part of the method's state and follows what the samples show: after each step
f is moved towards the share of the step's weight that the smooth samples carry,

    f <- clip((1 - r) f + r Σ_{i smooth} w_i, f_min, f_max),

the cross-entropy (EM) update of a two-component mixture's proportion, damped by r = ``rate``
and kept inside [f_min, f_max] so that neither kind of noise disappears. Everything else is the
default's (hash noise, spread temperature, AdaptiveBarrier). Configurations are named
``mix<ℓ>/<f₀>/<r>/<f_min>``, f_max = 1 - f_min; the measure is
``studies/default_probe.py``'s (tune seeds, 350 x 100, arrived = feasible and within 0.5).
The library's default ``EBMBD(noise_correlation=10.0, correlated_fraction="adaptive")``
(``--baselines default``) is ``mix10/0.5/0.5/0.1``, plan for plan; ``--baselines white`` is the
default with white noise only (the suite's ``eb-mbd-white``).

Usage::

    python studies/default_adaptive_mix.py --seeds 40 --configs 10/0.5/0.5/0.1,10/0.5/0.2/0.02
    python studies/default_adaptive_mix.py --split test --skip 60 --seeds 60 --baselines white \\
        --configs 10/0.5/0.5/0.1   # test seeds 121, 123, ..., 239
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import ebmbd
from ebmbd.envs import families as F
from ebmbd.experiments import suite
from ebmbd.methods.mbd import EBMBD

sys.path.insert(0, str(Path(__file__).parent))
import default_probe  # noqa: E402


@dataclass(frozen=True)
class AdaptiveMix(EBMBD):
    """``EBMBD(noise_correlation=ℓ, correlated_fraction="adaptive")`` with its constants f₀, r and
    f_min as fields (the library's are ``ebmbd.methods.mbd.MIX_START``, ``MIX_RATE``, ``MIX_MIN``;
    with those values the two give the same plans bit for bit)."""

    noise_correlation: float = 10.0
    correlated_fraction: Any = "adaptive"
    mix_start: float = 0.5
    mix_rate: float = 0.5
    mix_min: float = 0.1

    def mixture_constants(self) -> tuple[float, float, float]:
        return self.mix_start, self.mix_rate, self.mix_min


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=20, help="the first N tune seeds of each family")
    p.add_argument("--configs", default="10/0.5/0.2/0.1", help="ℓ/f₀/r/f_min, comma-separated")
    p.add_argument("--families", default=",".join(F.family_names(scale_variants=False, blackbox=False)))
    p.add_argument(
        "--baselines",
        default="white,half",
        help="of white (eb-mbd-white), half (ℓ = 10, f = 0.5), default (the library's, this mixture)",
    )
    p.add_argument("--split", choices=("tune", "test"), default="tune")
    p.add_argument("--samples", type=int, default=350, help="N of every configuration (350: the suite's)")
    p.add_argument("--skip", type=int, default=0, help="leave out the split's first SKIP seeds")
    a = p.parse_args()
    size = {"num_samples": a.samples, "num_steps": 100}
    known = {
        "white": suite.methods(a.samples, 100)["eb-mbd-white"],
        "half": ebmbd.EBMBD(**size, noise_correlation=10.0, correlated_fraction=0.5),
        "default": ebmbd.EBMBD(**size),
    }
    table = {name: known[name] for name in a.baselines.split(",") if name}
    for spec in filter(None, a.configs.split(",")):
        ell, f0, rate, fmin = (float(v) for v in spec.split("/"))
        table[f"mix{spec}"] = AdaptiveMix(
            **size, noise_correlation=ell, mix_start=f0, mix_rate=rate, mix_min=fmin
        )
    default_probe.report_missed(a.families, a.seeds, table, ",".join(table), a.split, a.skip)


if __name__ == "__main__":
    main()
