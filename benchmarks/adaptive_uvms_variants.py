"""Exploration for issue 5: variants of ``AdaptiveBarrier`` on the UVMS task, against the fixed schedule.

With its defaults the adaptive schedule calibrates c_max = 0 on UVMS (every first
sample is clear of the box), so the barrier is hard from the start and the iterate
stays outside. These variants keep a c_max floor proportional to the spread of the
first step's margins, ``spread`` x σ_g, and optionally cap the tightening at a linear
rate, c_max / (close_at S) per step, so that the offset cannot vanish in one step
while every sample is alive. They are not part of the library: this script only
measures whether such a change would close the gap to the fixed schedule.

Usage::

    python benchmarks/adaptive_uvms_variants.py --seeds 10     # about 5 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax.numpy as jnp
import numpy as np

import ebmbd
from ebmbd.barriers import AdaptiveBarrier, AdaptiveState, aggregate_margin
from ebmbd.envs import uvms


@dataclasses.dataclass(frozen=True)
class FlooredAdaptive(AdaptiveBarrier):
    """AdaptiveBarrier with c_max >= ``spread`` σ_g(step 0) and, if ``linear``, a linear tightening cap."""

    spread: float = 0.0
    linear: bool = False

    def update(self, state, k, num_steps, constraints, alive_fraction):
        new = super().update(state, k, num_steps, constraints, alive_fraction)
        g = aggregate_margin(constraints)
        finite = jnp.isfinite(g)
        n = jnp.maximum(jnp.sum(finite), 1)
        gf = jnp.where(finite, g, 0.0)
        sigma = jnp.sqrt(jnp.sum(jnp.where(finite, (gf - jnp.sum(gf) / n) ** 2, 0.0)) / n)
        first = jnp.asarray(k) == 0
        c_max = jnp.where(first, jnp.maximum(new.c_max, self.spread * sigma), new.c_max)
        envelope = self.envelope(c_max, k + 1, num_steps)
        c_next = jnp.where(first, jnp.minimum(envelope, jnp.maximum(new.offset, c_max)), new.offset)
        if self.linear:
            floor = jnp.where(first, c_max, state.offset) - c_max / (self.close_at * num_steps)
            c_next = jnp.maximum(c_next, jnp.minimum(floor, envelope))
        return AdaptiveState(jnp.float32(c_next), new.hardness, jnp.float32(c_max))


VARIANTS = {
    "adaptive (defaults)": AdaptiveBarrier(),
    "floor 0.5 sigma, linear cap": FlooredAdaptive(spread=0.5, linear=True),
    "floor 1 sigma": FlooredAdaptive(spread=1.0),
    "floor 1 sigma, linear cap": FlooredAdaptive(spread=1.0, linear=True),
    "floor 2 sigma": FlooredAdaptive(spread=2.0),
    "floor 2 sigma, linear cap": FlooredAdaptive(spread=2.0, linear=True),
    "floor 3 sigma, linear cap": FlooredAdaptive(spread=3.0, linear=True),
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
