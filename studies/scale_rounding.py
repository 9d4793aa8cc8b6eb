"""Research probe: how much of the suite's "scale invariance" spread is float32 rounding alone?

    python studies/scale_rounding.py --family narrow/unicycle/authors --seeds 60

Solves the first ``--seeds`` test tasks of a 2D family with the default ``ebmbd.EBMBD`` with
white noise only (``--mix``: the default as it is, white and smooth noise mixed), 350 samples x
100 steps, solver seed = task seed, ``--batch`` tasks per compiled call as ``ebmbd reproduce
suite`` does, on the base task and on rescaled copies of it:

* the suite's unit changes: the cost x 10 and x 0.1, the constraint x 100;
* changes far below any change of units, which only move float32 rounding: the cost or
  the constraint x (1 + 2^-20), and the cost x 2 (exact in float32 for J, but the barrier
  b is not rescaled with it, so J + b rounds differently).

The default is scale-free in exact arithmetic (``temperature="spread"`` reads J through
its own spread, ``AdaptiveBarrier`` reads g through its own quantiles), so every row
differs from the base only by rounding. Per row it prints arrived % (feasible and final
distance <= the family's threshold), how many tasks flip (arrived on one, not the other)
against the base, and how many final positions agree to 1e-6. Arrival is the suite's own rule
(feasible by the solver and by the NumPy recomputation, and the NumPy final distance within
the threshold). If the rounding-only rows
flip as many tasks as the unit changes, the spread between the suite's variant rows is
the chaos of the sampling process under rounding, not a dependence on units.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ebmbd
from ebmbd.envs import families as F
from ebmbd.experiments import suite

SCALES = {
    "base": (1.0, 1.0),
    "cost x10": (10.0, 1.0),
    "cost x0.1": (0.1, 1.0),
    "constraint x100": (1.0, 100.0),
    "cost x(1+2^-20)": (1.0 + 2.0**-20, 1.0),
    "constraint x(1+2^-20)": (1.0, 1.0 + 2.0**-20),
    "cost x2": (2.0, 1.0),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", default="narrow/unicycle/authors", choices=list(F.SPECS_2D))
    p.add_argument("--seeds", type=int, default=60, help="the first N test seeds (odd)")
    p.add_argument("--batch", type=int, default=10, help="tasks per compiled call")
    p.add_argument("--mix", action="store_true", help="the default as it is (white and smooth noise)")
    a = p.parse_args()
    seeds = F.split_seeds("test", a.seeds)
    method = suite.with_white(ebmbd.EBMBD(num_samples=350, num_steps=100), not a.mix)
    rows = {}
    t0 = time.perf_counter()
    for name, (cs, gs) in SCALES.items():
        tasks = [F.task_2d(a.family, s, cs, gs) for s in seeds]
        arrived, final = [], []
        for task, r in zip(tasks, suite.solve_tasks(tasks, method, a.batch), strict=True):
            record = suite._record(task, "eb-mbd", r)  # the suite's own record and arrival rule
            arrived.append(suite._arrived(record))
            final.append(record["states"][-1])
        rows[name] = (np.array(arrived), np.array(final))
        elapsed = time.perf_counter() - t0
        print(f"{name:22s} arrived {100 * np.mean(arrived):3.0f} %  ({elapsed:.0f} s)", flush=True)
    base_arrived, base_final = rows["base"]
    print(f"\n{a.family}, {len(seeds)} test seeds, against the base task:")
    for name, (arrived, final) in rows.items():
        if name == "base":
            continue
        flips = int(np.sum(arrived != base_arrived))
        same = int(np.sum(np.all(np.abs(final - base_final) < 1e-6, axis=-1)))
        change = 100 * (arrived.mean() - base_arrived.mean())
        print(
            f"{name:22s} arrived {100 * arrived.mean():3.0f} % ({change:+3.0f} points)  "
            f"tasks flipped {flips:2d}  final positions equal {same}/{len(seeds)}"
        )


if __name__ == "__main__":
    main()
