"""The UVMS task in closed loop: a problem factory from the measured state, and a disturbed plant.

* :class:`Task` (for :class:`ebmbd.mpc.Controller`): ``params(measurement, t)`` turns a
  measured (qpos, qvel) into the model's full physics state s₀ (float32 array);
  ``problem(params)`` is the task's planning problem (same J and g as
  ``ebmbd.envs.uvms``) rolled out from s₀ instead of the rest state x₀, through one
  ``jax.pure_callback`` that takes s₀ as an argument, so one compilation serves every
  replan. With ``margin`` δ > 0 the constraint is tightened along the plan:
  g_k(x_j) - δ_j >= 0 with δ_j = δ · min(1, j / ``margin_ramp``) (δ₀ = 0: the
  measured state cannot be changed).
  With ``estimate_current`` the task also estimates the water current from what it
  measures (offset-free MPC): the model's rollouts then run in the estimated current
  ŵ (MuJoCo's ``opt.wind``, the same fluid model the plant uses, see
  :class:`CurrentEstimate`). Without it the model assumes still water.
* :class:`Plant`: the same MuJoCo model with what the planner does not know: a water
  current through MuJoCo's fluid model (``opt.wind``, the velocity of the medium: a
  constant horizontal velocity of ``current`` m/s in a seeded heading plus slow
  sinusoidal gusts), a per-thruster gain error drawn uniformly in ±``gain_error``
  (``actuator_gear``), and Gaussian sensor noise on the measured qpos and qvel.
  ``clearance()`` is the true g of the plant's state (every robot part against every
  box wall, ``task.clearance``); ``success()`` the task's success at the last state.
"""

from __future__ import annotations

import contextlib
import copy
import os
import threading
import weakref
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from ebmbd import tracking
from ebmbd.envs import uvms
from ebmbd.envs.uvms import task as uvms_task
from ebmbd.problems import Evaluation

_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _set_current(model: mujoco.MjModel, wind) -> None:
    """The medium's velocity ``wind`` (3,) m/s in ``model``'s fluid model; None: still water."""
    model.opt.wind[:] = 0.0 if wind is None else np.asarray(wind, np.float64)


def _close(pool) -> None:
    with contextlib.suppress(Exception):
        pool.close()


