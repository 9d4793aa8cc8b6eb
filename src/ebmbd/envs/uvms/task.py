"""The UVMS task (paper §V-C): geometry read from the model, cost J, constraint g, success.

Everything here is plain JAX on the sensor readings a backend returns, so the
native and MJX backends share one implementation of the task.

Sensor layout (``uvms.xml``): the wrist site position, the hull geom's
position and orientation quaternion (the vehicle orientation q), and the
centre and z axis of each arm capsule (base housing, upper arm, forearm with
the jaws).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import mujoco
import numpy as np

from ebmbd.envs.uvms import geometry

WALLS = (
    "wall_back",
    "wall_left",
    "wall_right",
    "wall_top",
    "wall_bottom",
    "front_top",
    "front_bottom",
    "front_left",
    "front_right",
)
CAPSULES = ("housing", "upper_arm", "forearm")
CONSTRAINT_NAMES = ("hull", *CAPSULES)


@dataclass(frozen=True, eq=False)
class TaskGeometry:
    """Static data of the task, read from a compiled model.

    Attributes:
        target: r_t, (3,) world position of the target site.
        box_centre, box_inner_half: the box's centre and interior half sizes (3,).
        wall_centre, wall_half: (W, 3) the W = 9 wall boxes (axis aligned).
        shell_centre, shell_half: (3,) the box's convex outer shell.
        hull_half: (3,) the hull box's half sizes.
        capsule_half_length, capsule_radius: (C,) for the C = 3 arm capsules.
        slices: sensor name -> (start, size) in ``sensordata``.
    """

    target: np.ndarray
    box_centre: np.ndarray
    box_inner_half: np.ndarray
    wall_centre: np.ndarray
    wall_half: np.ndarray
    shell_centre: np.ndarray
    shell_half: np.ndarray
    hull_half: np.ndarray
    capsule_half_length: np.ndarray
    capsule_radius: np.ndarray
    slices: dict


def task_geometry(model: mujoco.MjModel) -> TaskGeometry:
    """Read the task geometry from ``model`` (the obstacle must be axis aligned and static)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)

    for n in (*WALLS, "shell"):
        body = model.geom(n).bodyid[0]
        if model.body_parentid[body] != 0 or model.body_jntnum[body] != 0:
            raise ValueError(f"obstacle geom {n!r} must belong to a static body of the world")
        if not np.allclose(data.geom(n).xmat.reshape(3, 3), np.eye(3), atol=1e-9):
            raise ValueError(f"obstacle geom {n!r} must be axis aligned")
    slices = {}
    for i in range(model.nsensor):
        s = model.sensor(i)
        slices[s.name] = (int(s.adr[0]), int(s.dim[0]))
    needed = ["wrist_pos", "hull_pos", "hull_quat"] + [f"{c}_{k}" for c in CAPSULES for k in ("pos", "axis")]
    missing = [n for n in needed if n not in slices]
    if missing:
        raise ValueError(f"model lacks the sensors {missing}; use ebmbd/envs/uvms/uvms.xml")
    box = model.body("box").id
    # The interior's half extent along each axis: the nearest inner face of the walls that are
    # thin along that axis (whichever way the box is turned).
    inner = np.full(3, np.inf)
    for n in WALLS:
        rel, size = data.geom(n).xpos - data.xpos[box], model.geom(n).size
        axis = int(np.argmin(size))
        inner[axis] = min(inner[axis], abs(rel[axis]) - size[axis])
    return TaskGeometry(
        target=data.site("target").xpos.copy(),
        box_centre=data.xpos[box].copy(),
        box_inner_half=inner,
        wall_centre=np.array([data.geom(n).xpos for n in WALLS]),
        wall_half=np.array([model.geom(n).size for n in WALLS]),
        shell_centre=data.geom("shell").xpos.copy(),
        shell_half=model.geom("shell").size.copy(),
        hull_half=model.geom("hull").size.copy(),
        capsule_half_length=np.array([model.geom(n).size[1] for n in CAPSULES]),
        capsule_radius=np.array([model.geom(n).size[0] for n in CAPSULES]),
        slices=slices,
    )


def sensor(sens: jnp.ndarray, geo: TaskGeometry, name: str) -> jnp.ndarray:
    """The reading ``name`` from sensordata (..., ns) -> (..., dim)."""
    start, size = geo.slices[name]
    return sens[..., start : start + size]


