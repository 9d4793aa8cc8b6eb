"""Seeds solved in chunks against one vmap: ``python benchmarks/seed_chunks.py``.

``ebmbd.solve_batch`` on a CPU solves each device's seeds as a loop over chunks of about
``ebmbd.solver.CPU_CHUNK_BYTES`` of samples (``ebmbd.solver.seed_chunks``). This script solves
the Table I task (``--seeds`` 50, the default ``EBMBD(num_samples=N, num_steps=100)`` for each
``--samples`` N) both ways in one process, alternating the two compiled solves ``--repeats``
times, and prints the best and median time per trajectory of each, their ratio (chunked / one
vmap, best against best), the chunking used, and whether the two give the same plans.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import ebmbd
from ebmbd import solver
from ebmbd.envs import obstacles2d


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--samples", default="350", help="comma-separated sample counts N")
    p.add_argument("--repeats", type=int, default=8)
    a = p.parse_args()
    problem = obstacles2d.problem()
    seeds = list(range(a.seeds))
    devices = len(solver.batch_devices(problem, None, False))
    chunk_bytes = solver.CPU_CHUNK_BYTES
    for n in (int(x) for x in a.samples.split(",")):
        method = ebmbd.EBMBD(num_samples=n, num_steps=100)
        per_device = -(-a.seeds // devices)
        chunks, chunk = solver.seed_chunks(problem, method, per_device, jax.devices()[0].platform, False)
        runs = {}
        for name, limit in (("one vmap", 1 << 62), ("chunked", chunk_bytes)):
            solver.CPU_CHUNK_BYTES = limit
            solver.clear_cache()
            fn, _, sharding, batch = solver._compiled(problem, method, a.seeds, False)
            keys = solver._keys(seeds + [seeds[-1]] * (batch - a.seeds))
            if sharding is not None:
                keys = jax.device_put(keys, sharding)
            runs[name] = (fn, keys, jax.block_until_ready(fn(keys)))
        solver.CPU_CHUNK_BYTES = chunk_bytes
        times = {name: [] for name in runs}
        for _ in range(a.repeats):
            for name, (fn, keys, _) in runs.items():
                t0 = time.perf_counter()
                jax.block_until_ready(fn(keys))
                times[name].append((time.perf_counter() - t0) / a.seeds)
        (_, _, out_v), (_, _, out_c) = runs["one vmap"], runs["chunked"]
        cost_v, cost_c = (np.asarray(o["cost"])[: a.seeds] for o in (out_v, out_c))
        same = np.array_equal(cost_v, cost_c)
        print(f"N = {n}: {devices} device(s) x {chunks} chunk(s) of {chunk} seeds")
        for name, t in times.items():
            print(f"  {name:9s} best {min(t):.4f} s/trajectory, median {np.median(t):.4f}")
        print(
            f"  costs {'bit-identical' if same else 'differ by rounding'}: "
            f"mean {cost_v.mean():.2f} (one vmap), {cost_c.mean():.2f} (chunked)"
        )
        print(f"  ratio chunked / one vmap (best): {min(times['chunked']) / min(times['one vmap']):.3f}")


if __name__ == "__main__":
    main()
