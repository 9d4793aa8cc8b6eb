"""UVMS rollout throughput: raw rollouts vs the EB-MBD solver, in one process.

Prints, for the native backend:
* raw ``mujoco.rollout`` steps/s (bare calls on the backend's persistent thread pool,
  ``num_samples`` rollouts of ``horizon + 1`` steps, sensors only, repeated ``num_steps`` times);
* the solver's steps/s for one EB-MBD solve at the same budget (same number of
  simulated steps: ``num_samples x num_steps x (horizon + 1)``) with the dead skipped
  (``UVMSProblem(skip_dead=True)``, the default: rollouts in ``--segments`` pieces, a sample
  no longer simulated after the piece in which it died), and the same solve without skipping;
* their ratios, solver time / raw rollout time (1.0: the solve costs what simulating every
  sample to the horizon costs), each time the best of ``--repeats`` alternating runs (solves
  with seeds 1, 2, ...), and the share of the steps the skipping solve simulated;
* one batch evaluation split into raw rollout, the rollout through
  ``jax.pure_callback``, the clearance g, and the whole ``evaluate``, and one
  step's noise draw with each generator of ``ebmbd.noise``;
and, with ``--mjx``, MJX steps/s on this machine at a small batch.

Usage::

    python benchmarks/uvms_rollout.py                  # Table II budget of ebmbd.envs.uvms.methods()
    python benchmarks/uvms_rollout.py --samples 700 --steps 120 --repeats 2   # the paper's budget

The last line printed is the ratio the speed target reads: ``ratio solve / raw``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from functools import partial
from pathlib import Path

import jax
import numpy as np

import ebmbd
from ebmbd.envs import uvms
from ebmbd.noise import GENERATORS, standard_normal

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, compiled_like_solver  # noqa: E402


def raw_rollouts(problem, num_samples: int, repeats: int, seed: int = 0) -> float:
    """Seconds for ``repeats`` bare ``mujoco.rollout`` calls of ``num_samples`` random control sequences.

    The backend's thread pool and ``MjData``, ``horizon + 1`` steps (as the solver runs), the
    sensor readings only and preallocated: the least a rollout of these steps can cost.
    """
    be = problem.backend
    rng = np.random.default_rng(seed)
    y = rng.normal(size=(num_samples, problem.horizon, 11)).astype(np.float32)
    ctrl = np.zeros((num_samples, problem.horizon + 1, 11))
    ctrl[:, :-1] = np.asarray(problem.actions(y), dtype=np.float64)
    sens = np.empty((num_samples, problem.horizon + 1, be.model.nsensordata))
    chunk = be.chunk_size or max(1, num_samples // (4 * be.nthread))

    def once():
        be._pool.rollout(be.model, be._datas, be.initial_state, ctrl, sensordata=sens, chunk_size=chunk)

    once()  # warm up
    t0 = time.perf_counter()
    for _ in range(repeats):
        once()
    return time.perf_counter() - t0


def count_simulated_steps(problem) -> list:
    """Count the steps the backend simulates in segments (a list the solves append to)."""
    counts = []
    segment = problem.backend.segment_numpy

    def counting(controls, states, active, dtype=np.float32, steps=None):
        counts.append(int(np.sum(active)) * (controls.shape[1] if steps is None else steps))
        return segment(controls, states, active, dtype, steps)

    problem.backend.segment_numpy = counting
    return counts


def _best_ms(fn, *args) -> float:
    return 1e3 * best_time(fn, *args, repeats=15)


def breakdown(problem, num_samples: int) -> None:
    """One batch evaluation split into its parts: where the solver's overhead goes."""
    import jax.numpy as jnp

    from ebmbd.envs.uvms import task

    y = np.random.default_rng(0).normal(size=(num_samples, problem.horizon, 11)).astype(np.float32)
    u = np.asarray(problem.actions(y), np.float64)
    raw = _best_ms(lambda v: problem.backend.rollout_numpy(v, with_qpos=False, dtype=np.float32), u)
    compiled = partial(compiled_like_solver, problem)  # with the solver's XLA options

    yj, uj = jnp.asarray(y), jnp.asarray(u, jnp.float32)
    via_jax = _best_ms(compiled(problem.backend.sensordata, uj), uj)
    sens = jnp.asarray(problem.backend.rollout_numpy(u)[0], jnp.float32)
    clear = _best_ms(compiled(lambda s: jnp.min(task.clearance(s, problem.geometry), axis=-2), sens), sens)
    full = _best_ms(compiled(problem.evaluate, yj), yj)
    print(
        f"one evaluation of {num_samples} x {problem.horizon + 1} states: raw rollout {raw:.1f} ms, "
        f"through pure_callback {via_jax:.1f} ms, clearance g {clear:.1f} ms, whole evaluate "
        f"{full:.1f} ms ({full / raw:.2f}x raw)"
    )
    key = jax.random.PRNGKey(0)
    draws = {
        gen: _best_ms(compiled(partial(standard_normal, shape=y.shape, generator=gen), key), key)
        for gen in GENERATORS
    }
    print(
        f"one step's noise, {num_samples} x {problem.horizon} x 11 normals: "
        + ", ".join(f"{gen} {ms:.2f} ms" for gen, ms in draws.items())
    )


