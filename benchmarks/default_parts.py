"""Which part of the default EB-MBD costs time on Table I: ``python benchmarks/default_parts.py``.

Solves the Table I task (50 seeds, 350 samples x 100 steps, H = 70) with the paper's
configuration and with the default ``ebmbd.EBMBD(num_samples=350, num_steps=100)``, then with
one part of the default changed at a time (``noise="threefry"``, a numeric temperature, the
paper's fixed barrier, ``fallback_window=0.1``). Prints each configuration's time per
trajectory after compilation (the best of ``--repeats`` batches, run in turn so that a
change in the machine's load reaches every configuration alike) and its ratio to the
paper's configuration in the same process, with its feasible fraction and mean cost.
"""

from __future__ import annotations

import argparse

import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d
from ebmbd.presets import PAPER_2D_BARRIER


def configs() -> dict:
    size = dict(num_samples=350, num_steps=100)
    return {
        "paper": ebmbd.EBMBD(**size, temperature=0.01, barrier=PAPER_2D_BARRIER),
        "default": ebmbd.EBMBD(**size),
        "default, noise='threefry'": ebmbd.EBMBD(**size, noise="threefry"),
        "default, temperature=0.01": ebmbd.EBMBD(**size, temperature=0.01, noise="hash"),
        "default, the paper's barrier": ebmbd.EBMBD(**size, barrier=PAPER_2D_BARRIER),
        "default, fallback_window=0.1": ebmbd.EBMBD(**size, fallback_window=0.1),
        "paper, noise='hash'": ebmbd.EBMBD(**size, temperature=0.01, barrier=PAPER_2D_BARRIER, noise="hash"),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    problem = obstacles2d.problem()
    table = configs()
    times: dict[str, list[float]] = {name: [] for name in table}
    results = {}
    for _ in range(a.repeats):
        for name, method in table.items():
            res = ebmbd.solve_batch(problem, method, seeds=range(a.seeds))
            times[name].append(float(res.runtime_s[0]))
            results[name] = res
    base = min(times["paper"])
    print(f"Table I, {a.seeds} seeds, 350 x 100, best of {a.repeats}")
    for name, res in results.items():
        t = min(times[name])
        print(
            f"{name:32s} {t:.4f} s/trajectory  ratio to paper {t / base:.2f}  "
            f"feasible {100 * np.mean(res.feasible):3.0f} %  cost {np.mean(res.cost):.1f}"
        )


if __name__ == "__main__":
    main()
