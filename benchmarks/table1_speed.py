"""Time the 50-seed Table I batch (350 samples, 100 steps, H = 70) and print time per trajectory.

    python benchmarks/table1_speed.py [--seeds 50]

Prints, for MBD, EB-MBD and EB-MBD with ``noise="hash"`` (``ebmbd.noise``):
compile time, time per trajectory after compilation, and the ratio to a
baseline run in the same process: the same solve through the generic
``TrajectoryProblem`` scan evaluator on one CPU device (no closed-form
evaluator, no sharding). The authors' code takes 0.744 s per trajectory on
this machine size (shared/reference/numbers.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from functools import partial
from pathlib import Path

import jax
import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d
from ebmbd.problems import TrajectoryProblem
from ebmbd.solver import _keys, run

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time  # noqa: E402

AUTHORS_S_PER_TRAJ = 0.744


class GenericObstacles(TrajectoryProblem):
    """The 2D task through the generic scan-based evaluator (the in-process baseline)."""


def generic_problem() -> TrajectoryProblem:
    p = obstacles2d.problem()
    fields = {f: getattr(p, f) for f in TrajectoryProblem.__dataclass_fields__}
    return GenericObstacles(**fields)


def time_baseline(problem, method, seeds: int, repeats: int) -> tuple[float, float]:
    """Single-device, unsharded jit of the same loop: (compile s, s per trajectory)."""
    fn = jax.jit(jax.vmap(partial(run, problem, method)))
    keys = _keys(range(seeds))
    t0 = time.perf_counter()
    compiled = fn.lower(keys).compile()
    compile_s = time.perf_counter() - t0
    return compile_s, best_time(compiled, keys, repeats=repeats) / seeds


def time_library(problem, method, seeds: int, repeats: int) -> tuple[float, float, ebmbd.SolveResult]:
    res = ebmbd.solve_batch(problem, method, seeds=range(seeds))
    compile_s = res.compile_s
    best = np.inf
    for _ in range(repeats):
        res = ebmbd.solve_batch(problem, method, seeds=range(seeds))
        best = min(best, float(res.runtime_s[0]))
    return compile_s, best, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"devices: {jax.devices()}")
    problem = obstacles2d.problem()
    baseline_problem = generic_problem()
    configs = {
        "eb-mbd": obstacles2d.methods()["eb-mbd"],
        "eb-mbd, noise='hash'": dataclasses.replace(obstacles2d.methods()["eb-mbd"], noise="hash"),
        "mbd": obstacles2d.methods()["mbd"],
    }
    for name, method in configs.items():
        c_lib, t_lib, res = time_library(problem, method, args.seeds, args.repeats)
        c_base, t_base = time_baseline(baseline_problem, method, args.seeds, args.repeats)
        fd = obstacles2d.final_distance(res.states)
        print(
            f"{name:20s} {t_lib:.4f} s/trajectory (compile {c_lib:.1f} s) | "
            f"baseline {t_base:.4f} s/trajectory (compile {c_base:.1f} s) | "
            f"speed-up x{t_base / t_lib:.2f} | vs authors' {AUTHORS_S_PER_TRAJ} s: "
            f"x{AUTHORS_S_PER_TRAJ / t_lib:.1f} | cost {np.mean(res.cost):.2f}, final distance "
            f"{np.mean(fd):.4f}, feasible {100 * np.mean(res.feasible):.0f} %"
        )


if __name__ == "__main__":
    main()
