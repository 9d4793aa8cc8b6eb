"""The default ``ebmbd.EBMBD`` on the UVMS task, against Table II's configured EB-MBD, at the fast budget.

Every configuration runs 128 samples x 60 steps x horizon 100 (the size of ``ebmbd.presets.UVMS_BUDGET``):

* ``table2``: ``uvms.methods()["eb-mbd"]``, the fixed emerging schedule of Table II
  (c_max = 0.1 m, kappa = 0.3, mu = 5, lambda = 2, lowest-cost output, hash noise);
* ``default``: ``ebmbd.EBMBD(num_samples=128, num_steps=60)``, every other argument at
  its default (nothing set for this task);
* ``default-threefry``: the default with ``noise="threefry"`` (JAX's stream; the default draws ``"hash"``);
* ``default-white``: the default with white noise only (``noise_correlation=0.0``).

One change to the default at a time (the factors that tell the default from ``table2``, and
candidates for the case where every first sample is clear of the box):

* ``default-lambda2``: ``temperature=2.0`` (Table II's λ);
* ``default-fixed-barrier``: Table II's fixed schedule ``presets.UVMS_BARRIER``;
* ``default-lowest-cost``: ``output_rule="lowest-cost"``;
* ``default-binding``: ``AdaptiveBarrier(calibrate="binding")``; ``default-binding-rho09`` and
  ``default-binding-rho075`` with ``target_alive`` ρ = 0.9 and 0.75;
* ``default-floor1``, ``default-floor1-linear``, ``default-floor2-linear``:
  ``AdaptiveBarrier(spread_floor=β)``, β = 1 or 2, with ``linear_close="floor"`` where named.

``--noise`` runs every configuration with that generator (the default's is ``"hash"``);
``--white`` runs every configuration that mixes white and smooth noise with white noise only.

``--layouts`` runs each on variants of the obstacle (``uvms.BoxLayout``): ``paper`` (the
box of Table II), ``ahead`` (moved 0.2 m to -y, straight ahead of the vehicle), ``far-high``
(0.15 m further and 0.1 m higher), ``window-0.18`` and ``window-0.12`` (the window's side),
``turned`` (a quarter turn: the window faces -y).

Success = wrist inside the box at x_H and g >= 0 at every state; collided = g < 0 at
some state of the returned plan (``SolveResult.extras["clearance"]``, every state
x_0..x_H). Intervals are Wilson's 95 %.

Usage::

    python studies/uvms_default.py --seeds 0:50 [--configs table2,default,default-threefry] [--noise threefry]
    python studies/uvms_default.py --seeds 0:10 --configs table2,default \\
        --layouts ahead,far-high,window-0.18,window-0.12,turned
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ebmbd
from ebmbd import presets
from ebmbd.envs import uvms
from ebmbd.experiments import suite
from ebmbd.experiments.common import wilson_interval
from ebmbd.noise import GENERATORS

SAMPLES, STEPS = presets.UVMS_BUDGET["num_samples"], presets.UVMS_BUDGET["num_steps"]


LAYOUTS = {
    "paper": None,
    "ahead": uvms.BoxLayout(shift=(0.0, -0.2, 0.0)),
    "far-high": uvms.BoxLayout(shift=(0.15, 0.0, 0.1)),
    "window-0.18": uvms.BoxLayout(window=0.18),
    "window-0.12": uvms.BoxLayout(window=0.12),
    "turned": uvms.BoxLayout(quarter_turns=1),
}


def configs() -> dict:
    return {
        "table2": uvms.methods()["eb-mbd"],
        "default": ebmbd.EBMBD(num_samples=SAMPLES, num_steps=STEPS),
        "default-threefry": ebmbd.EBMBD(num_samples=SAMPLES, num_steps=STEPS, noise="threefry"),
        # one factor of Table II's configuration at a time, on top of the default
        "default-lambda2": ebmbd.EBMBD(num_samples=SAMPLES, num_steps=STEPS, temperature=2.0),
        "default-fixed-barrier": ebmbd.EBMBD(
            num_samples=SAMPLES, num_steps=STEPS, barrier=presets.UVMS_BARRIER
        ),
        "default-lowest-cost": ebmbd.EBMBD(num_samples=SAMPLES, num_steps=STEPS, output_rule="lowest-cost"),
        "default-binding": ebmbd.EBMBD(
            num_samples=SAMPLES, num_steps=STEPS, barrier=ebmbd.AdaptiveBarrier(calibrate="binding")
        ),
        "default-binding-rho09": ebmbd.EBMBD(
            num_samples=SAMPLES,
            num_steps=STEPS,
            barrier=ebmbd.AdaptiveBarrier(calibrate="binding", target_alive=0.9),
        ),
        "default-binding-rho075": ebmbd.EBMBD(
            num_samples=SAMPLES,
            num_steps=STEPS,
            barrier=ebmbd.AdaptiveBarrier(calibrate="binding", target_alive=0.75),
        ),
        "default-floor1-linear": ebmbd.EBMBD(
            num_samples=SAMPLES,
            num_steps=STEPS,
            barrier=ebmbd.AdaptiveBarrier(spread_floor=1.0, linear_close="floor"),
        ),
        "default-floor2-linear": ebmbd.EBMBD(
            num_samples=SAMPLES,
            num_steps=STEPS,
            barrier=ebmbd.AdaptiveBarrier(spread_floor=2.0, linear_close="floor"),
        ),
        "default-floor1": ebmbd.EBMBD(
            num_samples=SAMPLES, num_steps=STEPS, barrier=ebmbd.AdaptiveBarrier(spread_floor=1.0)
        ),
        # half the samples with noise smoothed over 10 steps (the suite's eb-mbd-smooth-half)
        "default-smooth-half": ebmbd.EBMBD(
            num_samples=SAMPLES, num_steps=STEPS, noise_correlation=10.0, correlated_fraction=0.5
        ),
        # the default without its smooth samples (the suite's eb-mbd-white)
        "default-white": suite.methods(SAMPLES, STEPS)["eb-mbd-white"],
    }


def solve_and_score(problem, method, seeds: list[int]) -> tuple:
    """``solve_batch`` over ``seeds``: the result, success (S,), collided (S,) (any state with
    g < 0), the success rate's 95 % Wilson interval and the wall seconds."""
    t0 = time.perf_counter()
    r = ebmbd.solve_batch(problem, method, seeds=seeds)
    success = np.asarray(r.success, bool)
    collided = np.min(np.asarray(r.extras["clearance"]), axis=-1) < 0
    ci = wilson_interval(int(success.sum()), len(seeds))
    return r, success, collided, ci, time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="0:50", help="A:B, the solve seeds A..B-1")
    p.add_argument("--configs", default="table2,default")
    p.add_argument("--noise", choices=GENERATORS, default=None, help="every config with this generator")
    p.add_argument("--white", action="store_true", help="every config that mixes in smooth noise: white only")
    p.add_argument("--layouts", default="paper", help="comma-separated, of " + ",".join(LAYOUTS))
    a = p.parse_args()
    lo, hi = (int(v) for v in a.seeds.split(":"))
    seeds = range(lo, hi)
    table = configs()
    if a.noise is not None:
        table = {k: suite.with_noise(m, a.noise) for k, m in table.items()}
    table = {k: suite.with_white(m, a.white) for k, m in table.items()}
    names = a.configs.split(",")
    unknown = [n for n in names if n not in table]
    if unknown:
        raise SystemExit(f"unknown configs {unknown}; choose from {', '.join(table)}")
    layouts = a.layouts.split(",")
    bad = [n for n in layouts if n not in LAYOUTS]
    if bad:
        raise SystemExit(f"unknown layouts {bad}; choose from {', '.join(LAYOUTS)}")
    print(f"UVMS, fast budget {SAMPLES} samples x {STEPS} steps, seeds {lo}-{hi - 1}")
    for layout in layouts:
        problem = uvms.problem(layout=LAYOUTS[layout])
        for name in names:
            r, success, collided, ci, seconds = solve_and_score(problem, table[name], seeds)
            print(
                f"{layout:11s} {name:13s} success {100 * success.mean():3.0f} % [{100 * ci[0]:.0f}-"
                f"{100 * ci[1]:.0f}]  collided {100 * collided.mean():3.0f} %  feasible "
                f"{100 * np.mean(r.feasible):3.0f} %  cost {np.mean(r.cost):6.1f}  final distance "
                f"{np.mean(r.extras['final_distance']):.3f} m  ({seconds:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
