"""The UVMS closed-loop pieces: rollouts from a measured state, and the disturbed plant (host code only)."""

from __future__ import annotations

import numpy as np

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
