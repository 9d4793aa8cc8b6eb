"""UVMS: what the skipping evaluation's piece loop costs when nothing dies, inside a loop.

Times ``problem.evaluate`` and ``problem.evaluate_live`` with the dead level at -inf (no
sample dies, so both simulate the same steps) at ``--samples`` x horizon 100, each nested
in a three-step ``jax.lax.scan`` as the solver nests it, compiled with the solver's XLA
options. Prints the best wall and CPU (process) time of one evaluation of each and their
ratio: the piece loop's overhead over one batched rollout. CPU time is the figure to read
on a shared machine.

Usage::

    python benchmarks/uvms_piece_loop.py                 # 700 samples, the paper's batch
    python benchmarks/uvms_piece_loop.py --samples 128   # the fast budget's batch
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.envs import uvms

sys.path.insert(0, str(Path(__file__).parent))
from _timing import compiled_like_solver  # noqa: E402

LOOP = 3


def nested(fn):
    def run(y):
        def body(total, k):
            ev = fn(y * (1 + 0.01 * k))
            return total + jnp.sum(ev.constraints) + jnp.sum(ev.cost), None

        return jax.lax.scan(body, 0.0, jnp.arange(LOOP))[0]

    return run


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=700)
    p.add_argument("--segments", type=int, default=10)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    problem = uvms.problem(horizon=100)
    fields = {f.name for f in dataclasses.fields(problem)}
    extra = {"min_piece_steps": 0} if "min_piece_steps" in fields else {}
    live = dataclasses.replace(problem, skip_dead=True, segments=a.segments, **extra)
    y = jnp.asarray(np.random.default_rng(0).normal(size=(a.samples, 100, 11)), jnp.float32)
    never = jnp.asarray(-jnp.inf)
    fns = {
        "evaluate": compiled_like_solver(problem, nested(problem.evaluate), y),
        "evaluate_live": compiled_like_solver(problem, nested(lambda v: live.evaluate_live(v, never)), y),
    }
    best = {k: (np.inf, np.inf) for k in fns}
    for f in fns.values():
        jax.block_until_ready(f(y))
    for _ in range(a.repeats):
        for k, f in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            jax.block_until_ready(f(y))
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            best[k] = (min(best[k][0], wall), min(best[k][1], cpu))
    for k, (wall, cpu) in best.items():
        print(f"{k:14s}: {1e3 * wall / LOOP:7.1f} ms wall, {1e3 * cpu / LOOP:7.1f} ms CPU per evaluation")
    print(
        f"{a.samples} samples, {a.segments} pieces: evaluate_live / evaluate = "
        f"{best['evaluate_live'][1] / best['evaluate'][1]:.3f} CPU, "
        f"{best['evaluate_live'][0] / best['evaluate'][0]:.3f} wall"
    )


if __name__ == "__main__":
    main()
