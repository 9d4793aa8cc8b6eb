"""How many reverse steps does a warm replan need? Closed loop on the moving-obstacle 2D task.

For each number of warm steps m (and cold replans, every step from noise) it runs one
episode per seed with EB-MBD MPC (``ebmbd reproduce mpc --task 2d`` settings, on
development seeds that the docs' table does not report) and prints the success rate,
collisions and sample evaluations per replan. Counts, not wall time, are compared.

    PYTHONPATH=src python benchmarks/mpc_warm_steps.py --seeds 100-109 --warm 2,5,10,20,cold
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from ebmbd.experiments import mpc as exp


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", default="100-109")
    p.add_argument("--warm", default="2,5,10,20,cold")
    p.add_argument("--json", default=None, help="also write the rows here")
    a = p.parse_args()
    lo, hi = (int(x) for x in a.seeds.split("-"))
    unset = {k: None for k in exp.DEFAULTS["2d"]}
    args = argparse.Namespace(task="2d", drift=0.02, realtime=False, current=0.1, gain_error=0.1, **unset)
    rows = []
    for w in a.warm.split(","):
        cfg = exp.settings(args)
        cold = w == "cold"
        cfg["warm_steps"] = cfg["steps"] if cold else int(w)
        ok = coll = evals = replans = 0
        for seed in range(lo, hi + 1):
            task, plant = exp.make_task(cfg, seed)
            ctl = exp.controller(cfg, "eb-mbd", task)
            if cold:
                ctl.warm_steps = None
            ep = ctl.run(plant, cfg["episode_steps"], seed=seed)
            reached = np.linalg.norm(ep.states[-1] - task.scene.target) <= exp.TOLERANCE_2D
            ok += int(reached and not ep.collided)
            coll += int(ep.collided)
            evals += ep.evaluations
            replans += ep.replans
        n = hi - lo + 1
        row = {"warm_steps": w, "episodes": n, "success": ok / n, "collisions": coll / n}
        row["evaluations_per_replan"] = evals / max(replans, 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
