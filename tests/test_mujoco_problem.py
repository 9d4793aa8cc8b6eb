"""ebmbd.MujocoProblem: the contract, MuJoCo-computed clearance, bad input, and UVMS as a configuration."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import ebmbd
from ebmbd.envs import uvms
from ebmbd.envs.mujoco_problem import add_convex_twin, geom_distances

# A small model of our own: a planar two-link arm with a post, a site and a sensor.
ARM_XML = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.02"><flag contact="disable" gravity="disable"/></option>
  <worldbody>
    <geom name="post" type="capsule" size="0.03 0.1" pos="0.2 0.1 0"/>
    <geom name="floor" type="plane" size="1 1 0.1" pos="0 0 -0.2"/>
    <body name="shelf" pos="0 0 -0.3"><geom name="floor2" type="plane" size="1 1 0.1"/></body>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 0 1" damping="0.05"/>
      <geom name="upper" type="capsule" fromto="0 0 0 0.15 0 0" size="0.01"/>
      <geom name="upper_knob" type="sphere" pos="0.15 0 0" size="0.012"/>
      <body name="lower" pos="0.15 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" range="-2 2" damping="0.05"/>
        <geom name="lower" type="capsule" fromto="0 0 0 0.12 0 0" size="0.01"/>
        <site name="tip" pos="0.12 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m0" joint="shoulder" gear="0.1" ctrlrange="-1 1"/>
    <motor name="m1" joint="elbow" gear="0.1" ctrlrange="-0.5 1.5"/>
  </actuator>
  <sensor><framepos name="tip" objtype="site" objname="tip"/><jointpos name="elbow_q" joint="elbow"/></sensor>
</mujoco>
"""

TARGET = jnp.array([0.0, 0.2])


def _spec():
    return mujoco.MjSpec.from_string(ARM_XML)


def _stage(s, u):
    return jnp.sum((s["tip"][:2] - TARGET) ** 2) + 0.01 * jnp.sum(u**2)


def _terminal(s):
    return 10.0 * jnp.sum((s["tip"][:2] - TARGET) ** 2)


def _problem(**kw):
    args = dict(horizon=12, stage_cost=_stage, terminal_cost=_terminal, clearance=[("body:lower", "post")])
    args.update(kw)
    return ebmbd.MujocoProblem(_spec(), **args)


@pytest.fixture(scope="module")
def arm():
    return _problem(clearance=[("body:lower", "post"), ("upper", "post")], joint_limits=True)


def _y(n, h=12, nu=2, seed=0, scale=1.5):
    return jnp.asarray(scale * np.random.default_rng(seed).normal(size=(n, h, nu)), jnp.float32)


def test_exported_and_shapes(arm):
    assert ebmbd.MujocoProblem is type(arm)
    assert arm.decision_shape == (12, 2)
    assert arm.num_constraints == 3  # two clearance entries and the elbow's limit (shoulder unlimited)
    assert arm.sensor_names == ["tip", "elbow_q"]
    ev = arm.evaluate(_y(5))
    assert ev.cost.shape == (5,) and ev.constraints.shape == (5, 3)
    out = arm.outputs(_y(1)[0])
    assert out["states"].shape == (13, arm.model.nq) and out["actions"].shape == (12, 2)
    assert out["constraints"].shape == (13, 3)


def test_actions_inside_ctrlrange_and_default_map(arm):
    y = _y(4, scale=5.0)
    u = np.asarray(arm.actions(y))
    lo, hi = arm.model.actuator_ctrlrange.T
    assert np.all(u >= lo - 1e-6) and np.all(u <= hi + 1e-6)
    # unit decision -> ends of the range, zero -> its middle
    ones = np.asarray(arm.actions(jnp.ones((12, 2))))
    np.testing.assert_allclose(ones[0], hi, atol=1e-6)
    np.testing.assert_allclose(np.asarray(arm.actions(jnp.zeros((12, 2))))[0], (lo + hi) / 2, atol=1e-6)
    tanh = _problem(ctrl_map="tanh")
    np.testing.assert_allclose(
        np.asarray(tanh.actions(jnp.ones((12, 2))))[0], np.array([0.0, 0.5]) + np.tanh(1.0)
    )
    custom = _problem(ctrl_map=lambda y: 10.0 * y)  # clipped to the range whatever the map returns
    assert np.all(np.asarray(custom.actions(jnp.ones((12, 2)))) == hi)


