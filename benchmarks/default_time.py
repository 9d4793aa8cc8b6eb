"""Time of the default EB-MBD on Table I: ``python benchmarks/default_time.py``.

Solves the Table I task (50 seeds, 350 samples x 100 steps) with ``ebmbd.EBMBD(num_samples=350,
num_steps=100)`` and prints the best of 3 batches' time per trajectory, its feasible fraction
and mean cost. Compare two versions of the code by running it with each on the path, in turn
(``PYTHONPATH=<checkout>/src python benchmarks/default_time.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time  # noqa: E402


def main() -> None:
    problem = obstacles2d.problem()
    method = ebmbd.EBMBD(num_samples=350, num_steps=100)
    seeds = range(50)
    res = ebmbd.solve_batch(problem, method, seeds=seeds)  # compiles
    best = best_time(lambda: ebmbd.solve_batch(problem, method, seeds=seeds), repeats=3) / len(seeds)
    print(
        f"{ebmbd.__file__}: {best:.4f} s/trajectory, feasible {100 * np.mean(res.feasible):.0f} %, "
        f"mean cost {np.mean(res.cost):.2f}"
    )


if __name__ == "__main__":
    main()
