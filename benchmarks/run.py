"""Benchmark harness: ``python benchmarks/run.py [--out benchmarks/results.json] [--uvms paper|fast|skip]``.

Prints a table and writes JSON with:

* 2D Table I (50 seeds, 350 samples, 100 steps, H = 70; the pure-JAX backend), with the paper's
  configuration and with the default ``EBMBD(num_samples=350, num_steps=100)``: compile time and time
  per trajectory after compilation (the best of 3 batches), sampled trajectories (samples) and
  simulated steps per second, for the exact circle geometry and the
  certified SDF grid; the paper's configuration with its threefry noise and with
  ``noise="hash"`` (``ebmbd.noise``), the default with its hash noise, with
  ``noise="threefry"`` and with white noise only (``noise_correlation=0.0``); their ratios,
  and the Table I quality figures of each;
* a profile of one reverse step at the same batch size: sampling (RNG),
  rollout, constraint distance, softmax and weighting, and the remainder
  (loop and Python overhead), each timed as its own jitted function;
* FLOPs per trajectory from XLA's cost analysis against this machine's peak,
  and both cores' utilisation (process CPU time / (wall time x cores));
* UVMS: the report of ``benchmarks/uvms_rollout.py``: raw ``mujoco.rollout``
  steps/s on the UVMS model, the solver's steps/s and their ratio, at Table II's
  budget (the paper's 700 x 120 x 100, the best of 2; ``--uvms fast``: the 128 x 60 x 100
  of ``envs.uvms.methods()``, the best of 3).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import sys
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import ebmbd
from ebmbd.barriers import barrier_cost
from ebmbd.envs import obstacles2d
from ebmbd.experiments.suite import with_white
from ebmbd.methods.mbd import masked_softmax
from ebmbd.noise import standard_normal
from ebmbd.solver import _keys, run

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, compiled_like_solver  # noqa: E402

SEEDS = 50
REPEATS = 3  # timed batches per configuration; the best is reported


def cpu_peak_gflops() -> tuple[float, str]:
    """Peak float32 GFLOP/s: cores x clock x 32 (two 8-wide FMA units per core, AVX2)."""
    info = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    mhz = max((float(ln.split(":")[1]) for ln in info.splitlines() if ln.startswith("cpu MHz")), default=0.0)
    cores = os.cpu_count() or 1
    flags = info
    width = 64 if " avx512f" in flags else 32
    return cores * mhz / 1e3 * width, f"{cores} cores x {mhz / 1e3:.2f} GHz x {width} flop/cycle"


def bench_2d(out: dict) -> None:
    threefry = obstacles2d.methods()["eb-mbd"]
    fast = dataclasses.replace(threefry, noise="hash")
    default = ebmbd.EBMBD(num_samples=threefry.num_samples, num_steps=threefry.num_steps)
    rows = {}
    for label, problem, method in (
        ("exact circles", obstacles2d.problem(), threefry),
        ("exact circles, the default EBMBD", obstacles2d.problem(), default),
        (
            "exact circles, the default EBMBD, noise='threefry'",
            obstacles2d.problem(),
            dataclasses.replace(default, noise="threefry"),
        ),
        (
            "exact circles, the default EBMBD, white noise only",
            obstacles2d.problem(),
            with_white(default),
        ),
        ("SDF grid h=0.02", obstacles2d.problem(sdf_resolution=0.02), threefry),
        ("exact circles, noise='hash'", obstacles2d.problem(), fast),
        ("SDF grid h=0.02, noise='hash'", obstacles2d.problem(sdf_resolution=0.02), fast),
    ):
        res = ebmbd.solve_batch(problem, method, seeds=range(SEEDS))
        compile_s = res.compile_s
        runs = []  # the best of REPEATS timed batches (the results are identical each time)
        for _ in range(REPEATS):
            r0 = resource.getrusage(resource.RUSAGE_SELF)
            t0 = time.perf_counter()
            res = ebmbd.solve_batch(problem, method, seeds=range(SEEDS))
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            runs.append((float(res.runtime_s[0]), cpu / (wall * (os.cpu_count() or 1))))
        s_per_traj, utilisation = min(runs)
        fd = obstacles2d.final_distance(res.states)
        rollouts = method.num_samples * method.num_steps  # sampled trajectories per solve
        rows[label] = {
            "s_per_traj": s_per_traj,
            "samples_per_s": rollouts / s_per_traj,
            "rollout_steps_per_s": rollouts * problem.decision_shape[0] / s_per_traj,
            "compile_s": compile_s,
            "utilisation": utilisation,
            "mean_cost": float(np.mean(res.cost)),
            "mean_final_distance": float(np.mean(fd)),
            "feasible_pct": 100 * float(np.mean(res.feasible)),
        }
    for label, r in rows.items():
        exact = "exact circles, noise='hash'" if "hash" in label else "exact circles"
        r["ratio_to_exact"] = r["s_per_traj"] / rows[exact]["s_per_traj"]
        r["ratio_to_threefry_exact"] = r["s_per_traj"] / rows["exact circles"]["s_per_traj"]
    out["table1"] = rows


def profile_step(out: dict) -> None:
    """One reverse step of the 50-seed batch, split into its parts (single device)."""
    problem = obstacles2d.problem()
    method = obstacles2d.methods()["eb-mbd"]
    n = SEEDS * method.num_samples
    key = jax.random.PRNGKey(0)
    y = jax.random.normal(key, (n, 70, 2))
    ev = jax.jit(problem.evaluate)(y)

    def rng(k):
        return jax.random.normal(k, (n, 70, 2))

    def rng_hash(k):
        return standard_normal(k, (n, 70, 2), "hash")

    def rollout(y):  # the evaluator's own dynamics (prefix sums as a matmul)
        return problem.positions(y)

    def weighting(y, cost, cons):
        b = barrier_cost(cons, 0.1, 1.0).reshape(SEEDS, -1)
        j = cost.reshape(SEEDS, -1) + b
        w = jax.vmap(masked_softmax)(-jnp.where(jnp.isfinite(j), j, 0) / 0.01, jnp.isfinite(j))
        return jnp.einsum("sn,snhm->shm", w, y.reshape(SEEDS, -1, 70, 2))

    compiled = partial(compiled_like_solver, problem)  # with the solver's XLA options

    t_eval = best_time(compiled(problem.evaluate, y), y)
    t_roll = best_time(compiled(rollout, y), y)
    parts = {
        "sampling (RNG)": best_time(compiled(rng, key), key),
        "rollout (dynamics as a prefix-sum matmul)": t_roll,
        "cost and constraint distance (rest of evaluate)": max(t_eval - t_roll, 0.0),
        "softmax and weighting": best_time(
            compiled(weighting, y, ev.cost, ev.constraints), y, ev.cost, ev.constraints
        ),
    }
    keys = _keys(range(SEEDS))
    per_step = (
        best_time(compiled(jax.vmap(partial(run, problem, method)), keys), keys, repeats=2) / method.num_steps
    )
    parts["loop, cost terms and overhead (remainder)"] = max(per_step - sum(parts.values()), 0.0)
    out["profile_one_step_single_device_s"] = {"total": per_step, **parts}
    out["rng_hash_one_step_s"] = best_time(compiled(rng_hash, key), key)
    # XLA's cost analysis counts a loop body once, so count one reverse step of the whole
    # batch (sample, evaluate, update) and scale by the number of steps.
    shape = problem.decision_shape

    def one_step(key):
        state = method.init(shape, key)
        samples = method.sample(state, 0, key, shape)
        return method.update(state, 0, samples, problem.evaluate(samples), problem).x

    step_cost = jax.jit(jax.vmap(one_step)).lower(keys).compile().cost_analysis()
    step_cost = step_cost[0] if isinstance(step_cost, list | tuple) else step_cost
    flops = float(step_cost.get("flops", float("nan"))) * method.num_steps / SEEDS
    peak, how = cpu_peak_gflops()
    t = out["table1"]["exact circles"]["s_per_traj"]
    out["flops"] = {
        "per_trajectory_gflop": flops / 1e9,
        "achieved_gflops": flops / 1e9 / t,
        "machine_peak_gflops": peak,
        "peak_basis": how,
        "fraction_of_peak": flops / 1e9 / t / peak if peak else float("nan"),
    }


UVMS_BUDGETS = {"paper": ["--samples", "700", "--steps", "120", "--repeats", "2"], "fast": []}


def bench_uvms(out: dict, budget: str) -> None:
    """Runs ``benchmarks/uvms_rollout.py`` (native backend) at ``budget`` and keeps its report."""
    import subprocess

    script = Path(__file__).parent / "uvms_rollout.py"
    cmd = [sys.executable, str(script), *UVMS_BUDGETS[budget]]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    out["uvms"] = {
        "budget": budget,
        "returncode": proc.returncode,
        "report": lines or proc.stderr.splitlines()[-5:],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description="ebmbd benchmark harness")
    ap.add_argument("--out", default="benchmarks/results.json")
    ap.add_argument(
        "--uvms",
        choices=[*UVMS_BUDGETS, "skip"],
        default="paper",
        help="UVMS budget: the paper's (Table II's, about 4 minutes), uvms.methods()'s fast one, or skip",
    )
    args = ap.parse_args()
    out: dict = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
    }
    bench_2d(out)
    profile_step(out)
    if args.uvms != "skip":
        bench_uvms(out, args.uvms)
    print(f"machine: {out['machine']}; JAX {out['jax']}; devices {len(out['devices'])}")
    print("\n2D Table I, 50 seeds, EB-MBD (authors' code: 0.744 s/trajectory on this machine size)")
    print(
        "| configuration | s/trajectory | ratio to exact (same noise) | ratio to threefry exact "
        "| M samples/s | M rollout steps/s | compile s | CPU utilisation | cost | final distance "
        "| feasible % |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for k, r in out["table1"].items():
        print(
            f"| {k} | {r['s_per_traj']:.4f} | {r['ratio_to_exact']:.2f} | "
            f"{r['ratio_to_threefry_exact']:.2f} | {r['samples_per_s'] / 1e6:.3f} | "
            f"{r['rollout_steps_per_s'] / 1e6:.1f} | "
            f"{r['compile_s']:.1f} | {100 * r['utilisation']:.0f} % | {r['mean_cost']:.2f} | "
            f"{r['mean_final_distance']:.4f} | {r['feasible_pct']:.0f} |"
        )
    prof = out["profile_one_step_single_device_s"]
    print(
        f"\nprofile of one reverse step, single device, {SEEDS * 350} samples: {1e3 * prof['total']:.1f} ms"
    )
    for k, v in prof.items():
        if k != "total":
            print(f"  {k:45s} {1e3 * v:7.2f} ms  ({100 * v / prof['total']:.0f} %)")
    print(f"  {'sampling with noise=hash instead':45s} {1e3 * out['rng_hash_one_step_s']:7.2f} ms")
    f = out["flops"]
    print(
        f"\nFLOPs: {f['per_trajectory_gflop']:.3f} GFLOP/trajectory, achieved {f['achieved_gflops']:.1f} "
        f"GFLOP/s of a {f['machine_peak_gflops']:.0f} GFLOP/s peak ({f['peak_basis']}): "
        f"{100 * f['fraction_of_peak']:.1f} %"
    )
    if "uvms" in out:
        print(f"\nUVMS (benchmarks/uvms_rollout.py, {out['uvms']['budget']} budget):")
        print("\n".join("  " + ln for ln in out["uvms"]["report"]))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
