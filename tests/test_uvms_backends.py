"""The two UVMS rollout backends behind one interface: agreement, solver hook-up, bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import ebmbd
from ebmbd.backends import backend_class, make_backend
from ebmbd.envs import uvms
from ebmbd.envs.uvms import task

STEPS_1S = 34  # 34 steps of 0.03 s: just over 1 s


@pytest.fixture(scope="module")
def native():
    return uvms.problem(horizon=STEPS_1S)


@pytest.fixture(scope="module")
def mjx_problem():
    return uvms.problem(backend="mjx", horizon=STEPS_1S)


def _decisions(n, horizon, seed=0):
    return jnp.asarray(np.random.default_rng(seed).normal(size=(n, horizon, 11)), jnp.float32)


def test_unknown_backend_is_a_value_error():
    with pytest.raises(ValueError, match="unknown backend 'bullet'.*mujoco, mjx"):
        uvms.problem(backend="bullet")
    with pytest.raises(TypeError, match="backend must be a string"):
        backend_class(3)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"horizon": 0}, "horizon must be a positive integer"),
        ({"control_weights": (1.0, 2.0)}, "control_weights must be 11"),
        ({"timestep": -0.1}, "timestep must be in"),
        ({"arm_start": (0.0, 9.0, 0.0)}, "outside the joint ranges"),
        ({"nthread": 0}, "nthread must be a positive integer"),
    ],
)
def test_bad_problem_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        uvms.problem(**kwargs)


def test_native_rejects_bad_controls(native):
    with pytest.raises(ValueError, match="controls must have shape"):
        native.backend.rollout_numpy(np.zeros((2, 5, 7)))
    with pytest.raises(ValueError, match="qpos0 must have shape"):
        make_backend("mujoco", native.info["model"], np.zeros(3))


def test_native_sensors_are_those_of_the_returned_states(native):
    """sensordata[t] is the kinematics of qpos[t] for t = 0..H (x_0 included, x_H included)."""
    m = native.info["model"]
    u = np.asarray(native.actions(_decisions(3, STEPS_1S)))
    sens, qpos = native.backend.rollout_numpy(u)
    assert sens.shape == (3, STEPS_1S + 1, m.nsensordata) and qpos.shape == (3, STEPS_1S + 1, m.nq)
    np.testing.assert_allclose(qpos[:, 0], np.broadcast_to(native.info["qpos0"], (3, m.nq)))
    d = mujoco.MjData(m)
    for b in range(3):
        for t in (0, 1, STEPS_1S // 2, STEPS_1S):
            d.qpos[:] = qpos[b, t]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_sensorPos(m, d)
            np.testing.assert_allclose(sens[b, t], d.sensordata, atol=1e-12)


def test_native_matches_a_plain_mj_step_loop(native):
    m = native.info["model"]
    u = np.asarray(native.actions(_decisions(1, STEPS_1S, seed=3)))[0]
    _, qpos = native.backend.rollout_numpy(u[None])
    d = mujoco.MjData(m)
    d.qpos[:] = native.info["qpos0"]
    for t in range(STEPS_1S):
        d.ctrl[:] = u[t]
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(qpos[0, -1], d.qpos, atol=1e-12)


@pytest.mark.slow
def test_evaluate_matches_the_task_functions(native):
    """The solver's batch evaluator equals cost and g computed from the rollout, and handles extra axes."""
    y = _decisions(4, STEPS_1S, seed=1)
    ev = native.evaluate(y)
    u = native.actions(y)
    sens, _ = native.backend.rollout(u)
    np.testing.assert_array_equal(native.backend.sensordata(u), sens)  # the evaluator's qpos-free path
    geo = native.geometry
    np.testing.assert_allclose(ev.cost, task.trajectory_cost(sens, u, geo, native.control_weights), rtol=1e-6)
    np.testing.assert_allclose(ev.constraints, jnp.min(task.clearance(sens, geo), axis=-2), atol=1e-6)
    # Under vmap (solve_batch's seed axis) the callback flattens the leading axes into one batch.
    ev2 = jax.vmap(native.evaluate)(jnp.stack([y, y[::-1]]))
    np.testing.assert_allclose(ev2.cost[0], ev.cost, rtol=1e-6)
    np.testing.assert_allclose(ev2.cost[1], ev.cost[::-1], rtol=1e-6)


