"""Probe the 2D task at radius 1.0 (touching circles), where no EB-MBD schedule finds a feasible path.

    python studies/r1_probe.py [--seeds 8] [--only default,big,sum,mu10,authors-figure]
    python studies/r1_probe.py --tradeoff [--seeds 8]

For each configuration: feasible %, mean cost, the sorted output margins, and
whether any sample of any step was feasible (``history.feasible_fraction``).
First it prints the cost and margin of standing still (u = 0 at every step): the
start (-1, -2) is the point where the circles at (-2, -2) and (0, -2) touch, so
g(x_0) = 0 and every state of that trajectory has margin exactly 0.

``--tradeoff`` asks what it costs to be feasible at r = 1.0. It first checks that
the two tasks differ only by a constant shift of g (equal circles: g_1.0 = g_0.8 - 0.2
for every trajectory, so a schedule driven by margin quantiles sees the same samples
at both radii until its offset nears the end), then runs schedules whose barrier is
hard enough to return feasible r = 1.0 outputs on both radii, with each radius'
feasible %, mean cost and mean final distance to the target.
"""

from __future__ import annotations

import argparse
import dataclasses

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
                barrier=ebmbd.presets.FIGURE_2D_BARRIER,
            ),
        ),
    }


def tradeoff_configs() -> dict:
    base = dict(num_samples=350, num_steps=100, temperature=0.01)
    return {
        "adaptive defaults": ebmbd.EBMBD(**base, barrier=ebmbd.AdaptiveBarrier()),
        "fixed, mu = 300": ebmbd.EBMBD(
            **base, barrier=ebmbd.EmergingBarrier(c_max=0.5, kappa=0.31, mu=300.0)
        ),
        "fixed, mu 1 -> 1e4": ebmbd.EBMBD(
            **base, barrier=dataclasses.replace(ebmbd.presets.PAPER_2D_BARRIER, mu_final=1e4)
        ),
        "adaptive, mu0 = 300": ebmbd.EBMBD(**base, barrier=ebmbd.AdaptiveBarrier(mu=300.0)),
    }


def tradeoff(seeds: int) -> None:
    p08, p10 = obstacles2d.problem(radius=0.8), obstacles2d.problem(radius=1.0)
    y = np.random.default_rng(0).normal(size=(256, *p08.decision_shape)).astype(np.float32)
    shift = np.asarray(p08.evaluate(y).constraints) - np.asarray(p10.evaluate(y).constraints)
    print(f"g(r=0.8) - g(r=1.0) on 256 random decisions: {shift.min():.6f} .. {shift.max():.6f}", flush=True)
    target = np.asarray(p08.info["target"])
    for name, method in tradeoff_configs().items():
        cols = []
        for radius, prob in ((0.8, p08), (1.0, p10)):
            res = ebmbd.solve_batch(prob, method, seeds=range(seeds))
            dist = np.linalg.norm(np.asarray(res.states)[:, -1, :2] - target, axis=-1)
            cols.append(
                f"r={radius}: feasible {100 * np.mean(res.feasible):.0f} %, cost {np.mean(res.cost):.1f}, "
                f"final distance {np.mean(dist):.2f}"
            )
        print(f"{name}: " + " | ".join(cols), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--only", default="default,big,sum,mu10,authors-figure")
    ap.add_argument("--tradeoff", action="store_true", help="feasibility at r = 1.0 against cost at r = 0.8")
    a = ap.parse_args()
    if a.tradeoff:
        tradeoff(a.seeds)
        return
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
