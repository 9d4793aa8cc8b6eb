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


# -- reacher around a post -------------------------------------------------------------------
REACHER_TARGET = (-0.167, 0.03)  # m, in the arm plane: 0.17 m from the shoulder at 170 degrees
REACHER_POST = (0.041, 0.155, 0.025)  # x, y, radius (m): 0.16 m from the shoulder at 75 degrees
REACHER_TOLERANCE = 0.02  # success: fingertip centre within 2 cm of the target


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
    spec.worldbody.add_geom(
        name="post",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[r, 0.1, 0],
        pos=[x, y, 0.01],
        rgba=[0.8, 0.2, 0.2, 1],
        contype=0,
        conaffinity=0,
    )
    spec.geom("target").pos = [target[0], target[1], 0.01]
    spec.geom("target").size = [REACHER_TOLERANCE, 0, 0]
    spec.add_sensor(
        name="tip",
        type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
        objtype=mujoco.mjtObj.mjOBJ_GEOM,
        objname="finger",
    )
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
    target = jnp.asarray(REACHER_TARGET, jnp.float32)

    def dist2(s):
        return jnp.sum((s["tip"][:2] - target) ** 2)

    def extras(s, qpos, u):
        d = jnp.linalg.norm(s["tip"][-1, :2] - target)
        return {"final_distance": d, "tip": s["tip"], "success": d < REACHER_TOLERANCE}

    return MujocoProblem(
        reacher_spec(),
        horizon=horizon,
        frame_skip=frame_skip,
        stage_cost=lambda s, u: 0.1 * dist2(s) + 0.001 * jnp.sum(u**2),
        terminal_cost=lambda s: 50.0 * dist2(s),
        backend=backend,
        extras=extras,
        name="reacher_post",
        **{**REACHER_OPTIONS, **options},
    )


__all__ = ["reacher_post", "reacher_spec", "suite_xml", "EXTRA_HINT", "REACHER_OPTIONS"]
