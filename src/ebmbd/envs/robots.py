"""Example tasks on MJCF models nobody here wrote: dm_control's suite, with an obstacle added by ``MjSpec``.

Needs the optional extra ``pip install "ebmbd[robots]"`` (dm_control, whose suite
ships the MJCF files). Each function returns an :class:`ebmbd.MujocoProblem`
whose ``extras`` report ``success`` (target reached and g >= 0),
``final_distance`` and ``tip`` (H+1, 3).

* :func:`reacher_post`: dm_control's two-link planar ``reacher.xml``. A vertical
  capsule post stands between the arm at rest (along +x) and a target on the
  far side of it; the whole arm (both links and the fingertip) must keep clear
  of the post, so the arm has to swing the long way round or fold past it. The
  model has contacts disabled: the post is a constraint, not a physical
  obstacle, and a plan that ignores it passes straight through.
* :func:`finger_post`: dm_control's planar two-link ``finger.xml``. The finger
  hangs down at rest; the target lies to its right and up, almost at full reach,
  and a post across the plane of motion stands on the fingertip's arc to it, low
  enough that the fingertip cannot pass under it. The finger (both links and the
  fingertip) must keep clear of the post, so it has to bend and lift the fingertip
  over the post, then stretch again. The post has contacts disabled (a keep-out
  zone); the spinner keeps its contacts.

Each problem's ``info["pairs"]`` lists the geom pairs of its clearance entry, for
an independent recheck with :func:`ebmbd.envs.mujoco_problem.geom_distances`.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax.numpy as jnp
import mujoco

from ebmbd.envs.mujoco_problem import MujocoProblem

EXTRA_HINT = 'these examples need dm_control\'s MJCF models: pip install "ebmbd[robots]"'


def suite_xml(name: str) -> Path:
    """Path of ``dm_control/suite/<name>.xml``, without importing dm_control (ImportError if absent)."""
    spec = importlib.util.find_spec("dm_control")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError(EXTRA_HINT)
    path = Path(list(spec.submodule_search_locations)[0]) / "suite" / f"{name}.xml"
    if not path.is_file():
        raise ImportError(f"dm_control has no suite model {name!r} at {path}; {EXTRA_HINT}")
    return path


# -- shared by the tasks -----------------------------------------------------------------------
def _add_post(spec: mujoco.MjSpec, pos, radius: float, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    """A red ``post`` capsule (half length 0.1 m) in the world, outside MuJoCo's contacts."""
    spec.worldbody.add_geom(
        name="post",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[radius, 0.1, 0],
        pos=list(pos),
        quat=list(quat),
        rgba=[0.8, 0.2, 0.2, 1],
        contype=0,
        conaffinity=0,
    )


def _add_position_sensor(spec: mujoco.MjSpec, name: str, geom: str) -> None:
    """A ``framepos`` sensor ``name`` on the centre of ``geom``."""
    spec.add_sensor(
        name=name, type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=geom
    )


def _reach_problem(
    spec,
    *,
    sensor,
    plane,
    target,
    tolerance,
    stage_weight,
    horizon,
    terminal_weight=50.0,
    frame_skip,
    backend,
    name,
    pairs,
    options,
) -> MujocoProblem:
    """J = Σ_t (w‖p_t - r‖² + 0.001‖u_t‖²) + 50‖p_H - r‖², p = ``sensor`` on the ``plane`` axes;
    success: ‖p_H - r‖ < ``tolerance`` (and g >= 0, which ``MujocoProblem`` adds)."""
    r = jnp.asarray(target, jnp.float32)
    axes = jnp.array(plane)

    def dist2(s):
        return jnp.sum((s[sensor][axes] - r) ** 2)

    def extras(s, qpos, u):
        d = jnp.linalg.norm(s[sensor][-1, axes] - r)
        return {"final_distance": d, "tip": s[sensor], "success": d < tolerance}

    return MujocoProblem(
        spec,
        horizon=horizon,
        frame_skip=frame_skip,
        stage_cost=lambda s, u: stage_weight * dist2(s) + 0.001 * jnp.sum(u**2),
        terminal_cost=lambda s: terminal_weight * dist2(s),
        backend=backend,
        extras=extras,
        name=name,
        info={"pairs": pairs},
        **options,
    )


# -- reacher around a post -------------------------------------------------------------------
REACHER_TARGET = (-0.167, 0.03)  # m, in the arm plane: 0.17 m from the shoulder at 170 degrees
REACHER_POST = (0.041, 0.155, 0.025)  # x, y, radius (m): 0.16 m from the shoulder at 75 degrees
REACHER_TOLERANCE = 0.02  # success: fingertip centre within 2 cm of the target
REACHER_PAIRS = [("arm", "post"), ("hand", "post"), ("finger", "post")]


# One entry: the post against the arm's three geoms. Distances in cm (constraint_scale), and
# measured up to 3 cm (cutoff): the barrier acts only in a 3 cm band around the post.
REACHER_OPTIONS = {
    "clearance": [(["arm", "hand", "finger"], "post")],
    "constraint_scale": 100.0,
    "cutoff": 0.03,
}


