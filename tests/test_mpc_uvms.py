"""The UVMS closed-loop pieces: rollouts from a measured state, and the disturbed plant (host code only)."""

from __future__ import annotations

import numpy as np
import pytest

from ebmbd.envs import uvms
from ebmbd.envs.uvms import closed_loop


def _reference(horizon=5, seed=0):
    prob = uvms.problem(horizon=horizon, nthread=1)
    u = np.random.default_rng(seed).uniform(-5, 5, (2, horizon, uvms.ACTION_DIM))
    u[..., 8:] = 0.3
    sens, qpos = prob.backend.rollout_numpy(u)
    return prob, u, sens, qpos


def test_rollout_from_the_rest_state_matches_the_native_backend():
    prob, u, sens_ref, q_ref = _reference()
    model = prob.info["model"]
    ro = closed_loop.StateRollout(model, nthread=1)
    s0 = ro.state_of(prob.info["qpos0"], np.zeros(model.nv))
    sens, qpos = ro.host(s0, u, True)
    np.testing.assert_allclose(sens, sens_ref, atol=1e-12)
    np.testing.assert_allclose(qpos, q_ref, atol=1e-12)


def test_plant_without_disturbances_follows_the_model():
    prob, u, _, q_ref = _reference()
    plant = closed_loop.Plant(current=0.0, gust=0.0, gain_error=0.0, qpos_noise=0.0, qvel_noise=0.0)
    np.testing.assert_allclose(plant.state(), q_ref[0, 0])
    for t in range(u.shape[1]):
        plant.step(u[0, t])
        np.testing.assert_allclose(plant.state(), q_ref[0, t + 1], atol=1e-9)
    q, v = plant.measure()
    np.testing.assert_allclose(q, plant.state())


def test_plant_current_gains_and_noise():
    plant = closed_loop.Plant(current=0.1, gust=0.0, gain_error=0.1, seed=3)
    assert np.isclose(np.linalg.norm(plant.current), 0.1)
    assert np.all(np.abs(plant.gains - 1) <= 0.1) and np.any(plant.gains != 1)
    rest = plant.state()[:3].copy()
    for _ in range(60):
        plant.step(np.zeros(uvms.ACTION_DIM))
    drift = plant.state()[:3] - rest
    assert drift @ plant.current > 0.01 * 0.1  # the current carries the vehicle along
    q, _ = plant.measure()
    assert not np.allclose(q, plant.state()) and np.isclose(np.linalg.norm(q[3:7]), 1.0)


def test_rollouts_in_a_current_match_the_plant_in_that_current():
    prob, u, _, _ = _reference()
    plant = closed_loop.Plant(current=0.1, gust=0.0, gain_error=0.0, qpos_noise=0.0, qvel_noise=0.0, seed=1)
    ro = closed_loop.StateRollout(prob.info["model"], nthread=1)
    s0 = ro.state_of(plant.data.qpos.copy(), plant.data.qvel.copy())
    _, qpos = ro.host(s0, u[:1], True, wind=plant.current)
    _, still = ro.host(s0, u[:1], True)
    for t in range(u.shape[1]):
        plant.step(u[0, t])
    np.testing.assert_allclose(plant.state(), qpos[0, -1], atol=1e-9)
    assert np.linalg.norm(still[0, -1, :3] - qpos[0, -1, :3]) > 1e-5  # still water is another model


def test_the_current_estimate_approaches_the_true_current():
    task = closed_loop.Task(horizon=5, estimate_current=True, nthread=1)
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        plant = closed_loop.Plant(current=0.1, gust=0.0, gain_error=0.0, seed=seed)
        task.reset()
        for t in range(91):
            if t % 10 == 0:
                wind = task.params(plant.measure(), t)["wind"]
            action = np.zeros(uvms.ACTION_DIM)
            action[:8] = rng.uniform(-10, 10, 8)
            plant.step(action)
            task.observe(action)
        assert np.linalg.norm(wind - plant.current) < 0.04, (wind, plant.current)