def test_cost_terms_by_hand(native):
    """J = Σ_t (10‖w_t - r‖ + ‖Λu_t‖ + ‖Im q_t‖) + 100 (10‖w_H - r‖ + ‖Im q_H‖), from the raw sensors."""
    geo = native.geometry
    y = _decisions(1, STEPS_1S, seed=5)
    u = np.asarray(native.actions(y))[0]
    sens, _ = native.backend.rollout_numpy(u[None])
    s = sens[0]
    a, _ = geo.slices["wrist_pos"]
    qa, _ = geo.slices["hull_quat"]
    stage = 10 * np.linalg.norm(s[:, a : a + 3] - geo.target, axis=1) + np.linalg.norm(
        s[:, qa + 1 : qa + 4], axis=1
    )
    expected = stage[:-1].sum() + np.linalg.norm(u * native.control_weights, axis=1).sum() + 100 * stage[-1]
    assert float(native.evaluate(y).cost[0]) == pytest.approx(expected, rel=1e-5)


def test_actions_are_scaled_and_clipped(native):
    y = jnp.zeros((STEPS_1S, 11)).at[0].set(jnp.array([1.0] * 8 + [1.0] * 3)).at[1].set(100.0)
    u = np.asarray(native.actions(y))
    np.testing.assert_allclose(u[0], [20.0] * 8 + [0.5] * 3)
    np.testing.assert_allclose(u[1], [51.5] * 8 + [1.0] * 3)


@pytest.mark.slow
def test_native_and_mjx_agree_over_one_second(native, mjx_problem):
    """Same controls, both backends: wrist positions agree to 1e-4 m over 1 s; so do J and g."""
    y = _decisions(3, STEPS_1S, seed=2)
    u = native.actions(y)
    sens_n, qpos_n = native.backend.rollout(u)
    sens_j, qpos_j = jax.jit(mjx_problem.backend.rollout)(u)
    np.testing.assert_allclose(jax.jit(mjx_problem.backend.sensordata)(u), sens_j, atol=1e-6)
    geo = native.geometry
    wn, wj = task.sensor(sens_n, geo, "wrist_pos"), task.sensor(sens_j, geo, "wrist_pos")
    assert float(jnp.max(jnp.linalg.norm(wn - wn[:, :1], axis=-1))) > 0.01  # the wrist does move
    assert float(jnp.max(jnp.abs(wn - wj))) < 1e-4
    assert float(jnp.max(jnp.abs(qpos_n - qpos_j))) < 1e-3
    w = native.control_weights
    np.testing.assert_allclose(
        task.trajectory_cost(sens_j, u, geo, w), task.trajectory_cost(sens_n, u, geo, w), rtol=1e-4
    )
    np.testing.assert_allclose(task.clearance(sens_j, geo), task.clearance(sens_n, geo), atol=1e-4)


@pytest.mark.slow
def test_solve_batch_native_short_horizon():
    p = uvms.problem(horizon=8)
    method = ebmbd.EBMBD(
        num_samples=8, num_steps=3, temperature=1.0, barrier=ebmbd.EmergingBarrier(0.3, 0.5, 1.0)
    )
    res = ebmbd.solve_batch(p, method, seeds=[0, 1])
    assert res.states.shape == (2, 9, 10) and res.actions.shape == (2, 8, 11)
    assert res.success.shape == (2,) and res.success.dtype == bool
    assert res.extras["wrist"].shape == (2, 9, 3)
    # The reported cost is that of the returned decision.
    again = jax.jit(p.evaluate)(jnp.asarray(res.decision))
    np.testing.assert_allclose(res.cost, again.cost, rtol=1e-5)
    # Same seed, same answer.
    single = ebmbd.solve(p, method, seed=1)
    np.testing.assert_allclose(single.cost, res.cost[1], rtol=1e-5)