def reacher_spec(post=REACHER_POST, target=REACHER_TARGET) -> mujoco.MjSpec:
    """dm_control's reacher with a ``post`` capsule and the ``target`` geom moved; a ``tip`` sensor added."""
    spec = mujoco.MjSpec.from_file(str(suite_xml("reacher")))
    x, y, r = post
    _add_post(spec, [x, y, 0.01], r)
    spec.geom("target").pos = [target[0], target[1], 0.01]
    spec.geom("target").size = [REACHER_TOLERANCE, 0, 0]
    _add_position_sensor(spec, "tip", "finger")
    return spec


def reacher_post(horizon: int = 50, frame_skip: int = 2, backend: str = "mujoco", **options) -> MujocoProblem:
    """Reach ``REACHER_TARGET`` with the fingertip without touching the post.

    J = Σ_t (0.1‖p_t - r‖² + 0.001‖u_t‖²) + 50‖p_H - r‖², p the fingertip, in m and
    (normalised) ctrl; x_0 the arm at rest along +x; each control is held for
    ``frame_skip`` physics steps of 0.02 s (H = 50: 2 s). Constraint
    (``REACHER_OPTIONS``): one entry, the distance between the post and the arm's
    three geoms (``arm``, ``hand``, ``finger``) in cm. Success: ‖p_H - r‖ <
    ``REACHER_TOLERANCE`` and g >= 0. ``options`` go to :class:`MujocoProblem` and
    override ``REACHER_OPTIONS`` (``clearance=[]`` drops the post from the constraints).
    The terminal term dominates, so the long way round (free, about 190 degrees)
    costs less than stopping at the post on the short way.
    """
    return _reach_problem(
        reacher_spec(),
        sensor="tip",
        plane=(0, 1),
        target=REACHER_TARGET,
        tolerance=REACHER_TOLERANCE,
        stage_weight=0.1,
        horizon=horizon,
        frame_skip=frame_skip,
        backend=backend,
        name="reacher_post",
        pairs=REACHER_PAIRS,
        options={**REACHER_OPTIONS, **options},
    )


# -- finger around a post -------------------------------------------------------------------
FINGER_TARGET = (0.0, 0.15)  # m, (x, z) in the finger's plane: 0.32 m from the pivot at (-0.2, 0.4)
FINGER_POST = (-0.091, 0.093, 0.025)  # x, z, radius (m): on the stretched fingertip's arc to the target
FINGER_TOLERANCE = 0.02  # success: fingertip centre within 2 cm of the target
FINGER_PAIRS = [("proximal", "post"), ("distal", "post"), ("fingertip", "post")]

# One entry: the post against the finger's three geoms, in cm, measured up to 3 cm.
FINGER_OPTIONS = {
    "clearance": [(["proximal", "distal", "fingertip"], "post")],
    "constraint_scale": 100.0,
    "cutoff": 0.03,
}


def finger_spec(post=FINGER_POST, target=FINGER_TARGET) -> mujoco.MjSpec:
    """dm_control's finger with a ``post`` capsule across its plane and a ``fingertip`` sensor.

    The post lies along y (across the finger's x-z plane of motion) at ``post`` = (x, z,
    radius); the ``target`` site is moved to ``target`` = (x, z).
    """
    spec = mujoco.MjSpec.from_file(str(suite_xml("finger")))
    x, z, r = post
    _add_post(spec, [x, 0.0, z], r, quat=[0.5**0.5, 0.5**0.5, 0.0, 0.0])  # the capsule's axis from z to y
    spec.site("target").pos = [target[0], 0.0, target[1]]
    spec.site("target").size = [FINGER_TOLERANCE, 0, 0]
    _add_position_sensor(spec, "fingertip", "fingertip")
    return spec


def finger_post(
    horizon: int = 40,
    frame_skip: int = 2,
    backend: str = "mujoco",
    terminal_weight: float = 50.0,
    **options,
) -> MujocoProblem:
    """Put the fingertip on ``FINGER_TARGET`` without touching the post on the way.

    J = Σ_t (0.3‖p_t - r‖² + 0.001‖u_t‖²) + w‖p_H - r‖² (w = ``terminal_weight``), p the centre of the
    ``fingertip`` geom in the (x, z) plane, in m and (normalised) ctrl; x_0 the model's
    rest pose (the finger hanging down, the spinner at 0); each control is held for
    ``frame_skip`` physics steps of 0.01 s (H = 40: 0.8 s; the finger swings 90 degrees
    in 0.2 s at full torque). Constraint (``FINGER_OPTIONS``): one entry, the distance
    between the post and the finger's three geoms (``proximal``, ``distal``,
    ``fingertip``) in cm. Success: ‖p_H - r‖ < ``FINGER_TOLERANCE`` and g >= 0.
    ``options`` go to :class:`MujocoProblem` and override ``FINGER_OPTIONS``
    (``clearance=[]`` drops the post from the constraints).
    """
    return _reach_problem(
        finger_spec(),
        sensor="fingertip",
        plane=(0, 2),
        target=FINGER_TARGET,
        tolerance=FINGER_TOLERANCE,
        stage_weight=0.3,
        terminal_weight=terminal_weight,
        horizon=horizon,
        frame_skip=frame_skip,
        backend=backend,
        name="finger_post",
        pairs=FINGER_PAIRS,
        options={**FINGER_OPTIONS, **options},
    )


__all__ = [
    "reacher_post",
    "reacher_spec",
    "finger_post",
    "finger_spec",
    "suite_xml",
    "EXTRA_HINT",
    "REACHER_OPTIONS",
    "REACHER_PAIRS",
    "FINGER_OPTIONS",
    "FINGER_PAIRS",
]
