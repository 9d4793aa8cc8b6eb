"""UVMS closed loop: how fast does the current estimate converge while the vehicle holds?

For each seed, the plant of ``ebmbd reproduce mpc --task uvms`` (0.1 m/s current with gusts,
thrust errors, sensor noise) holds (zero thrust, the arm still) for ``--steps`` control
steps. ``closed_loop.CurrentEstimate`` (the task's estimator, its defaults) is given a
measurement every ``k`` steps, for each k of ``--every`` (1: as during ``--hold-steps``;
10: as at the default replans). The script prints, at the steps of ``--at``, the median
and largest error |ŵ - w(t)| over the seeds against the current at that time (gusts
included), and the vehicle's median drift from its start.

    PYTHONPATH=src python studies/mpc_uvms_current_estimate.py --first-seed 100 --seeds 8 --every 1,10
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ebmbd.envs import uvms
from ebmbd.envs.uvms import closed_loop


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--every", default="1,10", help="measurement intervals, control steps")
    ap.add_argument("--at", default="10,20,30,40,50", help="steps at which the error is printed")
    ap.add_argument("--current", type=float, default=0.1)
    args = ap.parse_args(argv)
    at = [int(a) for a in args.at.split(",")]
    task = closed_loop.Task(horizon=5, estimate_current=True, nthread=1)
    hold = np.zeros(uvms.ACTION_DIM)
    for every in (int(e) for e in args.every.split(",")):
        err = {t: [] for t in at}
        drift = {t: [] for t in at}
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            plant = closed_loop.Plant(current=args.current, seed=seed)
            task.reset()
            start = plant.state()[:3].copy()
            wind = np.zeros(3)
            for t in range(max(at) + 1):
                if t % every == 0:
                    wind = task.params(plant.measure(), t)["wind"]
                if t in err:
                    err[t].append(float(np.linalg.norm(wind - plant.wind(plant.data.time))))
                    drift[t].append(float(np.linalg.norm(plant.state()[:3] - start)))
                plant.step(hold)
                task.observe(hold)
        cells = [
            f"t={t}: |ŵ-w| median {np.median(err[t]):.3f} max {np.max(err[t]):.3f} m/s, "
            f"drift {np.median(drift[t]):.3f} m"
            for t in at
        ]
        print(f"measured every {every} steps:\n  " + "\n  ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
