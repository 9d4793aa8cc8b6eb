"""dm_control's models with an added obstacle: EB-MBD against MBD, with every plan rechecked.

Needs ``pip install "ebmbd[robots]"``. ``--task`` picks the task of ``ebmbd.envs.robots``:
``reacher_post`` (the reacher must reach around a post) or ``finger_post`` (the finger
must lift its fingertip over a post). For each method it solves seeds first..first+N-1, then
rechecks the returned qpos with ``mujoco.mj_geomDistance`` (independently of the
solver's own distance sensors) and prints success, collisions and seconds per solve.
``--ignore-obstacle`` also solves MBD on the same task without the clearance entry, to
show that the unconstrained plan goes through the obstacle.

    python examples/robot_tasks.py --task reacher_post --seeds 20 --samples 256 --steps 100 --ignore-obstacle
    python examples/robot_tasks.py --task finger_post --seeds 20 --samples 256 --steps 150 --ignore-obstacle
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ebmbd
from ebmbd.envs import robots
from ebmbd.envs.mujoco_problem import geom_distances

TASKS = {"reacher_post": robots.reacher_post, "finger_post": robots.finger_post}


def report(name: str, res, recheck_model, pairs, per_seed: bool = False) -> dict:
    d = np.array([geom_distances(recheck_model, s, pairs).min() for s in np.asarray(res.states)])
    if per_seed:
        for i, seed in enumerate(np.atleast_1d(np.asarray(res.seed))):
            print(
                f"  seed {seed}: success {bool(res.success[i])}, solver feasible {bool(res.feasible[i])}, "
                f"margin {float(res.margin[i]):.3f}, mj_geomDistance min {d[i]:.4f} m, "
                f"final distance {float(res.extras['final_distance'][i]):.3f} m"
            )
    row = {
        "method": name,
        "seeds": len(d),
        # reached and collision-free: res.success (target reached and, where the problem has the
        # clearance entry, the solver's g >= 0) and the independent recheck d >= 0
        "success_pct": 100.0 * float(np.mean(np.asarray(res.success) & (d >= 0))),
        "collisions": int(np.sum(d < 0)),
        # plans the solver itself reports infeasible (g < 0 by its distance sensors)
        "solver_infeasible": int(np.sum(~np.asarray(res.feasible))),
        "min_distance_m": float(d.min()),
        "mean_final_distance_m": float(np.mean(res.extras["final_distance"])),
        "s_per_solve": float(np.mean(res.runtime_s)),
        "compile_s": float(res.compile_s),
    }
    print(row, flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=sorted(TASKS), default="reacher_post")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="solve seeds first..first+N-1")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--methods", default="eb-mbd,mbd", help="comma-separated: eb-mbd, mbd, eb-mbd-white")
    ap.add_argument(
        "--ignore-obstacle", action="store_true", help="also solve MBD without the clearance entry"
    )
    ap.add_argument("--per-seed", action="store_true", help="also print one line per seed")
    ap.add_argument(
        "--noise", choices=("threefry", "hash"), default=None, help="both methods with this generator"
    )
    args = ap.parse_args()
    make = TASKS[args.task]
    problem = make()
    pairs = problem.info["pairs"]
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    budget = dict(num_samples=args.samples, num_steps=args.steps)
    if args.noise is not None:
        budget["noise"] = args.noise
    methods = {
        "eb-mbd": ebmbd.EBMBD(**budget),
        "mbd": ebmbd.MBD(**budget),
        # the default with white noise only (the suite's eb-mbd-white, docs/suite.md)
        "eb-mbd-white": ebmbd.EBMBD(**budget, noise_correlation=0.0),
    }
    for name in [m.strip() for m in args.methods.split(",") if m.strip()]:
        t0 = time.perf_counter()
        res = ebmbd.solve_batch(problem, methods[name], seeds=seeds)
        report(name, res, problem.model, pairs, args.per_seed)
        print(f"  wall {time.perf_counter() - t0:.0f} s", flush=True)
    if args.ignore_obstacle:
        free = make(clearance=[])
        res = ebmbd.solve_batch(free, methods["mbd"], seeds=seeds)
        report("mbd, obstacle ignored", res, problem.model, pairs, args.per_seed)


if __name__ == "__main__":
    main()
