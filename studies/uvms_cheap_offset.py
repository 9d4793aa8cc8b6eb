"""Offsets that keep the cheapest samples alive: an AdaptiveBarrier variant probed on UVMS.

On the UVMS task the default ``ebmbd.EBMBD`` succeeds less often than Table II's fixed schedule,
because on most seeds nearly every first sample clears the box, so ``AdaptiveBarrier`` calibrates
c_max = 0 and the barrier is hard from the first step (``docs/suite.md``). Yet the cheapest of
those first samples, the ones that reach towards the target, are often the ones that touch the
box. This probe lets the offset read the cost as well, in a subclass defined here (the library is
unchanged; the method passes J to the barrier's update):

* c_cheap = max(0, -Q(g over the fraction ``cheap_fraction`` of the samples with the lowest J)),
  the quantile that keeps ``cheap_alive`` of those cheapest samples alive;
* ``ca-calib``: c_max = max(the default's calibration, c_cheap of the first step);
* ``ca-track``: also c_req = max(c_req, c_cheap) at every step (the offset keeps the cheapest
  samples alive while the envelope allows);
* ``ca-law``: c_max as ``ca-calib``, then c = c_max (1 - p^0.3), the paper's front-loaded law,
  whatever the samples show; ``ca-law-r09``: the same with ``cheap_alive`` = 0.9.

Usage (tune seeds 100-129 of ``studies/uvms_default.py``, the fast budget)::

    python studies/uvms_cheap_offset.py --seeds 100:130 --configs ca-calib,ca-track,ca-law,ca-law-r09
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ebmbd import barriers, quantiles
from ebmbd.barriers import AdaptiveBarrier, AdaptiveState, aggregate_margin
from ebmbd.envs import uvms
from ebmbd.methods.mbd import EBMBD

sys.path.insert(0, str(Path(__file__).parent))
import uvms_default  # noqa: E402


@dataclass(frozen=True)
class CheapAliveBarrier(AdaptiveBarrier):
    """``AdaptiveBarrier`` whose offsets may also keep the cheapest samples alive (module doc)."""

    cheap_fraction: float = 0.1
    cheap_alive: float = 0.5
    track: bool = False
    law: float = 0.0  # > 0: c = c_max (1 - p^law) after the calibration

    def cheap_offset(self, g, cost):
        cost = jnp.where(jnp.isfinite(cost), cost, jnp.inf)
        cheap = cost <= quantiles.quantile(cost, self.cheap_fraction, method="lower")
        level = (1.0 - self.cheap_alive) * self.cheap_fraction
        c = jnp.maximum(0.0, -barriers._finite_quantile(jnp.where(cheap, g, jnp.inf), level))
        return jnp.where(jnp.isfinite(c), c, 0.0)

    def update_with_costs(self, state, k, num_steps, constraints, alive_fraction, cost) -> AdaptiveState:
        g = aggregate_margin(constraints)
        g = jnp.where(jnp.isnan(g), -jnp.inf, g)
        sigma_g = barriers.margin_spread(g)
        c_cheap = self.cheap_offset(g, cost)
        calibrated = jnp.maximum(
            barriers.calibrated_c_max(g, sigma_g, self.initial_alive, self.spread_floor), c_cheap
        )
        first = jnp.asarray(k) == 0
        c_max = jnp.where(first, calibrated, state.c_max)
        c_now = jnp.where(first, c_max, state.offset)
        c_req = barriers.alive_offset(g, self.target_alive)
        if self.track:
            c_req = jnp.maximum(c_req, c_cheap)
        c_next = barriers.next_offset(
            c_now,
            c_req,
            barriers.alive_offset(g, self.min_alive),
            self.envelope(c_max, k + 1, num_steps, state.start),
            self.max_step(sigma_g, c_max, num_steps, False),
            back_off=self.min_alive > 0,
        )
        if self.law > 0:
            c_next = jnp.maximum(c_max * (1.0 - barriers.progress(k + 1, num_steps) ** self.law), 0.0)
        a = jnp.where(first, self.target_alive, alive_fraction)
        lag = barriers.lagging(c_req, c_next, a, self.target_alive)
        closed = barriers.progress(k + 1, num_steps) >= self.close_at
        mu_next = barriers.next_hardness(
            state.hardness,
            lag,
            closed,
            self.mu,
            self.mu_range,
            self.mu_gain,
            self.mu_decay_closed,
            hold=first,
        )
        f = jnp.float32
        return AdaptiveState(f(c_next), f(mu_next), f(c_max), f(state.start), f(0.0))


@dataclass(frozen=True)
class CostReadingEBMBD(EBMBD):
    """EB-MBD (one chain) that passes the samples' costs J to the barrier's update."""

    def step(self, state, k, samples, evaluation, problem):
        # the library's step, with its barrier update (which reads g only) replaced
        new, alive = super().step(state, k, samples, evaluation, problem)
        bstate = self.barrier.update_with_costs(
            state.barrier, k, self.num_steps, evaluation.constraints, jnp.mean(alive), evaluation.cost
        )
        return new._replace(barrier=bstate), alive


def configs() -> dict:
    n, s = uvms_default.SAMPLES, uvms_default.STEPS
    variants = {
        "ca-calib": {},
        "ca-track": {"track": True},
        "ca-law": {"law": 0.3},
        "ca-law-r09": {"law": 0.3, "cheap_alive": 0.9},
    }
    return {
        name: CostReadingEBMBD(
            num_samples=n, num_steps=s, noise_correlation=0.0, barrier=CheapAliveBarrier(**kw)
        )
        for name, kw in variants.items()
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="100:130", help="A:B, the solve seeds A..B-1")
    p.add_argument("--configs", default="ca-calib,ca-track,ca-law,ca-law-r09")
    a = p.parse_args()
    lo, hi = (int(v) for v in a.seeds.split(":"))
    seeds = list(range(lo, hi))
    table = {**uvms_default.configs(), **configs()}
    problem = uvms.problem()
    for name in a.configs.split(","):
        r, success, collided, ci, seconds = uvms_default.solve_and_score(problem, table[name], seeds)
        print(
            f"{name:12s} success {100 * success.mean():3.0f} % [{100 * ci[0]:.0f}-{100 * ci[1]:.0f}]  "
            f"collided {100 * collided.mean():3.0f} %  mean cost {np.mean(np.asarray(r.cost)):.1f}  "
            f"({seconds:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