def test_after_a_hold_the_first_plan_is_made_in_the_estimated_current():
    """The hold runs N zero-thrust steps on the plant while the current is estimated; the first
    plan's problem is then rolled out from the measured state in that estimate."""
    import ebmbd
    from ebmbd.mpc import Controller

    task = closed_loop.Task(horizon=5, estimate_current=True, nthread=1)
    plant = closed_loop.Plant(current=0.1, gust=0.0, seed=1)
    hold = 30
    ctl = Controller(task, ebmbd.EBMBD(num_samples=4, num_steps=2), open_loop=True, hold_steps=hold)
    seen = {}

    def first_plan(params, key):  # the solve itself is not under test: record what it is given
        seen.update(params=params, time=plant.data.time, problem=task.problem(params))
        plan = np.zeros(task.decision_shape, np.float32)
        return {"decision": plan, "feasible": True, "margin": 1.0, "cost": 0.0}, 0.0, [], 0

    ctl._first_plan = first_plan
    ep = ctl.run(plant, hold + 1, seed=0)
    assert [t.status for t in ep.ticks] == ["hold"] * hold + ["follow"]
    assert np.isclose(seen["time"], hold * plant.dt)  # planned after the N executed hold steps
    assert all(np.allclose(t.action, 0) for t in ep.ticks)  # zero thrust, the arm still
    assert np.linalg.norm(ep.states[hold, :3] - ep.states[0, :3]) > 0.01  # the hold drifted
    wind = np.asarray(seen["problem"].wind)
    np.testing.assert_allclose(wind, task.estimate.wind, rtol=1e-6)
    assert np.linalg.norm(wind - plant.current) < 0.5 * np.linalg.norm(plant.current), (wind, plant.current)
    s0 = np.asarray(seen["params"]["state0"])
    assert np.linalg.norm(s0[1:4] - ep.states[hold, :3]) < 0.01  # from the measured state (2 mm noise)


def test_tracking_keeps_the_executed_state_near_the_plan_in_a_current():
    """The first plan (no replans), executed in a 0.2 m/s current with thrust errors: through the
    task's tracking law the vehicle stays nearer the plan's states (the plan run on a plant that
    is the model) than executed blind. Noise-free measurements, so every run plans the same."""
    import ebmbd
    from ebmbd.mpc import Controller

    steps = 30
    task = closed_loop.Task(horizon=steps, nthread=1)
    method = ebmbd.EBMBD(num_samples=16, num_steps=4)

    def run(track: bool, current: float, gain_error: float):
        plant = closed_loop.Plant(
            current=current, gain_error=gain_error, qpos_noise=0.0, qvel_noise=0.0, seed=3
        )
        ctl = Controller(task, method, replan_every=10 * steps, shield=False, track=track)
        ep = ctl.run(plant, steps, seed=0)
        assert ep.tracked == track and ep.replans == 0
        return ep.states[:, :3]

    nominal = run(False, 0.0, 0.0)
    blind = np.linalg.norm(run(False, 0.2, 0.1) - nominal, axis=1).max()
    tracked = np.linalg.norm(run(True, 0.2, 0.1) - nominal, axis=1).max()
    assert blind > 0.01
    assert tracked < 0.5 * blind


def test_track_needs_a_task_with_a_feedback_law():
    import ebmbd
    from ebmbd.envs import moving2d
    from ebmbd.mpc import Controller

    task = moving2d.Task(moving2d.scene(0), horizon=5)
    with pytest.raises(TypeError, match="feedback"):
        Controller(task, ebmbd.EBMBD(num_samples=8, num_steps=4), track=True)
    with pytest.raises(ValueError, match="track must be True or False"):
        Controller(task, ebmbd.EBMBD(num_samples=8, num_steps=4), track=1)
