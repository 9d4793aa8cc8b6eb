"""Research probe: ``ebmbd.EBMBD(num_samples=350, num_steps=100)`` (every other argument at its
default) on the paper's Table I task, beside the paper's configuration, seeds 0..N-1
(``--start`` shifts them).

    PYTHONPATH=src python studies/table1_default.py --seeds 50
    PYTHONPATH=src python studies/table1_default.py --seeds 20 --configs rel-fw,spr0.5-0.05-fwi

Prints feasible %, mean cost, mean final distance and the runtime per trajectory of
each, measured in the same process (a ratio; absolute times depend on the machine's load).
``--configs`` takes names of ``studies/default_probe.py``'s candidate configurations.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d
from ebmbd.experiments.suite import with_noise, with_white
from ebmbd.noise import GENERATORS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--start", type=int, default=0, help="first seed (seeds start..start+N-1)")
    ap.add_argument("--configs", default="", help="extra configurations from studies/default_probe.py")
    ap.add_argument("--noise", choices=GENERATORS, default=None, help="every method with this generator")
    ap.add_argument("--white", action="store_true", help="the default (every method) with white noise only")
    a = ap.parse_args()
    problem = obstacles2d.problem()
    methods = {
        "paper eb-mbd": obstacles2d.methods()["eb-mbd"],
        "default": ebmbd.EBMBD(num_samples=350, num_steps=100),
    }
    if a.configs:
        sys.path.insert(0, str(Path(__file__).parent))
        from default_probe import configs

        cfg = configs(350, 100)
        methods = {name: cfg[name] for name in a.configs.split(",")}
    if a.noise is not None:
        methods = {name: with_noise(m, a.noise) for name, m in methods.items()}
    methods = {name: with_white(m, a.white) for name, m in methods.items()}
    for name, m in methods.items():
        r = ebmbd.solve_batch(problem, m, seeds=range(a.start, a.start + a.seeds))
        fd = obstacles2d.final_distance(r.states)
        print(
            f"{name:14s} feasible {100 * np.mean(r.feasible):5.1f} %  mean cost {np.mean(r.cost):7.1f}  "
            f"mean final distance {np.mean(fd):.3f}  {r.runtime_s[0]:.4f} s/traj",
            flush=True,
        )


if __name__ == "__main__":
    main()
