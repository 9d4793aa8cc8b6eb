"""The UVMS task as a configuration of :class:`ebmbd.MujocoProblem` (see ``ebmbd.envs.uvms``).

J, the decision map and x_0 are those of :func:`ebmbd.envs.uvms.problem`; only
the implementation differs: the costs are written on named sensors, and g is
either MuJoCo's own distance sensors (``clearance="mujoco"``) or the analytic
``task.clearance`` passed as the generic problem's ``constraint``
(``clearance="analytic"``).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np

from ebmbd.envs.mujoco_problem import MujocoProblem, add_convex_twin
from ebmbd.envs.uvms import task

# The walls measured through their mesh twins (``add_convex_twin``): MuJoCo's convex collider
# gives the true penetration depth inside contact, where its capsule-box function can read a
# capsule deep in a thin wall as clear. The hull and the shell stay boxes: MuJoCo's box-box
# depth is never shallower than the analytic one (docs/mujoco.md).
CONVEX = task.WALLS

# Each constraint entry of the task, as geoms MuJoCo measures: the hull against the box's convex
# shell (as the analytic g does), each arm capsule against the nine walls (their mesh twins).
CLEARANCE = [("hull", "shell")] + [(c, [w + "_convex" for w in task.WALLS]) for c in task.CAPSULES]


class UVMSMujocoProblem(MujocoProblem):
    """:class:`MujocoProblem` with the UVMS task's attributes and outputs.

    Extra attributes (as on ``UVMSProblem``): ``geometry`` (``task.TaskGeometry`` of the
    compiled model's sensordata), ``action_scale`` (11,), ``control_weights`` (11,).
    ``outputs`` adds ``wrist`` (H+1, 3), ``clearance`` (H+1,), ``success``,
    ``final_inside`` and ``final_distance``.
    """

    geometry: task.TaskGeometry
    action_scale: np.ndarray
    control_weights: np.ndarray

    def outputs(self, decision: jnp.ndarray) -> dict[str, jnp.ndarray]:
        out = super().outputs(decision)
        clear = jnp.min(out["constraints"], axis=-1)
        u = self.actions(decision)
        sens = self.backend.sensordata(u[None])[0]
        wrist = task.sensor(sens, self.geometry, "wrist_pos")
        inside = task.wrist_inside(sens, self.geometry)[-1]
        out.update(
            clearance=clear,
            wrist=wrist,
            success=inside & (jnp.min(clear) >= 0),
            final_inside=inside,
            final_distance=jnp.linalg.norm(wrist[-1] - jnp.asarray(self.geometry.target, wrist.dtype)),
        )
        return out


def build(
    backend: str,
    horizon: int,
    *,
    clearance: str,
    timestep,
    arm_start,
    control_weights,
    **backend_options,
) -> UVMSMujocoProblem:
    from ebmbd.envs import uvms

    if clearance not in ("mujoco", "analytic"):
        raise ValueError(f"clearance must be 'mujoco' or 'analytic', got {clearance!r}")
    weights = np.asarray(control_weights, dtype=np.float64)
    if weights.shape != (uvms.ACTION_DIM,) or np.any(weights < 0) or not np.all(np.isfinite(weights)):
        raise ValueError(
            f"control_weights must be {uvms.ACTION_DIM} non-negative numbers, got {control_weights!r}"
        )
    base = uvms.load_model(timestep)
    qpos0 = uvms.initial_qpos(base, arm_start)
    spec = mujoco.MjSpec.from_file(str(uvms.MODEL_PATH))
    if timestep is not None:
        spec.option.timestep = float(timestep)
    if clearance == "mujoco":
        for n in CONVEX:
            add_convex_twin(spec, n)
    geo0 = task.task_geometry(base)  # sensor layout of the file, for the analytic constraint
    target = jnp.asarray(geo0.target, jnp.float32)
    scale = np.array([1.0 / uvms.THRUST_SCALE] * uvms.NUM_THRUSTERS + [1.0 / uvms.JOINT_SCALE] * 3)
    low, high = base.actuator_ctrlrange[:, 0].copy(), base.actuator_ctrlrange[:, 1].copy()

    def norm(v):
        return jnp.sqrt(jnp.sum(v * v, axis=-1))

    def terms(s):
        return 10.0 * norm(s["wrist_pos"] - target.astype(s["wrist_pos"].dtype)) + norm(s["hull_quat"][1:])

    def stage_cost(s, u):
        return terms(s) + norm(u * jnp.asarray(weights, u.dtype))

    def terminal_cost(s):
        return 100.0 * terms(s)

    def ctrl_map(y):
        u = y / jnp.asarray(scale, y.dtype)
        return jnp.clip(u, jnp.asarray(low, y.dtype), jnp.asarray(high, y.dtype))

    constraint = None
    if clearance == "analytic":
        order = sorted(geo0.slices, key=lambda n: geo0.slices[n][0])
        packed = dataclasses.replace(geo0, slices={})
        offset = 0
        for n in order:
            packed.slices[n] = (offset, geo0.slices[n][1])
            offset += geo0.slices[n][1]

        def constraint(s):
            raw = jnp.concatenate([jnp.atleast_1d(s[n]) for n in order])
            return task.clearance(raw[None, None], packed)[0, 0]

    prob = UVMSMujocoProblem(
        spec,
        horizon=horizon,
        stage_cost=stage_cost,
        terminal_cost=terminal_cost,
        clearance=CLEARANCE if clearance == "mujoco" else (),
        qpos0=qpos0,
        backend=backend,
        constraint=constraint,
        ctrl_map=ctrl_map,
        backend_options=backend_options,
        name="uvms",
        info={"backend": backend, "clearance": clearance},
    )
    prob.geometry = task.task_geometry(prob.model)
    prob.action_scale = scale
    prob.control_weights = weights
    return prob


__all__ = ["CLEARANCE", "UVMSMujocoProblem", "build"]
