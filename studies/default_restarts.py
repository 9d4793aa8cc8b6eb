"""Sequential restarts within the budget: k runs of S / k steps, the cheapest feasible plan kept.

``EBMBD(chains=C)`` splits the samples of each step between C independent reverse processes
(restarts in parallel, ``docs/suite-studies.md``). This probe splits the steps instead: the default
``EBMBD(num_samples=350, num_steps=S / k)`` is solved k times per task from independent solver
seeds (task seed + 100000 i), and the feasible plan of lowest cost J is returned, so that k
runs spend the evaluations of one run of S steps. Printed per k: each run's arrived %, the
arrived % of the cheapest feasible plan, and of the best of the k (any run arrived). Tune seeds.

Usage::

    python studies/default_restarts.py --family circles-cluttered/unicycle/dist-quad --seeds 40
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

import ebmbd
from ebmbd.envs import families as F
from ebmbd.experiments import suite


def runs(tasks: list, steps: int, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """One run of the default at ``steps`` steps per task: arrived (T,), J (T,) (+inf if infeasible)."""
    seeded = [dataclasses.replace(t, seed=t.seed + offset) for t in tasks]
    results = suite.solve_tasks(
        seeded, ebmbd.EBMBD(num_samples=350, num_steps=steps, noise_correlation=0.0), len(seeded)
    )
    arrived, cost = [], []
    for r, t in zip(results, tasks, strict=True):
        feasible = bool(r["feasible"])
        arrived.append(feasible and float(np.linalg.norm(r["states"][-1, :2] - t.target)) <= t.threshold)
        cost.append(float(r["cost"]) if feasible else np.inf)
    return np.array(arrived), np.array(cost)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", default="circles-cluttered/unicycle/dist-quad")
    p.add_argument("--seeds", type=int, default=40, help="the first N tune seeds")
    p.add_argument("--steps", type=int, default=100, help="S, the budget's steps")
    p.add_argument("--restarts", default="1,2,3,4", help="the values of k")
    a = p.parse_args()
    tasks = [F.make_task(a.family, s) for s in F.split_seeds("tune", a.seeds)]
    for k in (int(v) for v in a.restarts.split(",")):
        steps = a.steps // k
        outcome = [runs(tasks, steps, 100000 * i) for i in range(k)]
        arrived = np.stack([o[0] for o in outcome])
        cost = np.stack([o[1] for o in outcome])
        kept = arrived[np.argmin(cost, axis=0), np.arange(len(tasks))]
        each = ", ".join(f"{100 * row.mean():.1f}" for row in arrived)
        print(
            f"{a.family}  {k} x {steps} steps: each run arrives {each} %; the cheapest feasible "
            f"{100 * kept.mean():.1f} %; any run {100 * arrived.any(axis=0).mean():.1f} %",
            flush=True,
        )


if __name__ == "__main__":
    main()
