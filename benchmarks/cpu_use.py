"""How many cores a solve keeps busy: CPU time against wall time of the default on Table I.

    python benchmarks/cpu_use.py [--samples 350,1400,2800] [--seeds 20]
    EBMBD_CPU_DEVICES=1 python benchmarks/cpu_use.py   # one JAX device

Solves the Table I task with ``ebmbd.EBMBD(num_samples=N, num_steps=100)`` for ``--seeds`` seeds
(compiled first, then one timed batch) and prints the wall time, the process's CPU time, their
ratio (the cores busy on average) and the CPU time per sample and trajectory, for each N. With one
JAX device a ratio near the core count means XLA's CPU runtime already spreads single
computations over the cores; the CPU time per sample shows whether the work itself, not its
spread over the cores, grows faster than the samples.
"""

from __future__ import annotations

import argparse
import time

import jax

import ebmbd
from ebmbd.envs import obstacles2d


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", default="350,1400,2800")
    p.add_argument("--seeds", type=int, default=20)
    a = p.parse_args()
    problem = obstacles2d.problem()
    seeds = range(a.seeds)
    for n in (int(v) for v in a.samples.split(",")):
        method = ebmbd.EBMBD(num_samples=n, num_steps=100)
        ebmbd.solve_batch(problem, method, seeds=seeds)  # compiles
        w0, c0 = time.perf_counter(), time.process_time()
        ebmbd.solve_batch(problem, method, seeds=seeds)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        print(
            f"{len(jax.devices())} device(s), N = {n:5d}: wall {wall:.3f} s, CPU {cpu:.3f} s, "
            f"CPU / wall {cpu / wall:.2f}, CPU per sample and trajectory {1e6 * cpu / (n * a.seeds):.0f} µs",
            flush=True,
        )


if __name__ == "__main__":
    main()
