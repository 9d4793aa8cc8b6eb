"""Where a UVMS replan's wall time goes: its solves against the rollouts they are made of.

For the ``ebmbd reproduce mpc --task uvms`` settings (overridable), it compiles the
controller's pieces, then runs each piece the loop uses ``--repeat`` times: a warm
replan (``warm_steps`` steps), the shield's check of one plan, a cold recovery and a
restoration (``recovery_steps`` each). For the best run of each it prints the wall
time, the part spent in the native rollouts (``StateRollout.host``), the part in the
jitted J and g (``Task.scorer``), the rest (the method's steps, the host callback's
transfers), and the number of simulated steps. It also prints the real-time factor a
loop of warm replans would reach, replan_every * dt / (warm replan wall), and the
rollouts' rate in steps per second. Wall times depend on the machine's load: run it
idle, or read them as shared.

    PYTHONPATH=src python benchmarks/mpc_uvms_replan.py
    PYTHONPATH=src python benchmarks/mpc_uvms_replan.py --samples 128 --warm-steps 6 --recovery-steps 60
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from ebmbd.experiments import mpc as exp


def main() -> None:
    p = argparse.ArgumentParser()
    exp.add_arguments(p)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(["--out", "unused", *sys.argv[1:]])
    cfg = exp.settings(a)
    task, plant = exp.make_task(cfg, 100)
    ctl = exp.controller(cfg, "eb-mbd", task)
    spent = {"rollouts": 0.0, "J and g": 0.0, "steps": 0}
    host, scorer = task.rollout.host, task.scorer

    def timed_host(state0, controls, *args, **kw):
        t = time.perf_counter()
        out = host(state0, controls, *args, **kw)
        spent["rollouts"] += time.perf_counter() - t
        spent["steps"] += controls.shape[0] * (controls.shape[1] + 1)
        return out

    def timed_scorer(*args):
        t = time.perf_counter()
        out = jax.block_until_ready(scorer(*args))
        spent["J and g"] += time.perf_counter() - t
        return out

    task.rollout.host = timed_host
    task.scorer = timed_scorer  # the problems the pieces trace call it
    t0 = time.perf_counter()
    ctl.compile((plant.data.qpos.copy(), plant.data.qvel.copy()))
    print(f"compile {time.perf_counter() - t0:.1f} s")
    params = task.params(plant.measure(), 0)
    plan = np.zeros(task.decision_shape, np.float32)
    key = jax.random.PRNGKey(0)
    dt = float(plant.dt)
    print(f"{'piece':8s} {'wall s':>7s} {'rollouts':>9s} {'J and g':>8s} {'rest':>6s} {'steps':>8s}")
    for which in ("warm", "check", "cold", "restore"):
        best = None
        for _ in range(a.repeat):
            spent.update({"rollouts": 0.0, "J and g": 0.0, "steps": 0})
            t = time.perf_counter()
            ctl._solve(which, params, plan, key)
            row = (time.perf_counter() - t, spent["rollouts"], spent["J and g"], spent["steps"])
            best = row if best is None or row[0] < best[0] else best
        wall, ro, jg, steps = best
        print(f"{which:8s} {wall:7.3f} {ro:9.3f} {jg:8.3f} {wall - ro - jg:6.3f} {steps:8d}")
        if which == "warm":
            warm_wall, warm_ro, warm_steps = wall, ro, steps
    print(f"rollouts: {warm_steps / warm_ro / 1e3:.0f} k steps/s in the warm replan")
    print(
        f"real-time factor of warm replans every {cfg['replan_every']} steps: "
        f"{cfg['replan_every'] * dt / warm_wall:.2f}"
    )


if __name__ == "__main__":
    main()
