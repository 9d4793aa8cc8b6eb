"""Where a UVMS replan's wall time goes: its solves against the rollouts they are made of.

For the ``ebmbd reproduce mpc --task uvms`` settings (overridable), it compiles the
controller's pieces, then times, best of ``--repeat`` on this machine:

* one evaluation of the samples from a measured state (native rollouts of N x H
  steps and the jitted J and g), the floor of any solve;
* each piece the loop runs: a warm replan (``warm_steps`` steps), the shield's check
  of one plan, a cold recovery and a restoration (``recovery_steps`` each);

and prints each piece's wall time, its ratio to its evaluations' count times one
evaluation (1.0: the solve costs its rollouts and nothing else), and the real-time
factor a loop of warm replans would reach, replan_every * dt / (warm replan wall).
Wall times depend on the machine's load: run it idle, or read them as shared.

    PYTHONPATH=src python benchmarks/mpc_uvms_replan.py --samples 64 --warm-steps 3
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from ebmbd.experiments import mpc as exp


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    p = argparse.ArgumentParser()
    exp.add_arguments(p)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(["--out", "unused", *__import__("sys").argv[1:]])
    cfg = exp.settings(a)
    task, plant = exp.make_task(cfg, 100)
    ctl = exp.controller(cfg, "eb-mbd", task)
    t0 = time.perf_counter()
    meas = (plant.data.qpos.copy(), plant.data.qvel.copy())
    ctl.compile(meas)
    print(f"compile {time.perf_counter() - t0:.1f} s")
    params = task.params(plant.measure(), 0)
    plan = np.zeros(task.decision_shape, np.float32)
    key = jax.random.PRNGKey(0)
    problem = task.problem(params)
    n = cfg["samples"]
    decisions = np.random.default_rng(0).normal(size=(n, *task.decision_shape)).astype(np.float32)
    evaluate = jax.jit(problem.evaluate)
    jax.block_until_ready(evaluate(decisions))
    one = _best(lambda: evaluate(decisions), a.repeat)
    print(f"one evaluation of {n} samples x H={cfg['horizon']}: {one:.3f} s")
    dt = float(plant.dt)
    pieces = {"warm": cfg["warm_steps"] + 1, "check": 1 / n, "cold": cfg["recovery_steps"] + 1}
    pieces["restore"] = cfg["recovery_steps"] + cfg["warm_steps"] + 4
    for which, evals in pieces.items():
        wall = _best(lambda w=which: ctl._solve(w, params, plan, key)[0], a.repeat)
        print(f"{which:8s} {wall:7.3f} s  ratio to {evals:g} evaluations: {wall / (evals * one):.2f}")
        if which == "warm":
            print(
                f"  real-time factor of warm replans every {cfg['replan_every']} steps: "
                f"{cfg['replan_every'] * dt / wall:.2f}"
            )


if __name__ == "__main__":
    main()
