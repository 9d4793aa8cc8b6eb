"""Compile cost of each trace of the UVMS evaluation: ``python benchmarks/uvms_compile_parts.py``.

The solver traces ``problem.evaluate`` once, for the step's N samples (the final pair is
evaluated in a last pass through the loop), and ``problem.outputs`` for the returned decision;
earlier versions of the library also traced ``evaluate`` for the final pair on its own (2 rows).
This compiles each of the three alone (the lowered program's StableHLO lines, CPU and wall
seconds of the compile) and then the whole solve of Table II's EB-MBD at the fast budget, so
that the share of the traces in the solve's compile time can be read off. CPU seconds are
the figure to compare on a shared machine; run it with another version first on the path
(``PYTHONPATH=../old/src``) to compare.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp

from ebmbd.envs import uvms
from ebmbd.solver import _compiled


def compile_time(name: str, fn, *args) -> None:
    lowered = jax.jit(fn).lower(*args)
    lines = lowered.as_text().count("\n")
    cpu, wall = time.process_time(), time.perf_counter()
    lowered.compile()
    print(
        f"{name:22s} {lines:6d} StableHLO lines  compile {time.process_time() - cpu:5.1f} s CPU "
        f"{time.perf_counter() - wall:5.1f} s wall",
        flush=True,
    )


def main() -> None:
    problem = uvms.problem()
    method = uvms.methods()["eb-mbd"]
    shape = tuple(problem.decision_shape)
    compile_time(
        f"evaluate, {method.num_samples} rows", problem.evaluate, jnp.zeros((method.num_samples, *shape))
    )
    compile_time("evaluate, 2 rows", problem.evaluate, jnp.zeros((2, *shape)))
    compile_time("outputs", problem.outputs, jnp.zeros(shape))
    cpu, wall = time.process_time(), time.perf_counter()
    _compiled(problem, method, None, False)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    print(f"{'whole solve':22s} {'':22s} compile {cpu:5.1f} s CPU {wall:5.1f} s wall")


if __name__ == "__main__":
    main()