@pytest.mark.slow  # two MJX compilations of the whole solver: about a minute on 2 cores
def test_solve_mjx_short_horizon_matches_native():
    """The unchanged algorithm on the MJX backend gives the native backend's answer (tiny sizes)."""
    method = ebmbd.MBD(num_samples=4, num_steps=2, temperature=1.0)
    pn = uvms.problem(horizon=5)
    pj = uvms.problem(backend="mjx", horizon=5)
    rn = ebmbd.solve(pn, method, seed=3)
    rj = ebmbd.solve(pj, method, seed=3)
    assert rj.states.shape == (6, 10)
    np.testing.assert_allclose(rj.cost, rn.cost, rtol=1e-4)
    np.testing.assert_allclose(rj.states, rn.states, atol=1e-4)
    assert bool(rj.success) == bool(rn.success)


def test_segments_continue_one_rollout_bit_for_bit(native):
    """Rollouts continued from the full physics state a segment returns equal one long rollout."""
    be = native.backend
    u = np.asarray(native.actions(_decisions(12, STEPS_1S, seed=3)), np.float64)
    full, _ = be.rollout_numpy(u, with_qpos=False, dtype=np.float64)
    ctrl = np.concatenate([u, np.zeros((12, 1, be.model.nu))], axis=1)  # x_0..x_H: H + 1 steps
    states = np.repeat(be.initial_state, 12, axis=0)
    active = np.ones(12, bool)
    parts, start = [], 0
    for length in (10, 10, STEPS_1S + 1 - 20):
        sens, states = be.segment_numpy(ctrl[:, start : start + length], states, active, np.float64)
        parts.append(sens)
        start += length
    np.testing.assert_array_equal(np.concatenate(parts, axis=1), full)
    # inactive rows are not simulated: zeros out, state handed back unchanged
    active[::2] = False
    sens, after = be.segment_numpy(ctrl[:, :5], states, active, np.float64)
    assert not sens[::2].any() and sens[1::2].any()
    np.testing.assert_array_equal(after[::2], states[::2])
    assert not np.array_equal(after[1::2], states[1::2])


def test_skipping_the_dead_changes_no_result_and_simulates_less():
    import dataclasses

    # skip_dead=True is the default; min_piece_steps=0: pieces however small the batch
    problem = dataclasses.replace(uvms.problem(horizon=40), min_piece_steps=0)
    method = dataclasses.replace(uvms.methods()["eb-mbd"], num_samples=32, num_steps=10)
    simulated = []
    segment = problem.backend.segment_numpy

    def counting(controls, states, active, dtype=np.float32, steps=None):
        simulated.append(int(np.sum(active)) * steps)
        return segment(controls, states, active, dtype, steps)

    problem.backend.segment_numpy = counting
    try:
        live = ebmbd.solve_batch(problem, method, seeds=[1, 2])
    finally:
        problem.backend.segment_numpy = segment
    full = ebmbd.solve_batch(dataclasses.replace(problem, skip_dead=False), method, seeds=[1, 2])
    # The same samples, weights and answers. The clearance is compiled for segment-shaped
    # arrays, which XLA may round differently by an ulp, so values agree to float32 rounding.
    for name in ("feasible", "status"):
        np.testing.assert_array_equal(getattr(live, name), getattr(full, name), err_msg=name)
    for name in ("decision", "cost", "margin", "states"):
        np.testing.assert_allclose(
            getattr(live, name), getattr(full, name), rtol=1e-5, atol=1e-5, err_msg=name
        )
    np.testing.assert_array_equal(live.history.alive_fraction, full.history.alive_fraction)
    np.testing.assert_allclose(live.history.mean_cost, full.history.mean_cost, rtol=1e-5)
    assert max(live.history.alive_fraction.min(axis=1)) < 1  # samples did die
    assert sum(simulated) < 2 * method.num_steps * method.num_samples * 41  # and were not simulated


