"""Time-varying LQR tracking of a planned trajectory on a MuJoCo model.

A sampling planner returns an open-loop action sequence u_0..u_{H-1}. Executed blind on a
world that is not the model (a current, thrust errors), the state leaves the plan within
a second, and a plan that clears a wall by millimetres collides. Tube MPC adds an
*ancillary* feedback law that keeps the real state near the plan's nominal states
x̄_0..x̄_H between replans:

    u_k = clip(ū_k - K_k (x_k ⊖ x̄_k), ctrlrange),

with x ⊖ x̄ the deviation in the tangent space (``mj_differentiatePos`` for the positions,
so free joints' quaternions are handled; velocities subtracted). The gains K_k come from
the discrete Riccati recursion of the time-varying linearisation
δx_{k+1} = A_k δx_k + B_k δu_k along the nominal (``mjd_transitionFD``, centred finite
differences of one ``mj_step``), with the stage cost δxᵀ Q δx + δuᵀ R δu. After the last
action the law holds the last nominal configuration at rest (zero velocity, zero action)
with the stationary gain of the linearisation there (the Riccati recursion iterated to
convergence), and the recursion along the plan starts from that stationary cost-to-go.

This is the textbook ancillary controller of tube MPC, not a result of the paper: the
planner still decides where to go and the shield still decides which plan runs; the
feedback only keeps the executed state near the plan the model found feasible.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True, eq=False)
class Tracking:
    """The nominal trajectory of one plan and its time-varying gains.

    Attributes:
        qpos: x̄'s configurations, (H+1, nq). qvel: x̄'s velocities, (H+1, nv).
        actions: ū, (H, nu). gains: K_k, (H, nu, 2 nv). hold_gain: K after the plan, (nu, 2 nv).
        ctrl_low, ctrl_high: (nu,) the actuators' range the action is clipped to.
    """

    model: mujoco.MjModel
    qpos: np.ndarray
    qvel: np.ndarray
    actions: np.ndarray
    gains: np.ndarray
    hold_gain: np.ndarray
    ctrl_low: np.ndarray
    ctrl_high: np.ndarray

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[0])

    def deviation(self, k: int, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """x ⊖ x̄_k, (2 nv,): x̄_k for k <= H, the last configuration at rest after it."""
        m, j = self.model, min(int(k), self.horizon)
        out = np.zeros(2 * m.nv)
        mujoco.mj_differentiatePos(m, out[: m.nv], 1.0, self.qpos[j], np.asarray(qpos, np.float64))
        ref_v = self.qvel[j] if k < self.horizon else np.zeros(m.nv)
        out[m.nv :] = np.asarray(qvel, np.float64) - ref_v
        return out

    def action(self, k: int, measurement: tuple) -> np.ndarray:
        """u_k for the measurement (qpos, qvel) at row k of the plan (k >= H: hold)."""
        qpos, qvel = measurement
        if k < self.horizon:
            u, gain = self.actions[k], self.gains[k]
        else:
            u, gain = np.zeros_like(self.actions[0]), self.hold_gain
        return np.clip(u - gain @ self.deviation(k, qpos, qvel), self.ctrl_low, self.ctrl_high)


def _linearise(model: mujoco.MjModel, data: mujoco.MjData, eps: float) -> tuple[np.ndarray, np.ndarray]:
    n = 2 * model.nv + model.na
    a, b = np.zeros((n, n)), np.zeros((n, model.nu))
    mujoco.mjd_transitionFD(model, data, eps, True, a, b, None, None)
    return a, b


def _riccati_step(a, b, p, q, r):
    gain = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return gain, q + a.T @ p @ (a - b @ gain)


def tvlqr(
    model: mujoco.MjModel,
    state: np.ndarray,
    actions: np.ndarray,
    q_diag: np.ndarray,
    r_diag: np.ndarray,
    eps: float = 1e-6,
    hold_iterations: int = 300,
) -> Tracking:
    """The :class:`Tracking` of ``actions`` (H, nu) from the full physics ``state`` on ``model``.

    Args:
        model: the model the plan was made in (its ``opt.wind`` and every other option as
            the planner used them).
        state: the plan's initial full physics state (``mjSTATE_FULLPHYSICS``).
        actions: the physical actions ū_0..ū_{H-1}, (H, nu).
        q_diag: Q's diagonal, (2 nv,): weights of the position (tangent) and velocity deviations.
        r_diag: R's diagonal, (nu,).
        eps: finite-difference step of ``mjd_transitionFD``.
        hold_iterations: Riccati iterations of the hold gain after the plan.
    """
    if model.na:
        raise ValueError("tvlqr supports models without actuator activations (model.na == 0)")
    actions = np.asarray(actions, np.float64)
    if actions.ndim != 2 or actions.shape[1] != model.nu:
        raise ValueError(f"actions must have shape (H, {model.nu}), got {actions.shape}")
    q = np.diag(np.asarray(q_diag, np.float64))
    r = np.diag(np.asarray(r_diag, np.float64))
    if q.shape != (2 * model.nv, 2 * model.nv) or r.shape != (model.nu, model.nu):
        raise ValueError(f"q_diag must have {2 * model.nv} entries and r_diag {model.nu}")
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, np.asarray(state, np.float64), _SPEC)
    mujoco.mj_forward(model, data)
    qpos, qvel, lin = [data.qpos.copy()], [data.qvel.copy()], []
    for u in actions:
        data.ctrl[:] = u
        lin.append(_linearise(model, data, eps))
        mujoco.mj_step(model, data)
        qpos.append(data.qpos.copy())
        qvel.append(data.qvel.copy())
    # the hold: the last configuration at rest, zero action
    data.qvel[:] = 0.0
    data.ctrl[:] = 0.0
    mujoco.mj_forward(model, data)
    a_h, b_h = _linearise(model, data, eps)
    p = q
    for _ in range(hold_iterations):
        hold_gain, p = _riccati_step(a_h, b_h, p, q, r)
    gains = np.zeros((len(actions), model.nu, 2 * model.nv))
    for k in reversed(range(len(actions))):
        gains[k], p = _riccati_step(*lin[k], p, q, r)
    low, high = model.actuator_ctrlrange[:, 0].copy(), model.actuator_ctrlrange[:, 1].copy()
    limited = model.actuator_ctrllimited.astype(bool)
    low[~limited], high[~limited] = -np.inf, np.inf
    return Tracking(model, np.array(qpos), np.array(qvel), actions, gains, hold_gain, low, high)


__all__ = ["Tracking", "tvlqr"]
