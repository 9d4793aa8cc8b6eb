"""Time-varying LQR tracking (ebmbd.tracking): closed forms on a linear model, and the UVMS law."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg

from ebmbd import tracking
from ebmbd.envs import uvms
from ebmbd.envs.uvms import closed_loop

SLIDER = """
<mujoco>
  <option timestep="0.05" integrator="Euler" gravity="0 0 0"/>
  <worldbody>
    <body><joint name="x" type="slide" axis="1 0 0"/><geom type="sphere" size="0.1" mass="2"/></body>
  </worldbody>
  <actuator><motor joint="x" ctrlrange="-10 10"/></actuator>
</mujoco>
"""


def _slider():
    model = mujoco.MjModel.from_xml_string(SLIDER)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    state = np.zeros(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return model, state


def test_gains_match_the_closed_form_riccati_solution_of_a_double_integrator():
    """A 2 kg slider under semi-implicit Euler: v' = v + h u / m, x' = x + h v'. The hold gain is the
    discrete algebraic Riccati equation's, and along a plan of constant dynamics the gains converge to it."""
    model, state = _slider()
    h, mass = 0.05, 2.0
    a = np.array([[1.0, h], [0.0, 1.0]])
    b = np.array([[h * h / mass], [h / mass]])
    q, r = np.array([100.0, 1.0]), np.array([0.01])
    law = tracking.tvlqr(model, state, np.zeros((60, 1)), q, r)
    p = scipy.linalg.solve_discrete_are(a, b, np.diag(q), np.diag(r))
    gain = np.linalg.solve(np.diag(r) + b.T @ p @ b, b.T @ p @ a)
    np.testing.assert_allclose(law.hold_gain, gain, rtol=1e-4)
    np.testing.assert_allclose(law.gains[0], gain, rtol=1e-4)  # far from the end: stationary
    np.testing.assert_allclose(law.qpos[:, 0], 0.0)  # the nominal of zero actions from rest


def test_on_the_nominal_the_law_applies_the_plan_and_off_it_pulls_back():
    model, state = _slider()
    actions = np.full((20, 1), 1.5)
    law = tracking.tvlqr(model, state, actions, np.array([100.0, 1.0]), np.array([0.01]))
    for k in (0, 7, 19):
        np.testing.assert_allclose(law.action(k, (law.qpos[k], law.qvel[k])), actions[k])
    ahead = law.action(7, (law.qpos[7] + 0.1, law.qvel[7]))
    assert ahead[0] < actions[7, 0]  # ahead of the plan: brake
    np.testing.assert_allclose(law.action(25, (law.qpos[-1], np.zeros(1))), 0.0)  # the hold at rest
    assert np.all(np.abs(law.action(3, (law.qpos[3] + 100.0, law.qvel[3]))) <= 10.0)  # ctrlrange


def test_tracking_keeps_a_disturbed_slider_on_its_plan():
    """The plant is the model with a constant push it does not know: blind, the slider leaves the
    plan; through the law it stays within a fraction of that."""
    model, state = _slider()
    actions = np.concatenate([np.full((20, 1), 2.0), np.full((20, 1), -2.0)])
    law = tracking.tvlqr(model, state, actions, np.array([1000.0, 1.0]), np.array([1e-3]))

    def run(track: bool) -> float:
        data = mujoco.MjData(model)
        data.qfrc_applied[0] = 1.0  # the unknown push
        worst = 0.0
        for k in range(40):
            data.ctrl[:] = law.action(k, (data.qpos.copy(), data.qvel.copy())) if track else actions[k]
            mujoco.mj_step(model, data)
            worst = max(worst, abs(float(data.qpos[0] - law.qpos[k + 1, 0])))
        return worst

    blind, tracked = run(False), run(True)
    assert blind > 0.5
    assert tracked < 0.1 * blind


def test_bad_input_is_refused():
    model, state = _slider()
    with pytest.raises(ValueError, match="actions must have shape"):
        tracking.tvlqr(model, state, np.zeros((5, 2)), np.ones(2), np.ones(1))
    with pytest.raises(ValueError, match="q_diag must have 2 entries"):
        tracking.tvlqr(model, state, np.zeros((5, 1)), np.ones(3), np.ones(1))


def test_uvms_law_starts_on_the_measured_state_in_the_planned_current():
    task = closed_loop.Task(horizon=6, nthread=1)
    plant = closed_loop.Plant(current=0.0, gust=0.0, gain_error=0.0, qpos_noise=0.0, qvel_noise=0.0)
    params = task.params(plant.measure(), 0)
    params["wind"] = np.array([0.1, 0.0, 0.0], np.float32)
    plan = np.random.default_rng(0).normal(size=task.decision_shape).astype(np.float32)
    law = task.feedback(params, plan)
    (sens, qpos) = task.rollout.host(
        np.asarray(params["state0"], np.float64), task.action(plan)[None], True, params["wind"]
    )
    np.testing.assert_allclose(law.qpos, qpos[0], atol=1e-9)  # the plan's nominal, in the plan's current
    # the plan starts from the float32 state the planner rolled out from: on it up to rounding
    np.testing.assert_allclose(law.action(0, plant.measure()), task.action(plan[0]), atol=1e-4)
    assert law.gains.shape == (6, uvms.ACTION_DIM, 2 * plant.model.nv)
    with pytest.raises(ValueError, match="track_position"):
        closed_loop.Task(horizon=6, nthread=1, track_position=0.0)


def test_uvms_check_of_a_law_on_its_own_nominal_is_the_plans_open_loop_score():
    """From the state the law was made at, the law applies the plan's actions: the shield's check of
    it scores exactly what an open-loop rollout of the plan scores; from a displaced state it differs."""
    task = closed_loop.Task(horizon=6, nthread=1, margin=0.005, margin_ramp=2)
    plant = closed_loop.Plant(current=0.0, gust=0.0, gain_error=0.0, qpos_noise=0.0, qvel_noise=0.0)
    params = task.params(plant.measure(), 0)
    params["wind"] = np.array([0.0, 0.1, 0.0], np.float32)
    plan = np.random.default_rng(1).normal(size=task.decision_shape).astype(np.float32)
    law = task.feedback(params, plan)
    u = task.action(plan)[None]
    (sens,) = task.rollout.host(np.asarray(params["state0"], np.float64), u, False, params["wind"])
    cost, cons = task.scorer(sens.astype(np.float32), u.astype(np.float32))
    got_cost, got_margin = task.check_feedback(params, law, 0)
    assert got_cost == pytest.approx(float(cost[0]), rel=1e-5)
    assert got_margin == pytest.approx(float(np.min(cons)), abs=1e-6)
    later = task.check_feedback(params, law, 3)  # rows 3.. of the law from the plan's first state
    assert later[0] != pytest.approx(got_cost, rel=1e-3)