def readings(sens: jnp.ndarray, geo: TaskGeometry, xp=jnp):
    """``reading(name)``: the sensor ``name``'s components of every state, each a flat array.

    ``sens`` (..., ns) becomes one flat array per sensordata entry (XLA vectorises elementwise
    code on them well); ``reading(name)`` returns the ``dim`` arrays of that sensor.
    """
    coords = xp.moveaxis(sens, -1, 0).reshape(sens.shape[-1], -1)

    def reading(name: str) -> list:
        start, size = geo.slices[name]
        return [coords[start + i] for i in range(size)]

    return reading


def hull_clearance(reading, geo: TaskGeometry, xp=jnp):
    """The hull's distance to the box's convex outer shell, one flat array over the states;
    ``reading`` is :func:`readings` of the sensordata."""
    return geometry.box_box_distance_soa(
        reading("hull_pos"),
        geometry.quat_to_mat_soa(*reading("hull_quat")),
        geo.hull_half,
        geo.shell_centre,
        geo.shell_half,
        xp,
    )


def clearance(sens: jnp.ndarray, geo: TaskGeometry, xp=jnp) -> jnp.ndarray:
    """Signed distances per state and robot part, (..., T, 4): hull, housing, upper arm, forearm.

    The hull is measured against the box's convex outer shell (a lower bound
    on its distance to the walls, exact unless a hull corner enters the
    window, which is smaller than the hull); the capsules against each wall.

    ``xp`` is the array module the distances are computed with: ``jax.numpy`` (traceable), or
    ``numpy`` for a host computation on NumPy arrays, which gives the same values to float
    rounding (the same operations in the same order, evaluated by NumPy instead of XLA).
    """
    reading = readings(sens, geo, xp)
    hull = hull_clearance(reading, geo, xp)
    caps = [
        geometry.capsule_boxes_distance(
            reading(f"{c}_pos"),
            reading(f"{c}_axis"),
            float(geo.capsule_half_length[i]),
            float(geo.capsule_radius[i]),
            geo.wall_centre,
            geo.wall_half,
            xp,
        )
        for i, c in enumerate(CAPSULES)
    ]
    return xp.stack([hull, *caps], axis=-1).reshape(*sens.shape[:-1], len(CONSTRAINT_NAMES))


def _norm(v: jnp.ndarray) -> jnp.ndarray:
    return jnp.sqrt(jnp.sum(v * v, axis=-1))


def stage_terms(sens: jnp.ndarray, geo: TaskGeometry) -> jnp.ndarray:
    """10‖ξ_w - r_t‖ + ‖Im(q)‖ per state, (..., T)."""
    wrist = sensor(sens, geo, "wrist_pos")
    q = sensor(sens, geo, "hull_quat")
    return 10.0 * _norm(wrist - jnp.asarray(geo.target, sens.dtype)) + _norm(q[..., 1:])


def trajectory_cost(sens: jnp.ndarray, controls: jnp.ndarray, geo: TaskGeometry, weights) -> jnp.ndarray:
    """J = ℓ_T(ξ_H) + Σ_{t<H} ℓ(ξ_t, u_t), ℓ = 10‖ξ_w - r_t‖ + ‖Λu_t‖ + ‖Im(q)‖, ℓ_T = 100 ℓ(ξ, 0).

    Args:
        sens: sensordata of x_0..x_H, (..., H+1, ns).
        controls: u_0..u_{H-1}, (..., H, 11), as applied (clipped to ctrlrange).
        weights: Λ's diagonal, (11,).
    Returns:
        (...,) J.
    """
    return cost_from_terms(stage_terms(sens, geo), controls, weights)


def cost_from_terms(terms: jnp.ndarray, controls: jnp.ndarray, weights) -> jnp.ndarray:
    """J from the :func:`stage_terms` of x_0..x_H, (..., H+1), and the controls (..., H, 11)."""
    effort = _norm(controls * jnp.asarray(weights, controls.dtype))
    return jnp.sum(terms[..., :-1] + effort, axis=-1) + 100.0 * terms[..., -1]


def wrist_inside(sens: jnp.ndarray, geo: TaskGeometry) -> jnp.ndarray:
    """Whether the wrist is inside the box's interior at each state, (..., T) bool."""
    rel = sensor(sens, geo, "wrist_pos") - jnp.asarray(geo.box_centre, sens.dtype)
    return jnp.all(jnp.abs(rel) < jnp.asarray(geo.box_inner_half, sens.dtype), axis=-1)
