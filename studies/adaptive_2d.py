"""Acceptance checks for ``ebmbd.AdaptiveBarrier`` (default settings, no per-task tuning).

Prints, for EB-MBD(num_samples=350, num_steps=100, temperature=0.01, barrier=AdaptiveBarrier()):

1. the 2D task at radius 0.8 and 1.0 over ``--seeds`` seeds (default 50): feasible % and
   mean cost, next to the paper's fixed schedule (c_max 0.8, κ 0.31, μ 1) on the same seeds;
2. random fields (``--fields`` fields from seed ``--first-field``, ``--field-trajectories`` seeds
   each), with the point and the unicycle dynamics: feasible %;
3. with ``--uvms N``: the UVMS success rate of the adaptive and the fixed schedule over N seeds.

Each line ends in PASS or FAIL against its criterion (docs/adaptive.md). Usage:

    python studies/adaptive_2d.py            # 2D and random fields
    python studies/adaptive_2d.py --uvms 10  # also UVMS
    python studies/adaptive_2d.py --options '{"spread_floor": 1.0, "linear_close": true}'  # non-defaults
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json

import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d, random_field

COMMON = dict(num_samples=350, num_steps=100, temperature=0.01)


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--fields", type=int, default=10, help="number of random fields")
    p.add_argument("--first-field", type=int, default=0, help="seed of the first random field")
    p.add_argument("--field-trajectories", type=int, default=10, help="seeds per random field")
    p.add_argument("--uvms", type=int, default=0, help="UVMS seeds (0 skips)")
    p.add_argument("--options", default="{}", help="AdaptiveBarrier keyword arguments as JSON (default {})")
    args = p.parse_args()
    options = json.loads(args.options)
    adaptive = ebmbd.EBMBD(**COMMON, barrier=ebmbd.AdaptiveBarrier(**options))
    fixed = ebmbd.EBMBD(**COMMON, barrier=ebmbd.presets.PAPER_2D_BARRIER)
    seeds = range(args.seeds)
    for radius in (0.8, 1.0):
        prob = obstacles2d.problem(radius=radius)
        a = ebmbd.solve_batch(prob, adaptive, seeds=seeds)
        f = ebmbd.solve_batch(prob, fixed, seeds=seeds)
        fa, ca = 100 * np.mean(a.feasible), float(np.mean(a.cost))
        print(
            f"2D r={radius}: adaptive feasible {fa:.0f} %, mean cost {ca:.2f}, "
            f"{a.runtime_s[0]:.3f} s/traj | fixed feasible {100 * np.mean(f.feasible):.0f} %, "
            f"mean cost {np.mean(f.cost):.2f}   " + verdict(fa == 100 and (radius != 0.8 or ca <= 240)),
            flush=True,
        )
    for dyn in ("point", "unicycle"):
        feas, costs = [], []
        for fs in range(args.first_field, args.first_field + args.fields):
            res = ebmbd.solve_batch(
                random_field.problem(seed=fs, dynamics=dyn), adaptive, seeds=range(args.field_trajectories)
            )
            feas.append(res.feasible)
            costs.append(res.cost)
        pct = 100 * np.mean(np.concatenate(feas))
        per = ", ".join(f"{100 * np.mean(x):.0f}" for x in feas)
        print(
            f"random fields ({dyn}, field seeds {args.first_field}-{args.first_field + args.fields - 1} x "
            f"{args.field_trajectories} seeds): "
            f"adaptive feasible "
            f"{pct:.1f} % (per field: {per}), mean cost {np.mean(np.concatenate(costs)):.1f}   "
            + verdict(pct == 100),
            flush=True,
        )
    if args.uvms:
        uvms = importlib.import_module("ebmbd.envs.uvms")
        prob = uvms.problem(backend="mujoco")
        ref = uvms.methods()["eb-mbd"]
        ad = dataclasses.replace(ref, barrier=ebmbd.AdaptiveBarrier(**options))  # same budget and output rule
        s = range(args.uvms)
        ra, rf = ebmbd.solve_batch(prob, ad, seeds=s), ebmbd.solve_batch(prob, ref, seeds=s)
        sa, sf = 100 * np.mean(ra.success), 100 * np.mean(rf.success)
        print(
            f"UVMS ({args.uvms} seeds): adaptive success {sa:.0f} % (cost {np.mean(ra.cost):.1f}), "
            f"fixed success {sf:.0f} % (cost {np.mean(rf.cost):.1f})   " + verdict(sa >= sf),
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