def test_live_evaluation_of_alive_samples_equals_the_full_one(native):
    import dataclasses

    y = _decisions(64, STEPS_1S, seed=5) * 1.5
    full = jax.jit(native.evaluate)(y)
    assert native.skip_dead  # the default
    skipping = dataclasses.replace(native, min_piece_steps=0)  # pieces however small the batch
    live = jax.jit(lambda v: skipping.evaluate_live(v, jnp.asarray(-0.02)))(y)
    no_skipping = dataclasses.replace(native, skip_dead=False)
    off = jax.jit(lambda v: no_skipping.evaluate_live(v, jnp.asarray(-0.02)))(y)  # evaluate
    np.testing.assert_array_equal(np.asarray(off.cost), np.asarray(full.cost))
    alive = np.asarray(jnp.min(full.constraints, -1) > -0.02)
    assert 0 < alive.sum() < 64
    np.testing.assert_allclose(np.asarray(live.cost)[alive], np.asarray(full.cost)[alive], rtol=1e-6)
    np.testing.assert_allclose(
        np.asarray(live.constraints)[alive], np.asarray(full.constraints)[alive], atol=1e-6
    )
    # a dead sample stays dead: some state at or below the level is still in its minimum
    assert np.all(np.min(np.asarray(live.constraints)[~alive], -1) <= -0.02)