def main() -> None:
    default = uvms.methods()["eb-mbd"]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=default.num_samples)
    p.add_argument("--steps", type=int, default=default.num_steps)
    p.add_argument("--horizon", type=int, default=100)
    p.add_argument("--nthread", type=int, default=os.cpu_count())
    p.add_argument("--repeats", type=int, default=3, help="raw/solve pairs; the best of each is kept")
    p.add_argument("--segments", type=int, default=None, help="rollout pieces (default: the problem's)")
    p.add_argument("--min-piece-steps", type=int, default=None, help="least rollout steps a piece holds")
    p.add_argument("--mjx", action="store_true", help="also time MJX at 8 samples x horizon 20")
    a = p.parse_args()

    problem = uvms.problem(horizon=a.horizon, nthread=a.nthread)
    if a.segments is not None:
        problem = dataclasses.replace(problem, segments=a.segments)
    if a.min_piece_steps is not None:
        problem = dataclasses.replace(problem, min_piece_steps=a.min_piece_steps)
    live = dataclasses.replace(problem, skip_dead=True)  # stops simulating the dead
    full = dataclasses.replace(problem, skip_dead=False)  # every sample to the horizon
    method = dataclasses.replace(default, num_samples=a.samples, num_steps=a.steps)
    steps = a.samples * a.steps * (a.horizon + 1)
    print(f"machine: {os.cpu_count()} cores, jax {jax.__version__}, nthread {a.nthread}")
    print(
        f"budget: {a.samples} samples x {a.steps} diffusion steps x horizon {a.horizon}"
        f" = {steps / 1e6:.2f} M steps; skip_dead pieces: {live.segments}"
    )

    # Raw rollouts and solves alternate, and each figure is the best of --repeats runs, so a
    # busy moment of the machine inflates neither side of the ratio alone.
    first = ebmbd.solve(live, method, seed=0)  # compiles once, then runs
    ebmbd.solve(full, method, seed=0)
    raw_runs, live_runs, full_runs, success = [], [], [], []
    simulated = count_simulated_steps(live)
    for r in range(a.repeats):
        raw_runs.append(raw_rollouts(problem, a.samples, a.steps))
        res = ebmbd.solve(live, method, seed=1 + r)
        live_runs.append(float(res.runtime_s))
        success.append(bool(res.success))
        same = ebmbd.solve(full, method, seed=1 + r)
        full_runs.append(float(same.runtime_s))
        success[-1] = (success[-1], bool(same.success))
    raw_s, live_s, full_s = min(raw_runs), min(live_runs), min(full_runs)
    samples = a.samples * a.steps  # rollouts of horizon + 1 steps
    print(
        f"raw mujoco.rollout : {raw_s:7.2f} s  {steps / raw_s / 1e6:.3f} M steps/s, "
        f"{samples / raw_s:.0f} samples/s  (best of {a.repeats})"
    )
    print(
        f"EB-MBD solve       : {live_s:7.2f} s  {steps / live_s / 1e6:.3f} M steps/s, "
        f"{samples / live_s:.0f} samples/s, skip_dead=True"
        f" (best of {a.repeats}; compile {first.compile_s:.1f} s, once)"
    )
    print(f"solve, no skipping : {full_s:7.2f} s  (skip_dead=False, best of {a.repeats})")
    share = sum(simulated) / (a.repeats * steps)
    pieces = (
        f"skip_dead simulated {100 * share:.1f} % of every sample's full rollout"
        if simulated
        else f"skip_dead: no pieces ({a.samples} x {a.horizon + 1} steps < 2 x min_piece_steps"
        f" = {2 * live.min_piece_steps}): every sample to the horizon"
    )
    print(f"{pieces}; successes (skip_dead=True, False) of the timed solves: {success}")
    breakdown(full, a.samples)

    if a.mjx:
        small = uvms.problem(backend="mjx", horizon=20)
        y = jax.numpy.zeros((8, 20, 11))
        fn = jax.jit(small.backend.rollout)
        jax.block_until_ready(fn(y))
        t0 = time.perf_counter()
        jax.block_until_ready(fn(y))
        mjx_s = time.perf_counter() - t0
        native = uvms.problem(horizon=20)
        t0 = time.perf_counter()
        native.backend.rollout_numpy(np.zeros((8, 20, 11)))
        nat_s = time.perf_counter() - t0
        n = 8 * 21
        print(
            f"MJX (CPU, 8 x 21)  : {n / mjx_s / 1e6:.4f} M steps/s;"
            f" native, same batch: {n / nat_s / 1e6:.4f} M steps/s"
        )
    print(
        f"ratio solve / raw  : {live_s / raw_s:.3f}   (skip_dead=True; skip_dead=False: {full_s / raw_s:.3f})"
    )


if __name__ == "__main__":
    main()
