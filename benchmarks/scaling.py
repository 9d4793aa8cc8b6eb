"""Time against samples: the exponent of the default EB-MBD's cost in the number of samples.

    python benchmarks/scaling.py [--seeds 50] [--samples 175,350,700,1400,2800] [--steps 100,200]
                                 [--noise threefry|hash] [--repeats 2]

For each number of steps, solves the Table I task (H = 70) with
``ebmbd.EBMBD(num_samples=N, num_steps=S)`` for a batch of seeds at every N, and
prints the time per trajectory after compilation (the best of ``--repeats`` batches),
its ratio to the smallest N's and the least-squares exponent b of t ∝ N^b over the
whole range (b = 1 is linear). Doubling the samples doubles the work, so b > 1 is
overhead that grows with the batch (memory traffic once it leaves the caches).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time  # noqa: E402


def exponent(samples: list[int], seconds: list[float]) -> float:
    """Least-squares slope b of log t = a + b log N."""
    return float(np.polyfit(np.log(samples), np.log(seconds), 1)[0])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--samples", default="175,350,700,1400,2800")
    p.add_argument("--steps", default="100,200")
    p.add_argument(
        "--noise", default=None, choices=("threefry", "hash"), help="default: the default's (hash)"
    )
    p.add_argument("--repeats", type=int, default=2)
    a = p.parse_args()
    samples = [int(v) for v in a.samples.split(",")]
    problem = obstacles2d.problem()
    seeds = range(a.seeds)
    noise = ebmbd.EBMBD(noise=a.noise).noise
    print(f"Table I task, {a.seeds} seeds per batch, default EBMBD, noise={noise!r}")
    for steps in (int(v) for v in a.steps.split(",")):
        times = []
        for n in samples:
            method = ebmbd.EBMBD(num_samples=n, num_steps=steps, noise=a.noise)
            res = ebmbd.solve_batch(problem, method, seeds=seeds)  # compiles
            t = best_time(lambda m=method: ebmbd.solve_batch(problem, m, seeds=seeds), repeats=a.repeats)
            times.append(t / a.seeds)
            print(
                f"  S={steps:3d} N={n:5d}  {times[-1]:.4f} s/traj  x{times[-1] / times[0]:5.2f} "
                f"(N x{n / samples[0]:.0f})  feasible {100 * np.mean(res.feasible):.0f} %",
                flush=True,
            )
        print(f"S={steps}: exponent {exponent(samples, times):.3f} over N = {samples[0]}-{samples[-1]}")


if __name__ == "__main__":
    main()
