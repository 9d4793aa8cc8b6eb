"""Shared timing helpers of the benchmark scripts."""

from __future__ import annotations

import time

import jax
import numpy as np

from ebmbd._devices import compiler_options


def best_time(fn, *args, repeats: int = 3) -> float:
    """Best wall time in seconds of ``fn(*args)`` over ``repeats`` runs, after one warm-up run."""
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def compiled_like_solver(problem, fn, *args):
    """``fn`` jitted for ``args`` with the XLA options the solver compiles ``problem``'s loop with."""
    return jax.jit(fn).lower(*args).compile(compiler_options=compiler_options(problem) or None)
