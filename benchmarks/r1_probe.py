"""Probe the 2D task at radius 1.0 (touching circles), where no EB-MBD schedule finds a feasible path.

    python benchmarks/r1_probe.py [--seeds 8] [--only default,big,sum,mu10,authors-figure]

For each configuration: feasible %, mean cost, the sorted output margins, and
whether any sample of any step was feasible (``history.feasible_fraction``).
First it prints the cost and margin of standing still (u = 0 at every step): the
start (-1, -2) is the point where the circles at (-2, -2) and (0, -2) touch, so
g(x_0) = 0 and every state of that trajectory has margin exactly 0.
"""

from __future__ import annotations

import argparse

import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d


def configs() -> dict:
    adaptive = ebmbd.AdaptiveBarrier()
    base = dict(num_samples=350, num_steps=100, temperature=0.01)
    scalar, vector = obstacles2d.problem(radius=1.0), obstacles2d.problem(radius=1.0, vector_constraint=True)
    return {
        "default": (scalar, ebmbd.EBMBD(**base, barrier=adaptive)),
        "big": (scalar, ebmbd.EBMBD(num_samples=2000, num_steps=300, temperature=0.01, barrier=adaptive)),
        "sum": (vector, ebmbd.EBMBD(**base, barrier=ebmbd.AdaptiveBarrier(aggregation="sum"))),
        "mu10": (scalar, ebmbd.EBMBD(**base, barrier=ebmbd.AdaptiveBarrier(mu=10.0))),
        "authors-figure": (
            scalar,
            ebmbd.EBMBD(
                num_samples=350,
                num_steps=100,
                temperature=0.1,
                barrier=ebmbd.EmergingBarrier(c_max=0.8, kappa=0.4, mu=10.0),
            ),
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--only", default="default,big,sum,mu10,authors-figure")
    a = ap.parse_args()
    table = configs()
    r1 = obstacles2d.problem(radius=1.0)
    still = r1.evaluate(np.zeros((1, *r1.decision_shape)))
    cost, margin = float(still.cost[0]), float(np.min(still.constraints))
    print(f"standing still (u = 0): cost {cost:.1f}, margin {margin:.4f}", flush=True)
    for name in a.only.split(","):
        problem, method = table[name]
        res = ebmbd.solve_batch(problem, method, seeds=range(a.seeds))
        margins = np.sort(np.asarray(res.margin, np.float64).reshape(a.seeds, -1).min(axis=-1))
        any_feasible = np.asarray(res.history.feasible_fraction).max() > 0
        print(
            f"{name}: feasible {100 * np.mean(res.feasible):.0f} %, mean cost {np.mean(res.cost):.1f}, "
            f"margins {np.round(margins, 3).tolist()}, any feasible sample at any step: {any_feasible}",
            flush=True,
        )


if __name__ == "__main__":
    main()
