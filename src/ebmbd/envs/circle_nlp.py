"""CasADi transcription of the circle-field tasks, for :class:`ebmbd.DirectNLP`.

The 2D task (:mod:`ebmbd.envs.obstacles2d`) and the random fields
(:mod:`ebmbd.envs.random_field`, point or unicycle) attach a
:class:`CircleFieldNLP` to ``problem.info["nlp"]``; ``DirectNLP`` builds the
IPOPT problem from it and knows nothing else about the task.

Decision variables: the states ξ_0..ξ_H (ξ_0 fixed by ``DirectNLP``) and the
controls of every step. Constraints: the dynamics at every step and
‖ξ_t - c_j‖² >= (r_j + ``SAFETY``)² for every state t = 1..H and circle j (the
squared form of the signed-distance constraint: the same feasible set, smooth).
Objective: the task's cost J = Σ_{t=1}^{H-1} (‖ξ_t - ξ_r‖ + 0.1‖u_{t-1}‖) + 20‖ξ_H - ξ_r‖.

Dynamics:

* exact, point: ξ' = ξ + 0.3·sigmoid(0.1‖u‖)·u/‖u‖, whose step length jumps from 0
  to 0.15 at u = 0; ‖u‖ is smoothed as sqrt(‖u‖² + 1e-8). IPOPT often fails on it.
* exact, unicycle: (x, y, θ)' = (x + v cos θ, y + v sin θ, θ + ω) with
  v = 0.3·tanh(u_0), ω = ω_max·tanh(u_1).
* ``"single_integrator"`` (point only): the smooth relaxation ξ' = ξ + v with
  ‖v‖² <= (0.3·0.999)² and objective Σ‖ξ_t - ξ_r‖ + 20‖ξ_H - ξ_r‖ (the control
  term has no smooth counterpart in v and is dropped). The solution is mapped back
  to the task's actions by inverting the step law: u = 10·logit(‖v‖/0.3)·v/‖v‖
  where ‖v‖ >= 0.15, u = 0 where ‖v‖ < 0.075, and a 0.15 step otherwise, so the
  reported trajectory is what the real dynamics do with those actions.

Straight initial guess: the line from start to target, perturbed by N(0, 0.05²) per
state with the seed, so seeds differ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

#: The NLP keeps 1e-3 off each circle, so an active constraint still reads as
#: feasible after the float32 re-evaluation (a documented deviation).
SAFETY = 1e-3
_EPS = 1e-8


@dataclass(frozen=True, eq=False)
class CircleFieldNLP:
    """The IPOPT model of a circle-field task.

    Attributes:
        circles: (M, 3) rows of (cx, cy, r).
        target: ξ_r, (2,).
        dynamics: ``"point"`` (the paper's sigmoid step law) or ``"unicycle"``.
        step_size: the longest step (0.3 in the paper).
        omega_max: the unicycle's largest turn per step (rad).
    """

    circles: np.ndarray
    start: np.ndarray
    target: np.ndarray
    dynamics: Literal["point", "unicycle"] = "point"
    step_size: float = 0.3
    omega_max: float = 1.0

    @property
    def relaxations(self) -> tuple[str, ...]:
        """Relaxed dynamics this model offers besides ``"exact"``."""
        return ("single_integrator",) if self.dynamics == "point" else ()

    def build(self, opti: Any, X: Any, U: Any, relaxation: str = "exact") -> Any:
        """Add dynamics, control and obstacle constraints to ``opti``; return the objective.

        ``X`` is the (n, H+1) state variable and ``U`` the (m, H) control variable.
        """
        import casadi as ca

        def nrm(v):
            return ca.sqrt(ca.sumsqr(v) + _EPS)

        relax = relaxation == "single_integrator"
        H = U.shape[1]
        for t in range(H):
            x, u = X[:, t], U[:, t]
            if relax:
                nxt = x + u
                opti.subject_to(ca.sumsqr(u) <= (self.step_size * 0.999) ** 2)
            elif self.dynamics == "unicycle":
                v = self.step_size * ca.tanh(u[0])
                w = self.omega_max * ca.tanh(u[1])
                nxt = ca.vertcat(x[0] + v * ca.cos(x[2]), x[1] + v * ca.sin(x[2]), x[2] + w)
            else:
                un = nrm(u)
                nxt = x + self.step_size / (1 + ca.exp(-0.1 * un)) * u / un
            opti.subject_to(X[:, t + 1] == nxt)
        for cx, cy, r in np.asarray(self.circles, float):
            d2 = (X[0, 1:] - cx) ** 2 + (X[1, 1:] - cy) ** 2
            opti.subject_to(d2 >= (r + SAFETY) ** 2)
        tgt = ca.DM(np.asarray(self.target, float))
        J = 0
        for t in range(1, H):
            J += nrm(X[:2, t] - tgt)
            if not relax:
                J += 0.1 * nrm(U[:, t - 1])
        J += 20 * nrm(X[:2, H] - tgt)
        return J

    def initial_guess(
        self, x0: np.ndarray, horizon: int, seed: int, relaxation: str = "exact"
    ) -> tuple[np.ndarray, np.ndarray]:
        """The straight-line guess: (states (H+1, n), controls (H, m))."""
        start, target = np.asarray(self.start, float), np.asarray(self.target, float)
        H, step = horizon, self.step_size
        rng = np.random.default_rng(seed)
        delta = target - start
        n_reach = min(H, int(np.ceil(np.linalg.norm(delta) / (0.9 * step * 0.9))))
        frac = np.minimum(np.arange(H + 1) / max(n_reach, 1), 1.0)
        pos = start + frac[:, None] * delta
        pos[1:] += rng.normal(0.0, 0.05, pos[1:].shape)
        steps = np.diff(pos, axis=0)
        if self.dynamics == "unicycle":
            heading = np.unwrap(np.arctan2(steps[:, 1], steps[:, 0]))
            theta = np.concatenate([[float(x0[2])], heading])
            states = np.column_stack([pos, theta])
            v = np.clip(np.linalg.norm(steps, axis=1) / step, 0, 0.95)
            w = np.clip(np.diff(theta) / self.omega_max, -0.95, 0.95)
            return states, np.column_stack([np.arctanh(v), np.arctanh(w)])
        if relaxation == "single_integrator":
            return pos, steps
        return pos, self.invert_steps(steps)

    def controls_from(self, states: np.ndarray, actions: np.ndarray, relaxation: str = "exact") -> np.ndarray:
        """The NLP controls (H, m) of a trajectory given as task states and actions."""
        return np.diff(states, axis=0) if relaxation == "single_integrator" else actions

    def actions_from(self, controls: np.ndarray, relaxation: str = "exact") -> np.ndarray:
        """The task's actions (H, m) for the NLP's controls."""
        return self.invert_steps(controls) if relaxation == "single_integrator" else controls

    def invert_steps(self, steps: np.ndarray) -> np.ndarray:
        """Actions u (H, 2) whose sigmoid steps reproduce ``steps`` (H, 2) as closely as the law allows."""
        step = self.step_size
        length = np.linalg.norm(steps, axis=1)
        frac = np.clip(length / step, 0.5, 0.999)
        norm_u = 10.0 * np.log(frac / (1 - frac))  # sigmoid(0.1‖u‖) = frac
        direction = np.where(length[:, None] > 0, steps / np.where(length > 0, length, 1.0)[:, None], 0.0)
        u = direction * norm_u[:, None]
        u[length < 0.25 * step] = 0.0
        mid = (length >= 0.25 * step) & (length < 0.5 * step)
        u[mid] = direction[mid] * 1e-3
        return u


__all__ = ["CircleFieldNLP", "SAFETY"]
