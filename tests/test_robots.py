"""Example tasks on dm_control's MJCF (``ebmbd.envs.robots``): truly constrained, rechecked by MuJoCo."""

from __future__ import annotations

import importlib.util

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import ebmbd
from ebmbd.envs.mujoco_problem import geom_distances

if importlib.util.find_spec("dm_control") is None:
    pytest.skip('dm_control is not installed: pip install "ebmbd[robots]"', allow_module_level=True)

from ebmbd.envs import robots  # noqa: E402

PAIRS = robots.REACHER_PAIRS


@pytest.fixture(scope="module")
def reacher():
    return robots.reacher_post()


def _ik(target):
    """Shoulder and wrist angles that put the reacher's fingertip (0.12 + 0.12 m links) at ``target``."""
    x, y = target
    a = b = 0.12
    c = (x * x + y * y - a * a - b * b) / (2 * a * b)
    wrist = np.arccos(np.clip(c, -1, 1))
    shoulder = np.arctan2(y, x) - np.arctan2(b * np.sin(wrist), a + b * np.cos(wrist))
    return shoulder, wrist


def test_the_post_blocks_the_short_way(reacher):
    """Turning the shoulder the short way (counter-clockwise) to the target's pose goes through the post."""
    m = reacher.model
    shoulder, wrist = _ik(robots.REACHER_TARGET)
    d = mujoco.MjData(m)
    d.qpos[:] = [shoulder, wrist]
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(d.geom("finger").xpos[:2], robots.REACHER_TARGET, atol=1e-6)
    assert 0 < shoulder < np.pi  # the target pose is reached counter-clockwise from x_0 = 0
    for w in (0.0, wrist):  # arm stretched, or already in the target's elbow pose
        path = np.stack([np.linspace(0.0, shoulder, 60), np.full(60, w)], axis=1)
        assert geom_distances(m, path, PAIRS).min() < 0
    path = np.stack([np.linspace(0.0, shoulder - 2 * np.pi, 60), np.linspace(0.0, wrist, 60)], axis=1)
    assert geom_distances(m, path, PAIRS).min() > 0  # the long way round is free


def test_reacher_problem_layout(reacher):
    assert reacher.decision_shape == (50, 2)
    assert reacher.num_constraints == 1 and reacher.frame_skip == 2
    assert "tip" in reacher.sensor_names


def test_reacher_solve_is_rechecked_by_mj_geomDistance(reacher):
    res = ebmbd.solve(reacher, ebmbd.EBMBD(num_samples=64, num_steps=20), seed=0)
    lo, hi = reacher.model.actuator_ctrlrange.T
    assert res.actions.shape == (50, 2) and np.all(res.actions >= lo) and np.all(res.actions <= hi)
    assert res.states.shape == (51, reacher.model.nq)
    d = geom_distances(reacher.model, res.states, PAIRS).min()
    assert bool(res.feasible) == (d >= 0)
    # the solver's margin (in cm, capped at the 3 cm cutoff) is MuJoCo's distance on the control steps
    # or smaller (it also covers the physics steps in between)
    assert float(res.margin) <= 100 * min(d, 0.03) + 1e-3
    reached = float(np.linalg.norm(res.extras["tip"][-1, :2] - np.asarray(robots.REACHER_TARGET)))
    assert bool(res.success) == (reached < robots.REACHER_TOLERANCE and d >= 0)


def test_missing_extra_message():
    with pytest.raises(ImportError, match="no suite model"):
        robots.suite_xml("no_such_model")
    assert jnp.asarray(robots.REACHER_TARGET).shape == (2,)


def test_the_readme_robot_example_runs(capsys):
    """examples/your_own_robot.py (the README's "Your own robot" block) runs as written."""
    import runpy
    from pathlib import Path

    ns = runpy.run_path(str(Path(__file__).resolve().parents[1] / "examples" / "your_own_robot.py"))
    res = ns["res"]
    assert capsys.readouterr().out.strip().endswith("(51, 2) (50, 2)")
    assert bool(res.feasible) == bool(float(res.margin) >= 0 and np.isfinite(float(res.cost)))


# -- finger around the post ------------------------------------------------------------------


@pytest.fixture(scope="module")
def finger():
    return robots.finger_post(horizon=20)


def _tip(model, qpos):
    d = mujoco.MjData(model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(model, d)
    return d.geom("fingertip").xpos[[0, 2]].copy()


def test_the_post_blocks_the_direct_swing(finger):
    """The straight joint-space path from rest to a pose on the target passes through the post."""
    m = finger.model
    q0 = m.qpos0.copy()
    goal = q0.copy()
    goal[:2] = [-1.0595, 0.366]  # one of the finger's two poses with the fingertip on the target
    np.testing.assert_allclose(_tip(m, goal), robots.FINGER_TARGET, atol=1e-3)
    assert geom_distances(m, np.stack([q0, goal]), robots.FINGER_PAIRS).min() > 0.04  # both ends clear
    path = np.linspace(q0, goal, 60)
    assert geom_distances(m, path, robots.FINGER_PAIRS).min() < -0.04
    stretched = np.tile(q0, (60, 1))  # the stretched finger swinging up to the target's angle
    stretched[:, 0] = np.linspace(q0[0], -0.9, 60)
    assert geom_distances(m, stretched, robots.FINGER_PAIRS).min() < -0.04


def test_finger_problem_layout(finger):
    assert finger.decision_shape == (20, 2)
    assert finger.num_constraints == 1 and finger.frame_skip == 2
    assert "fingertip" in finger.sensor_names
    assert robots.finger_post(clearance=[]).num_constraints == 0


def test_finger_solve_is_rechecked_by_mj_geomDistance(finger):
    res = ebmbd.solve(finger, ebmbd.EBMBD(num_samples=32, num_steps=10), seed=0)
    lo, hi = finger.model.actuator_ctrlrange.T
    assert res.actions.shape == (20, 2) and np.all(res.actions >= lo) and np.all(res.actions <= hi)
    assert res.states.shape == (21, finger.model.nq)
    d = geom_distances(finger.model, res.states, robots.FINGER_PAIRS).min()
    assert bool(res.feasible) == (d >= 0)
    assert float(res.margin) <= 100 * min(d, 0.03) + 1e-3
    reached = float(np.linalg.norm(_tip(finger.model, res.states[-1]) - np.asarray(robots.FINGER_TARGET)))
    assert bool(res.success) == (reached < robots.FINGER_TOLERANCE and d >= 0)
