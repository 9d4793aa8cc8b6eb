"""The evaluation chunked along the sample axis: does it make large batches cheaper per sample?

    python benchmarks/sample_chunks.py --samples 2800 --rows 700,1400 [--seeds 50] [--repeats 3]

Solves the Table I task with the default ``ebmbd.EBMBD(num_samples=N, num_steps=100)`` for a
batch of seeds, once as the library does and once for each ``--rows`` R with the problem's
``evaluate`` wrapped so that each step's N samples are evaluated as a ``jax.lax.map`` over
N / R pieces of R rows (each piece small enough to stay in a core's cache; the same J and g
row for row, up to float32 rounding). The compiled solves alternate, and each time is the best
of ``--repeats`` batches; the last column is the ratio to the library's solve in this process.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d


class RowChunks:
    """``problem`` with ``evaluate`` mapped over pieces of ``rows`` samples (everything else delegated)."""

    def __init__(self, problem, rows: int):
        self._problem, self._rows = problem, rows

    def __getattr__(self, name):
        return getattr(self._problem, name)

    def evaluate(self, decisions):
        n, r = decisions.shape[0], self._rows
        if n <= r or n % r:
            return self._problem.evaluate(decisions)
        pieces = decisions.reshape(n // r, r, *decisions.shape[1:])
        ev = jax.lax.map(self._problem.evaluate, pieces)
        return jax.tree.map(lambda a: a.reshape(n, *a.shape[2:]), ev)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=2800)
    p.add_argument("--rows", default="700,1400", help="comma-separated piece sizes; each must divide N")
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    rows = [int(v) for v in a.rows.split(",")]
    bad = [r for r in rows if a.samples % r or r >= a.samples]
    if bad:
        raise SystemExit(f"--rows {bad}: each must divide --samples {a.samples} and be smaller")
    base = obstacles2d.problem()
    method = ebmbd.EBMBD(num_samples=a.samples, num_steps=100)
    seeds = range(a.seeds)
    problems = {"the library": base, **{f"pieces of {r} rows": RowChunks(base, r) for r in rows}}
    results = {name: ebmbd.solve_batch(prob, method, seeds=seeds) for name, prob in problems.items()}
    best = dict.fromkeys(problems, np.inf)
    for _ in range(a.repeats):
        for name, prob in problems.items():
            t0 = time.perf_counter()
            ebmbd.solve_batch(prob, method, seeds=seeds)
            best[name] = min(best[name], time.perf_counter() - t0)
    print(f"Table I task, default EBMBD, {a.samples} samples x 100 steps, {a.seeds} seeds")
    for name in problems:
        r = results[name]
        print(
            f"  {name:20s} {best[name] / a.seeds:.4f} s/traj  feasible {100 * np.mean(r.feasible):.0f} %  "
            f"mean cost {np.mean(r.cost):.2f}  ratio {best[name] / best['the library']:.3f}"
        )


if __name__ == "__main__":
    main()