def test_clearance_is_mujocos_distance_on_the_returned_states(arm):
    """g per state equals mj_geomDistance on the returned qpos; a body entry is the min over its geoms."""
    out = arm.outputs(_y(1, seed=3, scale=3.0)[0])
    qpos = np.asarray(out["states"])
    d = geom_distances(arm.model, qpos, [("lower", "post"), ("upper", "post"), ("upper_knob", "post")], 10.0)
    g = np.asarray(out["constraints"])
    np.testing.assert_allclose(g[:, 0], d[:, 0], atol=1e-5)
    np.testing.assert_allclose(g[:, 1], d[:, 1], atol=1e-5)  # geom "upper" only, not its body's knob
    q = qpos[:, 1]
    np.testing.assert_allclose(g[:, 2], np.minimum(q + 2.0, 2.0 - q), atol=1e-5)


def test_evaluate_matches_outputs_and_cost(arm):
    y = _y(3, seed=5)
    ev = arm.evaluate(y)
    for i in range(3):
        out = arm.outputs(y[i])
        np.testing.assert_allclose(
            ev.constraints[i], np.min(np.asarray(out["constraints"]), axis=0), atol=1e-6
        )
        m, d = arm.model, mujoco.MjData(arm.model)
        tips = []
        for qp in np.asarray(out["states"]):
            d.qpos[:] = qp
            mujoco.mj_kinematics(m, d)
            tips.append(d.site("tip").xpos[:2].copy())
        tips = np.array(tips)
        u = np.asarray(out["actions"])
        j = np.sum((tips[:-1] - np.asarray(TARGET)) ** 2) + 0.01 * np.sum(u**2)
        j += 10 * np.sum((tips[-1] - np.asarray(TARGET)) ** 2)
        np.testing.assert_allclose(float(ev.cost[i]), j, rtol=1e-4)


def test_frame_skip_qvel0_and_velocity_limits():
    p = _problem(frame_skip=3, qvel0=np.array([1.0, 0.0]), velocity_limits={"shoulder": 0.5})
    assert p.num_constraints == 2
    out = p.outputs(jnp.zeros((12, 2)))
    q = np.asarray(out["states"])
    # the shoulder starts spinning at 1 rad/s: x_1 is 3 physics steps later
    m, d = p.model, mujoco.MjData(p.model)
    d.qvel[:] = [1.0, 0.0]
    d.ctrl[:] = np.asarray(p.actions(jnp.zeros(2)))
    for _ in range(3):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(q[1], d.qpos, atol=1e-6)
    assert float(p.evaluate(jnp.zeros((1, 12, 2))).constraints[0, 1]) == pytest.approx(-0.5, abs=1e-3)


def test_keyframe_is_the_default_start():
    spec = _spec()
    spec.add_key(name="k", qpos=[0.3, -0.2])
    p = ebmbd.MujocoProblem(spec, horizon=4, stage_cost=_stage, terminal_cost=_terminal)
    np.testing.assert_allclose(np.asarray(p.outputs(jnp.zeros((4, 2)))["states"])[0], [0.3, -0.2])


def test_solve_returns_a_collision_free_plan():
    p = _problem(horizon=15, constraint_scale=100.0, cutoff=0.05)
    res = ebmbd.solve(p, ebmbd.EBMBD(num_samples=64, num_steps=20), seed=0)
    assert res.states.shape == (16, 2) and res.actions.shape == (15, 2)
    d = geom_distances(p.model, res.states, [("lower", "post")], 1.0)
    assert bool(res.feasible) == bool(np.all(d >= 0))