@pytest.mark.parametrize("segments", [4, 35])  # pieces of 9 steps (the last 8), and of one step
def test_live_evaluation_stops_each_row_after_the_piece_it_died_in(native, segments):
    import dataclasses

    y = _decisions(48, STEPS_1S, seed=7) * 1.5
    level = -0.02
    skipping = dataclasses.replace(native, segments=segments, min_piece_steps=0)
    live = jax.jit(lambda v: skipping.evaluate_live(v, jnp.asarray(level)))(y)
    u = native.actions(y)
    sens = native.backend.sensordata(u)
    g = np.asarray(task.clearance(sens, native.geometry))  # (N, H+1, 4) of the full rollouts
    length = -(-(STEPS_1S + 1) // segments)
    dead_at = np.min(g, -1) <= level
    died = dead_at.any(-1)
    assert 0 < died.sum() < len(y)
    # A row is simulated to the end of the piece holding its first state at or below the level;
    # its constraints are the minima over exactly those states (the other rows: over all).
    end = np.where(died, (np.argmax(dead_at, -1) // length + 1) * length, STEPS_1S + 1)
    for i in range(len(y)):
        np.testing.assert_allclose(np.asarray(live.constraints)[i], g[i, : end[i]].min(0), atol=1e-6)
    full = native.evaluate(y)
    np.testing.assert_allclose(np.asarray(live.cost)[~died], np.asarray(full.cost)[~died], rtol=1e-6)
    assert np.all(np.asarray(live.cost)[died] <= np.asarray(full.cost)[died] * (1 + 1e-6))


def test_bad_segment_count_is_a_value_error(native):
    import dataclasses

    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="segments must be a positive integer"):
            dataclasses.replace(native, segments=bad)
    with pytest.raises(ValueError, match="min_piece_steps must be a non-negative integer"):
        dataclasses.replace(native, min_piece_steps=-1)


def test_small_batches_are_evaluated_in_one_rollout(native):
    # 8 samples x 35 states: fewer than two pieces of min_piece_steps, so no pieces at all
    y = _decisions(8, STEPS_1S, seed=2) * 1.5
    assert 2 * native.min_piece_steps > 8 * (STEPS_1S + 1)
    live = jax.jit(lambda v: native.evaluate_live(v, jnp.asarray(-0.02)))(y)
    full = jax.jit(native.evaluate)(y)
    np.testing.assert_array_equal(np.asarray(live.cost), np.asarray(full.cost))
    np.testing.assert_array_equal(np.asarray(live.constraints), np.asarray(full.constraints))


def test_only_schedules_that_do_not_read_the_samples_skip_the_dead():
    import jax.numpy as jnp

    state = ebmbd.EBMBD(barrier=ebmbd.EmergingBarrier(c_max=0.2)).init((4, 2), jax.random.PRNGKey(0))
    k = jnp.asarray(0)
    fixed = ebmbd.EBMBD(barrier=ebmbd.EmergingBarrier(c_max=0.2))
    assert float(fixed.dead_threshold(state, k)) == pytest.approx(-0.2)
    assert (
        ebmbd.EBMBD(barrier=ebmbd.EmergingBarrier(c_max=0.2), restore=True).dead_threshold(state, k) is None
    )
    adaptive = ebmbd.EBMBD()
    assert adaptive.dead_threshold(adaptive.init((4, 2), jax.random.PRNGKey(0)), k) is None
    assert ebmbd.MBD().dead_threshold(state, k) is None


def test_outputs_clearance_on_the_host_equals_the_jax_clearance():
    """``outputs`` computes the clearance in NumPy on the host: the JAX values to float32 rounding."""
    problem = uvms.problem()
    y = _decisions(16, problem.horizon, seed=0) * 1.5
    sens, _ = problem.backend.rollout(problem.actions(y))
    want = np.asarray(jax.jit(lambda s: jnp.min(task.clearance(s, problem.geometry), axis=-1))(sens))
    outs = jax.jit(jax.vmap(problem.outputs))(y)
    got = np.asarray(outs["clearance"])
    assert got.dtype == np.float32 and got.shape == (16, problem.horizon + 1)
    assert np.any(want < 0) and np.any(want > 0)  # contacts and clear states both occur
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(outs["success"], outs["final_inside"] & (np.min(want, axis=-1) >= 0))
    with_nan = jax.jit(problem.outputs)(y[0].at[3, 0].set(jnp.nan))  # NaN controls: no error
    assert np.asarray(with_nan["clearance"]).shape == (problem.horizon + 1,)


def test_the_compiled_uvms_solve_holds_one_clearance_and_simulates_two_extra_rows(monkeypatch):
    """One trace of the JAX clearance (the loop's evaluation); the final pass simulates only the
    final iterate and the best sample, and ``outputs`` the returned decision."""
    from functools import partial

    from ebmbd.solver import _keys, run

    problem = uvms.problem(horizon=6)
    method = ebmbd.EBMBD(num_samples=8, num_steps=3, barrier=ebmbd.EmergingBarrier(c_max=0.1))
    assert method.dead_threshold(method.init((6, 11), jax.random.PRNGKey(0)), jnp.asarray(0)) is not None
    traced = []
    clearance = task.clearance

    def counting(sens, geo, xp=jnp):
        traced.append(xp is jnp)
        return clearance(sens, geo, xp)

    monkeypatch.setattr(task, "clearance", counting)
    jax.jit(partial(run, problem, method)).lower(_keys([0])[0])
    assert sum(traced) == 1
    rows = []
    rollout = problem.backend.rollout_numpy

    def count_rows(controls, with_qpos=True, dtype=np.float64, active=None):
        if active is None or np.all(active):  # a partial call rolls out its rows in a nested call
            rows.append(len(controls))
        return rollout(controls, with_qpos, dtype, active)

    monkeypatch.setattr(problem.backend, "rollout_numpy", count_rows)
    res = ebmbd.solve(problem, method, seed=0)
    assert rows == [8] * 3 + [2, 1]
    assert np.isfinite(res.cost) and res.states.shape == (7, 10)
    again = jax.jit(problem.evaluate)(jnp.asarray(res.decision)[None])
    np.testing.assert_allclose(res.cost, again.cost[0], rtol=1e-5)
