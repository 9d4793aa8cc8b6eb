"""The solver's results on Table I and Table II, to compare two versions of the library.

``python benchmarks/solver_results.py --save new.npz [--compare old.npz]``

Solves the Table I task (``--seeds`` seeds, 350 x 100) with the paper's configuration, the
default ``EBMBD`` and ``MBD``, and the UVMS task (``--uvms-seeds`` seeds) with Table II's
EB-MBD at the fast budget of ``uvms.methods()``. Prints each configuration's feasible (UVMS:
success) percentage, mean cost and status counts; ``--save`` stores the per-seed results,
``--compare`` prints how many seeds give the same status and the largest cost difference
against a file saved by another version (run with that version first on the path, e.g.
``PYTHONPATH=../old/src``).
"""

from __future__ import annotations

import argparse

import numpy as np

import ebmbd
from ebmbd.envs import obstacles2d, uvms
from ebmbd.presets import PAPER_2D_BARRIER


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--uvms-seeds", type=int, default=8)
    p.add_argument("--save", default=None)
    p.add_argument("--compare", default=None)
    a = p.parse_args()
    size = dict(num_samples=350, num_steps=100)
    plane = obstacles2d.problem()
    runs = {
        "Table I, paper": (plane, ebmbd.EBMBD(**size, temperature=0.01, barrier=PAPER_2D_BARRIER), a.seeds),
        "Table I, EBMBD default": (plane, ebmbd.EBMBD(**size), a.seeds),
        "Table I, MBD": (plane, ebmbd.MBD(**size, temperature=0.01), a.seeds),
        "Table II, EB-MBD": (uvms.problem(), uvms.methods()["eb-mbd"], a.uvms_seeds),
    }
    saved = {}
    old = np.load(a.compare) if a.compare else None
    print(f"ebmbd from {ebmbd.__file__}")
    for name, (problem, method, seeds) in runs.items():
        if seeds <= 0:
            continue
        res = ebmbd.solve_batch(problem, method, seeds=range(seeds))
        ok = res.success if res.success is not None else res.feasible
        status = np.bincount(np.asarray(res.status), minlength=4)
        line = f"{name:24s} {'success' if res.success is not None else 'feasible'} {100 * np.mean(ok):5.1f} %"
        line += f"  cost {np.mean(res.cost):8.3f}  status counts {status.tolist()}"
        for field in ("cost", "status", "feasible"):
            saved[f"{name}/{field}"] = np.asarray(getattr(res, field))
        if old is not None and f"{name}/cost" in old:
            same = np.mean(old[f"{name}/status"] == saved[f"{name}/status"])
            diff = np.max(np.abs(old[f"{name}/cost"] - saved[f"{name}/cost"]))
            line += f"  vs --compare: same status {100 * same:.0f} %, max |cost diff| {diff:.3g}"
        print(line, flush=True)
    if a.save:
        np.savez(a.save, **saved)


if __name__ == "__main__":
    main()
