"""Success rate of one UVMS configuration over a range of seeds (the sweeps behind ``uvms.methods()``).

    python studies/uvms_sweep.py --seeds 50:70                                  # Table II's EB-MBD
    python studies/uvms_sweep.py --seeds 50:70 --c-max 0.13                     # one barrier change
    python studies/uvms_sweep.py --seeds 50:70 --output-rule iterate            # the default rule
    python studies/uvms_sweep.py --seeds 0:18 --samples 512

Starts from ``uvms.methods()["eb-mbd"]`` and replaces what the options name.
Prints success %, wrist-inside %, mean cost, the margins and seconds per solve.
Seeds 0-49 are the ones ``ebmbd reproduce table2`` reports; tune on others.
``--noise threefry`` draws the noise with JAX's generator, and ``EBMBD_XLA_FLAGS=0``
compiles without the solver's XLA options (see docs/table2.md for the sweeps).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

import ebmbd
from ebmbd.envs import uvms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="50:70", help="START:END (END excluded)")
    ap.add_argument("--c-max", type=float)
    ap.add_argument("--kappa", type=float)
    ap.add_argument("--mu", type=float)
    ap.add_argument("--samples", type=int)
    ap.add_argument("--steps", type=int)
    ap.add_argument("--temperature", type=float)
    ap.add_argument("--output-rule", choices=("iterate", "lowest-cost"))
    ap.add_argument("--noise", choices=ebmbd.noise.GENERATORS)
    ap.add_argument("--adaptive", action="store_true", help="use ebmbd.AdaptiveBarrier() instead")
    a = ap.parse_args()
    start, end = (int(v) for v in a.seeds.split(":"))
    method = uvms.methods()["eb-mbd"]
    barrier = {k: v for k, v in (("c_max", a.c_max), ("kappa", a.kappa), ("mu", a.mu)) if v is not None}
    method = dataclasses.replace(
        method,
        barrier=ebmbd.AdaptiveBarrier() if a.adaptive else dataclasses.replace(method.barrier, **barrier),
    )
    options = {
        k: v
        for k, v in (
            ("num_samples", a.samples),
            ("num_steps", a.steps),
            ("temperature", a.temperature),
            ("output_rule", a.output_rule),
            ("noise", a.noise),
        )
        if v is not None
    }
    method = dataclasses.replace(method, **options)
    print(method)
    problem = uvms.problem()
    t0 = time.perf_counter()
    res = [ebmbd.solve(problem, method, seed=s) for s in range(start, end)]
    n = len(res)
    print(
        f"seeds {start}..{end - 1}: success {100 * np.mean([bool(r.success) for r in res]):.0f} %, "
        f"wrist inside {100 * np.mean([bool(r.extras['final_inside']) for r in res]):.0f} %, "
        f"mean cost {np.mean([float(r.cost) for r in res]):.1f}, "
        f"{(time.perf_counter() - t0) / n:.1f} s/solve (first includes compiling)"
    )
    print("margins:", [round(float(r.margin), 3) for r in res])


if __name__ == "__main__":
    main()
