"""Table I batch time in wall and process CPU seconds: ``python benchmarks/table1_cpu_time.py``.

Solves the Table I task (50 seeds, 350 samples x 100 steps) with the paper's configuration,
with ``noise="hash"`` and with threefry, and prints the best of ``--repeats`` batches per
trajectory, wall and CPU (the process's CPU time, less sensitive to a shared machine's load
than wall time). To compare two versions of the library, run it with each first on the path
(``PYTHONPATH=../old/src``), alternating.
"""

from __future__ import annotations

import argparse
import time

import ebmbd
from ebmbd.envs import obstacles2d
from ebmbd.presets import PAPER_2D_BARRIER


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--repeats", type=int, default=4)
    a = p.parse_args()
    problem = obstacles2d.problem()
    size = dict(num_samples=350, num_steps=100, temperature=0.01, barrier=PAPER_2D_BARRIER)
    print(f"ebmbd from {ebmbd.__file__}")
    for noise in ("hash", "threefry"):
        method = ebmbd.EBMBD(**size, noise=noise)
        ebmbd.solve_batch(problem, method, seeds=range(a.seeds))  # compile
        wall, cpu = [], []
        for _ in range(a.repeats):
            c, w = time.process_time(), time.perf_counter()
            ebmbd.solve_batch(problem, method, seeds=range(a.seeds))
            wall.append((time.perf_counter() - w) / a.seeds)
            cpu.append((time.process_time() - c) / a.seeds)
        print(
            f"paper's configuration, {noise:8s}: {min(wall):.4f} s wall, {min(cpu):.4f} s CPU per trajectory"
        )


if __name__ == "__main__":
    main()
