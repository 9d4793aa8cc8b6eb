"""UVMS closed loop: the first plan executed on the disturbed plant blind, and through its tracking law.

For each seed the first plan of ``ebmbd reproduce mpc --task uvms`` (the feasible one of lowest
model cost J of ``--restarts`` cold solves, made at rest from the plant's first measurement, as
the controller makes it) is executed on the plant of that seed (0.1 m/s current with gusts,
±10 % thrust errors, sensor noise) for the episode's 150 steps, with no replans:

* blind: the plan's actions, then the hold action;
* tracked: through ``closed_loop.Task.feedback`` (time-varying LQR along the plan's nominal
  states, :mod:`ebmbd.tracking`), measuring the plant every step.

It prints whether the plan ends inside the box in the model, and for each execution whether the
wrist ends inside the box, the smallest true clearance, and (tracked) the largest distance of
the vehicle from the plan's nominal position during the plan. The law's weights can be changed:

    PYTHONPATH=src python studies/mpc_uvms_tracking.py --first-seed 100 --seeds 5 --restarts 8 \
        [--position-weight 1000 --velocity-weight 1 --control-weight 1e-4]
"""

from __future__ import annotations

import argparse
import sys

import jax
import mujoco
import numpy as np

from ebmbd.envs.uvms import closed_loop
from ebmbd.envs.uvms import task as uvms_task
from ebmbd.experiments import mpc as exp


def first_plan(cfg: dict, seed: int, restarts: int):
    """(task, params, plan, J): the controller's first plan of ``seed``, its cost J and the
    measurement it was made from."""
    task, plant = exp.make_task(cfg, seed)
    ctl = exp.controller(cfg, "eb-mbd", task)
    ctl.compile((plant.data.qpos.copy(), plant.data.qvel.copy()))
    task.reset()
    params = task.params(plant.measure(), 0)
    best, _, _, _ = ctl._first_plan(params, jax.random.PRNGKey(int(seed)))
    assert ctl.first_restarts == restarts
    return task, params, np.asarray(best["decision"], np.float32), float(best["cost"])


def execute(cfg: dict, seed: int, task, plan, law=None) -> tuple[bool, float, float]:
    """(wrist inside at the end, min true clearance, largest vehicle distance from the nominal) on a
    fresh plant of ``seed``: the plan's rows blind, or the law's actions."""
    _, plant = exp.make_task(cfg, seed)
    plant.measure()  # the first measurement, as the controller takes it before the episode
    clear, err = [plant.clearance()], [0.0]
    hold = task.action(np.zeros(plan.shape[1], np.float32))
    for k in range(cfg["episode_steps"]):
        if law is None:
            u = task.action(plan[k]) if k < len(plan) else hold
        else:
            measurement = plant.measure()
            u = law.action(k, measurement)
            if k <= len(plan):
                err.append(float(np.linalg.norm(plant.data.qpos[:3] - law.qpos[k, :3])))
        plant.step(u)
        clear.append(plant.clearance())
    return plant.wrist_inside(), float(min(clear)), float(max(err))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--restarts", type=int, default=8)
    ap.add_argument("--position-weight", type=float, default=closed_loop.Task.track_position)
    ap.add_argument("--velocity-weight", type=float, default=closed_loop.Task.track_velocity)
    ap.add_argument("--control-weight", type=float, default=closed_loop.Task.track_control)
    a = ap.parse_args(argv)
    p = argparse.ArgumentParser()
    exp.add_arguments(p)
    cfg = exp.settings(p.parse_args(["--out", "unused", "--first-restarts", str(a.restarts)]))
    counts = {"model": 0, "blind": 0, "tracked": 0, "tracked collided": 0}
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        task, params, plan, cost = first_plan(cfg, seed, a.restarts)
        task.track_position, task.track_velocity = a.position_weight, a.velocity_weight
        task.track_control = a.control_weight
        law = task.feedback(params, plan)
        data = mujoco.MjData(task.rollout.model)
        data.qpos[:] = law.qpos[len(plan)]
        mujoco.mj_forward(task.rollout.model, data)
        sens = data.sensordata[None, None].astype(np.float32)
        in_model = bool(np.asarray(uvms_task.wrist_inside(sens, task.base.geometry))[0, 0])
        blind = execute(cfg, seed, task, plan)
        tracked = execute(cfg, seed, task, plan, law)
        counts["model"] += in_model
        counts["blind"] += blind[0] and blind[1] >= 0
        counts["tracked"] += tracked[0] and tracked[1] >= 0
        counts["tracked collided"] += tracked[1] < 0
        print(
            f"seed {seed}: first plan J {cost:.1f}, inside at x_H in the model {in_model:d} | blind: inside "
            f"{blind[0]:d}, min g {blind[1]:+.4f} m | tracked: inside {tracked[0]:d}, "
            f"min g {tracked[1]:+.4f} m, vehicle at most {tracked[2]:.3f} m from the nominal",
            flush=True,
        )
    n = a.seeds
    print(
        f"{n} seeds: first plan inside in the model {counts['model']}; inside without collision: blind "
        f"{counts['blind']}, tracked {counts['tracked']} (tracked collided {counts['tracked collided']})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
