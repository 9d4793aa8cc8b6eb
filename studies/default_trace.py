"""Research probe: per-seed outcomes and per-step traces of the default EB-MBD on a suite family.

    PYTHONPATH=src python studies/default_trace.py --family narrow/point/dist-quad --seeds 20
    PYTHONPATH=src python studies/default_trace.py --family circles-cluttered/unicycle/dist-quad --trace 8

``--seeds N``: the first N tune seeds solved in one batch, as ``studies/default_probe.py``
does; one line per seed (feasible, status, final distance, cost). ``--trace SEED``: one
solve with diagnostics; every 4th step's alive and feasible fractions, offset c, hardness
μ, the iterate's margin and final distance. ``--configs NAME`` takes a
``studies/default_probe.py`` configuration (default ``default``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import ebmbd
from ebmbd.envs import families as F
from ebmbd.experiments import suite


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--family", required=True)
    ap.add_argument("--seeds", type=int, default=0, help="number of tune seeds, one batch")
    ap.add_argument("--trace", type=int, default=None, help="one seed, traced step by step")
    ap.add_argument("--configs", default="default")
    ap.add_argument(
        "--noise", choices=("threefry", "hash"), default=None, help="the config with this generator"
    )
    ap.add_argument("--white", action="store_true", help="the config with white noise only")
    a = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).parent))
    from default_probe import configs

    method = suite.with_white(suite.with_noise(configs(350, 100)[a.configs], a.noise), a.white)
    if a.seeds:
        tasks = [F.make_task(a.family, s) for s in F.split_seeds("tune", a.seeds)]
        for t, r in zip(tasks, suite.solve_tasks(tasks, method, len(tasks)), strict=True):
            d = np.linalg.norm(r["states"][-1, :2] - t.target)
            print(
                f"seed {t.seed:3d} feasible {bool(r['feasible'])!s:5s} status {int(r['status'])} "
                f"final distance {d:5.2f} cost {float(r['cost']):7.1f}",
                flush=True,
            )
    if a.trace is not None:
        t = F.make_task(a.family, a.trace)
        r = ebmbd.solve(t.problem, method, a.trace, diagnostics=True)
        h = r.history
        for k in range(0, method.num_steps, 4):
            states = np.asarray(t.problem.outputs(np.asarray(h.iterates)[k])["states"])
            print(
                f"step {k:3d} alive {h.alive_fraction[k]:.2f} feasible {h.feasible_fraction[k]:.2f} "
                f"c {h.offset[k]:.3f} mu {h.hardness[k]:.2f} iterate margin {h.iterate_margin[k]:.3f} "
                f"iterate final distance {np.linalg.norm(states[-1, :2] - t.target):.2f}"
            )


if __name__ == "__main__":
    main()
