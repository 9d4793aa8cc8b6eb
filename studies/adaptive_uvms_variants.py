"""``AdaptiveBarrier`` options on the UVMS task, against the fixed schedule of Table II.

On most UVMS seeds at least 90 % of the first samples are clear of the box, so the quantile calibration gives
c_max = 0: no emergence, a barrier hard from the start, and the iterate stays
outside. ``spread_floor`` = β then sets c_max = β σ_g of the first step's margins
(the default is β = 0, the quantile alone), and ``linear_close`` caps the
tightening at c_max / (close_at S) per step. Each configuration runs at the fast
budget of ``uvms.methods()`` (its temperature, output rule and noise too).

Usage::

    python studies/adaptive_uvms_variants.py --seeds 50     # about 20 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

import ebmbd
from ebmbd.barriers import AdaptiveBarrier
from ebmbd.envs import uvms

VARIANTS = {
    "adaptive, defaults": AdaptiveBarrier(),
    "spread_floor 0.5": AdaptiveBarrier(spread_floor=0.5),
    "spread_floor 1": AdaptiveBarrier(spread_floor=1.0),
    "spread_floor 2": AdaptiveBarrier(spread_floor=2.0),
    "spread_floor 1, linear_close": AdaptiveBarrier(spread_floor=1.0, linear_close=True),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=10)
    a = p.parse_args()
    prob = uvms.problem()
    fixed = uvms.methods()["eb-mbd"]  # budget, temperature, output rule and noise of Table II's fast run
    seeds = range(a.seeds)
    runs = {"fixed schedule (uvms.methods())": fixed}
    runs.update({name: dataclasses.replace(fixed, barrier=bar) for name, bar in VARIANTS.items()})
    for name, method in runs.items():
        t0 = time.perf_counter()
        r = ebmbd.solve_batch(prob, method, seeds=seeds)
        print(
            f"{name:32s} success {100 * np.mean(r.success):3.0f} %  cost {np.mean(r.cost):6.1f}  "
            f"c after step 0 {np.mean(np.asarray(r.history.offset)[:, 1]):.3f} m  "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
