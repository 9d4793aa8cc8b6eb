"""Compile time of the UVMS solve: ``python benchmarks/uvms_compile.py [--samples 128 --steps 60]``.

Compiles Table II's EB-MBD (``uvms.methods()["eb-mbd"]``) at the given budget, as
``ebmbd.solve`` does on its first call, and prints the wall and CPU seconds of the compile
and the size of the lowered program (StableHLO lines). To compare with another version of the library, run
this file with that version first on the path (e.g. ``PYTHONPATH=../old/src``).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from functools import partial

import jax

import ebmbd
from ebmbd.envs import uvms
from ebmbd.solver import _compiled, _keys, run


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=128)
    p.add_argument("--steps", type=int, default=60)
    a = p.parse_args()
    problem = uvms.problem()
    method = dataclasses.replace(uvms.methods()["eb-mbd"], num_samples=a.samples, num_steps=a.steps)
    lines = jax.jit(partial(run, problem, method)).lower(_keys([0])[0]).as_text().count("\n")
    wall, cpu = time.perf_counter(), time.process_time()
    _compiled(problem, method, None, False)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"ebmbd from {ebmbd.__file__}")
    print(
        f"UVMS EB-MBD, {a.samples} x {a.steps}: compile {wall:.1f} s wall, {cpu:.1f} s CPU; "
        f"{lines} StableHLO lines"
    )


if __name__ == "__main__":
    main()
