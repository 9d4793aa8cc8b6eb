"""The finger-around-a-post task (``ebmbd.envs.robots.finger_post``) under variants of its budget and
options, with the default ``ebmbd.EBMBD``; one line per seed and a summary.

"success" is the fingertip within 2 cm at x_H, the solver's g >= 0 and no collision by
``mujoco.mj_geomDistance`` on the returned qpos. Used on development seeds 100-119 to choose
the finger's budget (``docs/mujoco.md``):

    python studies/finger_variants.py                          # 256 x 100, H = 40, cutoff 3 cm
    python studies/finger_variants.py --steps 150              # the chosen budget
    python studies/finger_variants.py --terminal-weight 500
    python studies/finger_variants.py --horizon 50
    python studies/finger_variants.py --cutoff 0.06
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ebmbd
from ebmbd.envs import robots
from ebmbd.envs.mujoco_problem import geom_distances
from ebmbd.experiments import suite


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cutoff", type=float, default=robots.FINGER_OPTIONS["cutoff"], help="m")
    ap.add_argument("--horizon", type=int, default=40)
    ap.add_argument("--terminal-weight", type=float, default=50.0)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--noise", choices=("threefry", "hash"), default=None, help="the default's generator")
    ap.add_argument("--white", action="store_true", help="the default with white noise only")
    a = ap.parse_args()
    p = robots.finger_post(horizon=a.horizon, cutoff=a.cutoff, terminal_weight=a.terminal_weight)
    t0 = time.perf_counter()
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    r = ebmbd.solve_batch(
        p,
        suite.with_white(ebmbd.EBMBD(num_samples=a.samples, num_steps=a.steps, noise=a.noise), a.white),
        seeds=seeds,
    )
    wall = time.perf_counter() - t0
    d = np.array([geom_distances(p.model, s, p.info["pairs"]).min() for s in np.asarray(r.states)])
    fd = np.asarray(r.extras["final_distance"])
    ok = np.asarray(r.success) & (d >= 0)
    print(vars(a))
    print("seed, success, solver feasible, margin (cm), mj_geomDistance min (m), final distance (m), status")
    for i, seed in enumerate(seeds):
        print(
            seed,
            bool(ok[i]),
            bool(r.feasible[i]),
            f"{float(r.margin[i]):.3f}",
            f"{d[i]:.4f}",
            f"{fd[i]:.3f}",
            int(r.status[i]),
        )
    print(
        f"success {ok.sum()} / {a.seeds}, collisions {(d < 0).sum()}, "
        f"s per solve {float(np.mean(r.runtime_s)):.1f}, wall {wall:.0f} s",
        flush=True,
    )


if __name__ == "__main__":
    main()