class StateRollout:
    """Batch rollouts of ``model`` from a given full physics state (native ``mujoco.rollout``)."""

    def __init__(self, model: mujoco.MjModel, nthread: int | None = None):
        self.model = copy.copy(model)  # its ``opt.wind`` is set per call
        self.nthread = nthread or os.cpu_count() or 1
        self._datas = [mujoco.MjData(model) for _ in range(self.nthread)]
        self._pool = mj_rollout.Rollout(nthread=self.nthread)
        weakref.finalize(self, _close, self._pool)
        self._lock = threading.Lock()
        self.state_size = mujoco.mj_stateSize(model, _SPEC)

    def state_of(self, qpos, qvel) -> np.ndarray:
        """The full physics state (state_size,) of configuration ``qpos`` and velocity ``qvel``."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        mujoco.mj_forward(self.model, data)
        s = np.zeros(self.state_size)
        mujoco.mj_getState(self.model, data, s, _SPEC)
        return s

    def host(self, state0: np.ndarray, controls: np.ndarray, with_qpos: bool, wind=None):
        """sensordata (B, H+1, ns) and qpos (B, H+1, nq) of x_0..x_H from ``state0`` (state_size,).

        ``wind``: the medium's velocity (3,) m/s during the rollouts (None: still water)."""
        m = self.model
        controls = np.asarray(controls, np.float64)
        b, h, _ = controls.shape
        ctrl = np.zeros((b, h + 1, m.nu))
        ctrl[:, :h] = controls
        init = np.asarray(state0, np.float64).reshape(1, -1)
        state = np.empty((b, h + 1, self.state_size))
        sens = np.empty((b, h + 1, m.nsensordata))
        with self._lock:
            _set_current(m, wind)
            self._pool.rollout(
                m,
                self._datas,
                init,
                ctrl,
                state=state,
                sensordata=sens,
                chunk_size=max(1, b // (4 * self.nthread)),
            )
        if not with_qpos:
            return (sens,)
        qpos = np.empty((b, h + 1, m.nq))
        qpos[:, 0] = init[0, 1 : 1 + m.nq]
        qpos[:, 1:] = state[:, :h, 1 : 1 + m.nq]
        return sens, qpos


@dataclass(frozen=True, eq=False)
class ClosedLoopProblem:
    """The UVMS problem from state ``state0``, with the tightened constraint (see the module doc).

    ``evaluate(decisions (N, H, 11))`` -> J (N,), g (N, 4). The whole evaluation (the
    rollouts and the jitted J and g of ``Task.scorer``) runs behind one host callback, so
    the large program of g is compiled once per batch shape and process and shared by
    every method and replan, instead of once inside each method's loop. ``outputs``
    returns the actions only (the controller executes the plan; the plant reports the
    true states).
    """

    base: uvms.UVMSProblem
    state0: object
    rollout: StateRollout
    scorer: object
    wind: object = None

    @property
    def decision_shape(self):
        return self.base.decision_shape

    def actions(self, decision):
        return self.base.actions(decision)

    def evaluate(self, decisions) -> Evaluation:
        u = self.base.actions(decisions)
        n, h, nu = u.shape
        dt = u.dtype
        shapes = (jax.ShapeDtypeStruct((n,), dt), jax.ShapeDtypeStruct((n, 4), dt))

        def host(s0, wind, controls):
            controls = np.asarray(controls)
            (sens,) = self.rollout.host(np.asarray(s0), controls, False, np.asarray(wind))
            cost, cons = self.scorer(sens.astype(np.float32), controls.astype(np.float32))
            return np.asarray(cost, dt), np.asarray(cons, dt)

        wind = jnp.zeros(3, dt) if self.wind is None else self.wind
        cost, cons = jax.pure_callback(host, shapes, self.state0, wind, u, vmap_method="sequential")
        return Evaluation(cost, cons)

    def outputs(self, decision):
        return {"actions": self.base.actions(decision)}


@dataclass(eq=False)
class Task:
    """The UVMS problem factory for :class:`ebmbd.mpc.Controller` (see the module doc).

    Args:
        horizon: H, control steps of every plan.
        margin, margin_ramp: the constraint tightening δ (m) and its ramp (steps).
        nthread: rollout threads.
        estimate_current: estimate the current from the measurements (:class:`CurrentEstimate`)
            and plan in it; False: plan in still water.
        estimate_window: control steps of measurements the estimate fits.
        track_position, track_velocity, track_control: the diagonal weights of the
            tracking law's LQR cost (:meth:`feedback`): every position coordinate (m, rad) and
            every velocity (m/s, rad/s) of the deviation, and every actuator's action (N for
            a thruster, rad/s for an arm joint).
        check_margin: the tightening δ' <= δ (same ramp) with which :meth:`check_feedback` checks a
            plan executed through its tracking law; None: δ. Plans keep δ for the model, the
            tracked execution of a plan δ' (tube MPC tightens the nominal by the tube).
    """

    horizon: int = 100
    margin: float = 0.0
    margin_ramp: int = 1
    nthread: int | None = None
    estimate_current: bool = False
    estimate_window: int = 30
    track_position: float = 1000.0
    track_velocity: float = 1.0
    track_control: float = 1e-4
    check_margin: float | None = None
    base: uvms.UVMSProblem = field(init=False)
    rollout: StateRollout = field(init=False)
    scorer: object = field(init=False)
    estimate: CurrentEstimate | None = field(init=False, default=None)

    def __post_init__(self):
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0 (metres), got {self.margin!r}")
        ramp = self.margin_ramp
        if isinstance(ramp, bool) or not isinstance(ramp, int) or ramp < 1:
            raise ValueError(f"margin_ramp must be a positive integer, got {self.margin_ramp!r}")
        self.base = uvms.problem(horizon=self.horizon, nthread=1)
        self.rollout = StateRollout(self.base.info["model"], self.nthread)
        for nm in ("track_position", "track_velocity", "track_control"):
            v = getattr(self, nm)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{nm} must be a finite number > 0, got {v!r}")
        self._track_model = copy.copy(self.base.info["model"])  # its ``opt.wind`` is set per plan
        check = self.margin if self.check_margin is None else self.check_margin
        if not (np.isfinite(check) and 0 <= check <= self.margin):
            raise ValueError(
                f"check_margin must be a number in [0, margin = {self.margin}] (metres), got {check!r}"
            )
        self.scorer = self._scorer(float(self.margin))
        self._check_scorer = self.scorer if check == self.margin else self._scorer(float(check))
        if self.estimate_current:
            self.estimate = CurrentEstimate(self.rollout, window=self.estimate_window)

    def _scorer(self, margin: float):
        base, ramp = self.base, int(self.margin_ramp)

        def score(sens, u):
            """J (N,) and the tightened per-part minima of g (N, 4) of rollouts ``sens`` (N, H+1, ns)."""
            cost = uvms_task.trajectory_cost(sens, u, base.geometry, base.control_weights)
            clear = uvms_task.clearance(sens, base.geometry)  # (N, H+1, 4)
            if margin > 0:
                j = jnp.arange(clear.shape[-2], dtype=clear.dtype)
                clear = clear - (margin * jnp.minimum(1.0, j / ramp))[:, None]
            return cost, jnp.min(clear, axis=-2)

        return jax.jit(score)

    @property
    def decision_shape(self):
        return self.base.decision_shape

    #: the shield checks one plan as a batch of one rollout (its evaluation costs per row)
    check_rows = 1

    @property
    def cache_key(self):
        return ("uvms", self.horizon, self.margin, self.margin_ramp, self.check_margin, id(self.rollout))

    def reset(self) -> None:
        """Forget the measurements and actions of an earlier episode (the controller calls it)."""
        if self.estimate is not None:
            self.estimate.reset()

    def observe(self, action) -> None:
        """The action applied at the next control step (the controller calls it every step)."""
        if self.estimate is not None:
            self.estimate.observe(action)

    def params(self, measurement, t):
        qpos, qvel = measurement
        s0 = self.rollout.state_of(qpos, qvel)
        wind = np.zeros(3) if self.estimate is None else self.estimate.update(s0, qpos, qvel, t)
        return {"state0": s0.astype(np.float32), "wind": np.asarray(wind, np.float32)}

    def problem(self, params) -> ClosedLoopProblem:
        return ClosedLoopProblem(self.base, params["state0"], self.rollout, self.scorer, params.get("wind"))

    def action(self, row) -> np.ndarray:
        b = self.base
        return np.clip(np.asarray(row, np.float64) / b.action_scale, b.ctrl_low, b.ctrl_high)

    def feedback(self, params, plan) -> tracking.Tracking:
        """The tracking law of ``plan`` (H, 11) from ``params`` (the measured state and the current
        the plan was made in): time-varying LQR along its nominal states (:func:`ebmbd.tracking.tvlqr`)."""
        m = self._track_model
        _set_current(m, params.get("wind"))
        actions = np.stack([self.action(r) for r in np.asarray(plan)])
        nv = m.nv
        weights = np.r_[np.full(nv, self.track_position), np.full(nv, self.track_velocity)]
        state = np.asarray(params["state0"], np.float64)
        return tracking.tvlqr(m, state, actions, weights, np.full(m.nu, self.track_control))

    def check_feedback(self, params, law: tracking.Tracking, row: int) -> tuple[float, float]:
        """J and the margin (g's minimum, tightened by ``check_margin``) of H steps of ``law`` from
        its row ``row``, executed in the model from ``params``' state and current: what the shield
        reads of a backup that runs on through its tracking law. Rows past the law's plan hold, as
        the plant's would."""
        m = self._track_model
        _set_current(m, params.get("wind"))
        d = mujoco.MjData(m)
        mujoco.mj_setState(m, d, np.asarray(params["state0"], np.float64), _SPEC)
        mujoco.mj_forward(m, d)
        sens, actions = [], []
        for k in range(self.horizon):
            u = law.action(row + k, (d.qpos.copy(), d.qvel.copy()))
            d.ctrl[:] = u
            mujoco.mj_step(m, d)  # its sensors are those of the state before the step
            sens.append(d.sensordata.copy())
            actions.append(u)
        mujoco.mj_forward(m, d)
        sens.append(d.sensordata.copy())
        f32 = np.float32
        cost, cons = self._check_scorer(np.asarray(sens, f32)[None], np.asarray(actions, f32)[None])
        return float(np.asarray(cost)[0]), float(np.min(np.asarray(cons)[0]))


class CurrentEstimate:
    """A moving-horizon estimate ŵ of the water current (the medium's velocity, m/s).

    At each replan the model's state s from the measurement ``window`` control steps
    ago (or the oldest one of the episode) is rolled out through the actions applied
    since, in a current w. The estimate is the w that best explains the measured
    position and velocity of the vehicle now: one Gauss-Newton step from ŵ on the
    residual r(w) = y_measured - y(w), y = (vehicle position, linear velocity), each
    weighted by the inverse of its noise (σ_p, σ_v), with the Jacobian by forward
    differences (three more rollouts of the window) and a Levenberg damping toward the
    current ŵ. ŵ then moves a fraction ``gain`` of the way to the fit, and its norm is
    capped at ``max_speed``. It absorbs whatever else the model gets wrong about the
    vehicle's translation (thrust errors, gusts), as offset-free MPC's disturbance does.
    """

    def __init__(
        self,
        rollout: StateRollout,
        window: int = 30,
        gain: float = 0.5,
        sigma_p: float = 0.003,
        sigma_v: float = 0.015,
        damping: float = 1.0,
        max_speed: float = 1.0,
    ):
        self.rollout, self.window, self.gain = rollout, int(window), float(gain)
        self.weights = np.array([1 / sigma_p] * 3 + [1 / sigma_v] * 3)
        self.damping, self.max_speed = float(damping), float(max_speed)
        self._data = mujoco.MjData(rollout.model)
        self.reset()

    def reset(self) -> None:
        self.wind = np.zeros(3)
        self._actions: list = []
        self._states: list = []  # (t, model state) of the measurements

    def observe(self, action) -> None:
        self._actions.append(np.asarray(action, np.float64).copy())

    def _predict(self, s0: np.ndarray, actions: list, wind: np.ndarray) -> np.ndarray:
        m, d = self.rollout.model, self._data
        with self.rollout._lock:
            m.opt.wind[:] = wind
            mujoco.mj_setState(m, d, s0, _SPEC)
            for a in actions:
                d.ctrl[:] = a
                mujoco.mj_step(m, d)
            return np.concatenate([d.qpos[:3], d.qvel[:3]])

    def update(self, s_now: np.ndarray, qpos, qvel, t: int) -> np.ndarray:
        """Fit ŵ to the measurement (qpos, qvel) at step t, whose model state is ``s_now``."""
        past = [(k, s) for k, s in self._states if t - k <= self.window and k < t]
        self._states = [*past, (t, s_now)]
        if not past or len(self._actions) < t:
            return self.wind.copy()
        k0, s0 = past[0]
        actions = self._actions[k0:t]
        y = np.concatenate([np.asarray(qpos)[:3], np.asarray(qvel)[:3]])
        base = self._predict(s0, actions, self.wind)
        h = 0.02
        jac = np.stack(
            [(self._predict(s0, actions, self.wind + h * e) - base) / h for e in np.eye(3)], axis=1
        )
        wj, wr = jac * self.weights[:, None], (y - base) * self.weights
        step = np.linalg.solve(wj.T @ wj + self.damping * np.eye(3), wj.T @ wr)
        wind = self.wind + self.gain * step
        speed = float(np.linalg.norm(wind))
        if speed > self.max_speed:
            wind *= self.max_speed / speed
        self.wind = wind
        return wind.copy()


_CHECKS: list = []


def _checks():
    """Jitted (true clearance, wrist inside) of one sensordata row (1, ns), compiled once per process."""
    if not _CHECKS:
        geo = uvms_task.task_geometry(uvms.load_model())  # the obstacle does not depend on the plant's errors
        _CHECKS.append(jax.jit(lambda s: jnp.min(uvms_task.clearance(s[None], geo))))
        _CHECKS.append(jax.jit(lambda s: uvms_task.wrist_inside(s[None], geo)[0, 0]))
    return _CHECKS[0], _CHECKS[1]


class Plant:
    """The UVMS in a current, with thrust gain errors and sensor noise (see the module doc).

    Args:
        current: speed of the constant current, m/s, in a seeded horizontal heading.
        gust: amplitude of the gusts as a fraction of ``current`` (per axis, sinusoids
            with seeded periods in [2, 5] s and phases).
        gain_error: thruster gains drawn uniformly in [1 - e, 1 + e].
        qpos_noise: std of the measured position (m), orientation (rad) and joints (rad).
        qvel_noise: std of the measured velocities (m/s, rad/s).
        seed: seeds the heading, gusts, gains and noise.
    """

    def __init__(
        self,
        current: float = 0.1,
        gust: float = 0.3,
        gain_error: float = 0.1,
        qpos_noise: float = 0.002,
        qvel_noise: float = 0.01,
        seed: int = 0,
    ):
        for nm, v in (("current", current), ("gust", gust), ("gain_error", gain_error)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{nm} must be a finite number >= 0, got {v!r}")
        if gain_error >= 1:
            raise ValueError(f"gain_error must be < 1 (a fraction), got {gain_error}")
        rng = np.random.default_rng(int(seed) + 1_000_003)
        self.model = uvms.load_model()
        self.dt = float(self.model.opt.timestep)
        heading = rng.uniform(0, 2 * np.pi)
        self.current = current * np.array([np.cos(heading), np.sin(heading), 0.0])
        self.gust_amp = gust * current * rng.uniform(-1, 1, 3) * np.array([1.0, 1.0, 0.5])
        self.gust_period = rng.uniform(2.0, 5.0, 3)
        self.gust_phase = rng.uniform(0, 2 * np.pi, 3)
        self.gains = rng.uniform(1 - gain_error, 1 + gain_error, uvms.NUM_THRUSTERS)
        self.model.actuator_gear[: uvms.NUM_THRUSTERS, 2] *= self.gains
        self.qpos_noise, self.qvel_noise = float(qpos_noise), float(qvel_noise)
        self.noise = np.random.default_rng(int(seed) + 2_000_003)
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = uvms.initial_qpos(self.model)
        self._set_wind()
        mujoco.mj_forward(self.model, self.data)
        self._clear, self._inside = _checks()

    def wind(self, t: float) -> np.ndarray:
        """The current's velocity (3,) at time ``t`` s."""
        return self.current + self.gust_amp * np.sin(2 * np.pi * t / self.gust_period + self.gust_phase)

    def _set_wind(self):
        self.model.opt.wind[:] = self.wind(self.data.time)

    def measure(self):
        """(qpos, qvel) with sensor noise; the orientation perturbed by a small random rotation."""
        q = self.data.qpos.copy()
        n = self.noise
        q[:3] += self.qpos_noise * n.standard_normal(3)
        rot = self.qpos_noise * n.standard_normal(3)
        angle = float(np.linalg.norm(rot))
        dq = np.array([1.0, 0.0, 0.0, 0.0])
        if angle > 0:
            mujoco.mju_axisAngle2Quat(dq, rot / angle, angle)
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, q[3:7], dq)
        q[3:7] = quat / np.linalg.norm(quat)
        q[7:] += self.qpos_noise * n.standard_normal(q.size - 7)
        v = self.data.qvel.copy() + self.qvel_noise * n.standard_normal(self.model.nv)
        return q, v

    def state(self) -> np.ndarray:
        return self.data.qpos.copy()

    def clearance(self) -> float:
        return float(self._clear(jnp.asarray(self.data.sensordata[None], jnp.float32)))

    def wrist_inside(self) -> bool:
        return bool(self._inside(jnp.asarray(self.data.sensordata[None], jnp.float32)))

    def step(self, action) -> None:
        self.data.ctrl[:] = action
        self._set_wind()
        mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)  # sensors of the new state


__all__ = ["Task", "Plant", "ClosedLoopProblem", "StateRollout", "CurrentEstimate"]