@pytest.mark.parametrize(
    "kwargs,exc,match",
    [
        ({"clearance": [("nope", "post")]}, ValueError, "'nope' is neither a geom nor a body"),
        ({"clearance": [("geom:nope", "post")]}, ValueError, "unknown geom 'nope'"),
        ({"clearance": [("upper", "upper_knob")]}, ValueError, "lies on one body"),
        ({"clearance": [("body:upper", "upper_knob")]}, ValueError, "lies on one body"),
        ({"clearance": [("floor", "floor2")]}, ValueError, "plane against a plane"),
        ({"clearance": [("upper",)]}, ValueError, r"\(name, name\) pairs"),
        ({"qpos0": np.zeros(3)}, ValueError, r"qpos0 must have shape \(2,\)"),
        ({"qvel0": np.zeros(5)}, ValueError, r"qvel0 must have shape \(2,\)"),
        ({"stage_cost": lambda s, u: s["nope"]}, ValueError, "unknown sensor 'nope'.*tip"),
        ({"terminal_cost": lambda s: s["tip"]}, ValueError, r"terminal_cost must return a scalar.*\(3,\)"),
        ({"stage_cost": lambda s, u: u}, ValueError, r"stage_cost must return a scalar.*\(2,\)"),
        ({"horizon": 0}, ValueError, "horizon must be a positive integer"),
        ({"frame_skip": 0}, ValueError, "frame_skip must be a positive integer"),
        ({"backend": "bullet"}, ValueError, "unknown backend"),
        ({"backend": "mjx"}, ValueError, "mjx has no distance sensor"),
        ({"cutoff": -1.0}, ValueError, "cutoff must be a positive"),
        ({"ctrl_map": "sigmoid"}, ValueError, "ctrl_map must be"),
        ({"velocity_limits": {"nope": 1.0}}, ValueError, "unknown joint 'nope'"),
        ({"velocity_limits": -1.0}, ValueError, "must be a positive number"),
        ({"constraint_scale": 0.0}, ValueError, "constraint_scale must be a positive"),
    ],
)
def test_bad_input_is_a_clear_error(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        _problem(**kwargs)


def test_bad_model_input():
    with pytest.raises(ValueError, match="no actuators"):
        ebmbd.MujocoProblem(
            mujoco.MjSpec.from_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>"),
            horizon=3,
            stage_cost=_stage,
            terminal_cost=_terminal,
        )
    with pytest.raises(FileNotFoundError, match="no MJCF file"):
        ebmbd.MujocoProblem("/nonexistent/robot.xml", horizon=3, stage_cost=_stage, terminal_cost=_terminal)
    with pytest.raises(ValueError, match="pass the MJCF path or a mujoco.MjSpec"):
        ebmbd.MujocoProblem(
            _spec().compile(),
            horizon=3,
            stage_cost=_stage,
            terminal_cost=_terminal,
            clearance=[("lower", "post")],
        )
    # a compiled model without added sensors is fine
    p = ebmbd.MujocoProblem(_spec().compile(), horizon=3, stage_cost=_stage, terminal_cost=_terminal)
    assert p.num_constraints == 0
    spec = mujoco.MjSpec.from_string(
        "<mujoco><asset><hfield name='h' nrow='2' ncol='2' size='1 1 .1 .1'/></asset><worldbody>"
        "<geom name='hf' type='hfield' hfield='h'/><body name='b'><joint name='j' type='slide'/>"
        "<geom name='s' size='.1'/></body></worldbody><actuator><motor joint='j'/></actuator></mujoco>"
    )
    with pytest.raises(ValueError, match="height field geom"):
        ebmbd.MujocoProblem(
            spec, horizon=3, stage_cost=lambda s, u: 0.0, terminal_cost=lambda s: 0.0, clearance=[("s", "hf")]
        )


# -- UVMS through the generic path ------------------------------------------------------------


@pytest.fixture(scope="module")
def uvms_three():
    h = 34
    return (
        uvms.problem(horizon=h),
        uvms.problem(horizon=h, clearance="mujoco"),
        uvms.generic_problem(horizon=h, clearance="analytic"),
    )


def test_uvms_generic_clearances_agree_on_random_rollouts(uvms_three):
    """MuJoCo's distances and the analytic g: equal outside contact, same feasibility per rollout."""
    hand, mj, analytic = uvms_three
    y = jnp.asarray(np.random.default_rng(0).normal(size=(48, 34, 11)), jnp.float32)
    u = hand.actions(y)
    sens = hand.backend.sensordata(u)
    from ebmbd.envs.uvms import task

    g_hand = np.asarray(task.clearance(sens, hand.geometry))  # (48, 35, 4) per state
    sens_mj = mj.backend.sensordata(mj.actions(y))
    g_mj = np.asarray(mj.constraints_of(sens_mj))
    assert g_mj.shape == g_hand.shape
    out = (g_hand > 1e-4) & (g_mj > 1e-4)
    assert out.mean() > 0.5
    np.testing.assert_allclose(g_mj[out], g_hand[out], atol=2e-5)
    np.testing.assert_array_equal(g_mj.min(axis=(1, 2)) >= 0, g_hand.min(axis=(1, 2)) >= 0)
    assert 0 < np.mean(g_hand.min(axis=(1, 2)) >= 0) < 1  # both kinds of rollout are present
    # Inside contact the capsules' values (measured on the walls' mesh twins) are the analytic
    # penetration depths too; the hull's may only be deeper (the analytic one is a bound).
    inside = g_hand < -1e-4
    assert inside[..., 1:].sum() > 10
    np.testing.assert_allclose(g_mj[..., 1:][inside[..., 1:]], g_hand[..., 1:][inside[..., 1:]], atol=1e-4)
    assert np.all(g_mj[..., 0][inside[..., 0]] <= g_hand[..., 0][inside[..., 0]] + 1e-4)


def test_convex_twin_measures_a_capsule_inside_a_thin_box():
    """The mesh twin gives the exact depth of a capsule across a thin box, where MuJoCo's
    capsule-box function can read it as clear."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="wall", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.22, 0.17])
    assert add_convex_twin(spec, "wall") == "wall_convex"
    body = spec.worldbody.add_body(name="c", mocap=True)
    body.add_geom(name="cap", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.02, 0.09, 0])
    m = spec.compile()
    d = mujoco.MjData(m)
    cap, box, twin = (m.geom(n).id for n in ("cap", "wall", "wall_convex"))
    from ebmbd.envs.uvms import geometry

    rng = np.random.default_rng(0)
    wrong_box = 0
    for _ in range(300):
        p = rng.uniform([-0.008, -0.2, -0.15], [0.008, 0.2, 0.15])  # the centre inside the wall
        q = rng.normal(size=4)
        d.mocap_pos[0], d.mocap_quat[0] = p, q / np.linalg.norm(q)
        mujoco.mj_kinematics(m, d)
        ax = d.geom_xmat[cap].reshape(3, 3)[:, 2]
        seg = geometry.segment_box_distance(
            jnp.array(p - 0.09 * ax), jnp.array(p + 0.09 * ax), jnp.array([0.01, 0.22, 0.17])
        )
        exact = float(seg) - 0.02
        assert mujoco.mj_geomDistance(m, d, cap, twin, 1.0, None) == pytest.approx(exact, abs=1e-5)
        wrong_box += mujoco.mj_geomDistance(m, d, cap, box, 1.0, None) >= 0
    assert wrong_box > 0  # the case the twin is for
    with pytest.raises(ValueError, match="not a box"):
        add_convex_twin(spec, "cap")
    with pytest.raises(ValueError, match="no geom named"):
        add_convex_twin(spec, "nope")


@pytest.mark.slow
def test_uvms_generic_evaluate_equals_the_hand_written(uvms_three):
    """J agrees on all three paths; the generic analytic g equals the hand-written g."""
    y = jnp.asarray(np.random.default_rng(1).normal(size=(16, 34, 11)), jnp.float32)
    ev = [jax.jit(p.evaluate)(y) for p in uvms_three]
    for e in ev[1:]:
        np.testing.assert_allclose(e.cost, ev[0].cost, rtol=1e-5)
    np.testing.assert_allclose(ev[2].constraints, ev[0].constraints, atol=1e-5)


def test_uvms_generic_outputs(uvms_three):
    hand, mj, _ = uvms_three
    y = jnp.zeros((34, 11))
    a, b = hand.outputs(y), mj.outputs(y)
    for k in ("actions", "states", "wrist", "clearance", "final_distance"):
        np.testing.assert_allclose(np.asarray(b[k]), np.asarray(a[k]), atol=1e-5)
    assert bool(a["success"]) == bool(b["success"])
    with pytest.raises(ValueError, match="clearance must be 'analytic' or 'mujoco'"):
        uvms.problem(clearance="sdf")


@pytest.mark.slow
def test_mjx_backend_takes_qvel0():
    p = ebmbd.MujocoProblem(
        _spec(),
        horizon=3,
        stage_cost=_stage,
        terminal_cost=_terminal,
        backend="mjx",
        qvel0=np.array([1.0, 0.0]),
    )
    q = np.asarray(p.outputs(jnp.zeros((3, 2)))["states"])
    assert q[1, 0] > 0.0
