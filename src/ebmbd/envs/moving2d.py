"""The 2D task with moving obstacles and a drift: a closed-loop test of a planner.

The robot is the 2D task's (``ebmbd.envs.obstacles2d``): ξ_{t+1} = ξ_t +
step · sigmoid(0.1‖u‖) · u/‖u‖, u = y / ``action_scale``, with the authors' cost
J = Σ_{t<H-1} (‖ξ_{t+1} - ξ_r‖ + 0.1‖u_t‖) + 20‖ξ_H - ξ_r‖. The obstacles are
circles whose centres move at known constant velocities: circle i is at
c_i + v_i τ at control step τ (v_i = 0 for the static ones). A plan made at step
t₀ from the measured position checks its state j against the circles at τ = t₀ + j
(the model knows the velocities, so it predicts the obstacles exactly).

The plant (:class:`Plant`) differs from the model by a drift: every step adds a
constant displacement ``drift`` (unknown to the model) and Gaussian noise of std
``drift_noise``. Success: no state ever inside an obstacle (true positions, true
obstacle positions at the same step) and the final position within ``tolerance``
of the target.

:func:`scene` draws one scene per seed: the paper's grid of 48 circles with radius
``grid_radius`` (static), plus ``num_moving`` circles of radius ``moving_radius``
at uniform positions and headings with speeds in ``speed``, rejected while they
start within 0.5 of the start or pass within 0.5 of the target during the episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.envs.obstacles2d import GRID_X, GRID_Y
from ebmbd.problems import Evaluation

START = (-1.0, -2.0)
TARGET = (5.0, 3.0)


@dataclass(frozen=True, eq=False)
class Scene:
    """Obstacles and their motion: ``circles`` (M, 3) of (cx, cy, r) at τ = 0, ``velocity`` (M, 2)."""

    circles: np.ndarray
    velocity: np.ndarray
    start: np.ndarray
    target: np.ndarray
    step_size: float = 0.3
    action_scale: float = 5.0

    def centres(self, tau) -> np.ndarray:
        """Circle centres (M, 2) at control step ``tau``."""
        return self.circles[:, :2] + self.velocity * float(tau)

    def clearance(self, position, tau) -> float:
        """True signed distance of ``position`` (2,) to the nearest circle at step ``tau``."""
        d = np.linalg.norm(np.asarray(position, float) - self.centres(tau), axis=-1) - self.circles[:, 2]
        return float(np.min(d))


def scene(
    seed: int,
    *,
    grid_radius: float = 0.6,
    num_moving: int = 4,
    moving_radius: float = 0.6,
    speed: tuple[float, float] = (0.02, 0.05),
    duration: int = 120,
    start=START,
    target=TARGET,
) -> Scene:
    """A seeded scene: the static grid plus ``num_moving`` circles moving in straight lines."""
    rng = np.random.default_rng(int(seed))
    start, target = np.asarray(start, float), np.asarray(target, float)
    static = np.array([(x, y, grid_radius) for y in GRID_Y for x in GRID_X], float)
    moving, vel = [], []
    taus = np.arange(duration + 1)[:, None]
    while len(moving) < num_moving:
        c = rng.uniform((-4.0, -5.0), (8.0, 5.0))
        heading = rng.uniform(0, 2 * np.pi)
        v = rng.uniform(*speed) * np.array([np.cos(heading), np.sin(heading)])
        path = c + taus * v
        if np.linalg.norm(c - start) < moving_radius + 0.5:
            continue
        if np.min(np.linalg.norm(path - target, axis=-1)) < moving_radius + 0.5:
            continue
        moving.append((*c, moving_radius))
        vel.append(v)
    circles = np.concatenate([static, np.array(moving).reshape(-1, 3)])
    velocity = np.concatenate([np.zeros((static.shape[0], 2)), np.array(vel).reshape(-1, 2)])
    return Scene(circles, velocity, start, target)


@dataclass(frozen=True, eq=False)
class MovingCirclesProblem:
    """The planning problem from position ``x0`` at control step ``t0``.

    Traceable in every array field, so one compilation serves every replan and scene:
    ``x0`` (2,), ``t0`` scalar, ``circles`` (M, 3) at τ = 0, ``velocity`` (M, 2),
    ``target`` (2,). ``evaluate(decisions (N, H, 2))`` returns J (N,) and g (N, H + 1):
    entry j is the minimum over the circles (at τ = t0 + j) of the signed distance of
    state x_j, less the tightening δ_j = ``margin`` · min(1, j / ``margin_ramp``) at
    state j (δ_0 = 0: the measured state cannot be changed, and a drifted state gets
    ``margin_ramp`` steps to regain the margin).
    """

    x0: Any
    t0: Any
    circles: Any
    velocity: Any
    target: Any
    horizon: int
    step_size: float = 0.3
    action_scale: float = 5.0
    margin: float = 0.0
    margin_ramp: int = 1
    name: str = "moving2d"

    @property
    def decision_shape(self) -> tuple[int, int]:
        return (self.horizon, 2)

    def actions(self, decision):
        return decision / self.action_scale

    def _positions(self, decisions):
        """Positions x_1..x_H, (N, H) each, and ‖u_t‖ (N, H)."""
        u = self.actions(decisions)
        sq = jnp.sum(u * u, axis=-1)
        moving = sq > 0
        norm = jnp.sqrt(jnp.where(moving, sq, 1.0))
        gain = jnp.where(moving, self.step_size * jax.nn.sigmoid(0.1 * norm) / norm, 0.0)
        step = gain[..., None] * u
        pos = jnp.cumsum(step, axis=-2) + jnp.asarray(self.x0, decisions.dtype)
        return pos[..., 0], pos[..., 1], jnp.where(moving, norm, 0.0)

    def evaluate(self, decisions) -> Evaluation:
        dt = decisions.dtype
        px, py, unorm = self._positions(decisions)
        x0 = jnp.asarray(self.x0, dt)
        tgt = jnp.asarray(self.target, dt)
        dist = jnp.sqrt((px - tgt[0]) ** 2 + (py - tgt[1]) ** 2)
        cost = jnp.sum(dist[:, :-1], axis=-1) + 0.1 * jnp.sum(unorm[:, :-1], axis=-1) + 20.0 * dist[:, -1]
        tau = jnp.asarray(self.t0, dt) + jnp.arange(self.horizon + 1, dtype=dt)  # (H+1,)
        c = jnp.asarray(self.circles, dt)
        v = jnp.asarray(self.velocity, dt)
        cx = c[:, 0] + tau[:, None] * v[:, 0]  # (H+1, M)
        cy = c[:, 1] + tau[:, None] * v[:, 1]
        d2 = (px[..., None] - cx[1:]) ** 2 + (py[..., None] - cy[1:]) ** 2  # (N, H, M)
        g_path = jnp.min(jnp.sqrt(d2) - c[:, 2], axis=-1)  # (N, H)
        if self.margin > 0:
            j = jnp.arange(1, self.horizon + 1, dtype=dt)
            g_path = g_path - self.margin * jnp.minimum(1.0, j / self.margin_ramp)
        g0 = jnp.min(jnp.sqrt((x0[0] - cx[0]) ** 2 + (x0[1] - cy[0]) ** 2) - c[:, 2])
        g = jnp.concatenate([jnp.broadcast_to(g0, (g_path.shape[0], 1)), g_path], axis=-1)
        return Evaluation(cost, g)

    def outputs(self, decision):
        px, py, _ = self._positions(decision[None])
        x0 = jnp.asarray(self.x0, decision.dtype)
        states = jnp.concatenate([x0[None], jnp.stack([px[0], py[0]], axis=-1)])
        return {"actions": self.actions(decision), "states": states}


@dataclass(frozen=True, eq=False)
class Task:
    """The problem factory for :class:`ebmbd.mpc.Controller`.

    params = the measured position, the step, and the scene's obstacles and target as
    arrays, so scenes of the same number of circles share one compilation
    (``cache_key``). ``margin``, ``margin_ramp``: the constraint tightening of
    :class:`MovingCirclesProblem`.
    """

    scene: Scene
    horizon: int = 40
    margin: float = 0.0
    margin_ramp: int = 1

    @property
    def cache_key(self):
        s = self.scene
        return (self.horizon, s.step_size, s.action_scale, s.circles.shape, self.margin, self.margin_ramp)

    @property
    def decision_shape(self) -> tuple[int, int]:
        return (self.horizon, 2)

    def params(self, measurement, t):
        f = np.float32
        return {
            "x0": np.asarray(measurement, f),
            "t0": f(t),
            "circles": self.scene.circles.astype(f),
            "velocity": self.scene.velocity.astype(f),
            "target": self.scene.target.astype(f),
        }

    def problem(self, params) -> MovingCirclesProblem:
        return MovingCirclesProblem(
            horizon=self.horizon,
            step_size=self.scene.step_size,
            action_scale=self.scene.action_scale,
            margin=self.margin,
            margin_ramp=self.margin_ramp,
            **params,
        )

    def action(self, row) -> np.ndarray:
        return np.asarray(row, np.float64) / self.scene.action_scale


class Plant:
    """The true world: the robot with a drift, the obstacles on their paths.

    Args:
        scene: the obstacles.
        drift: constant displacement added every step (2,), unknown to the model.
        drift_noise: std of the Gaussian displacement noise added every step.
        seed: seed of the noise.
    """

    dt = 1.0  # one control step; the 2D task has no physical time unit

    def __init__(self, scene: Scene, drift=(0.0, 0.0), drift_noise: float = 0.0, seed: int = 0):
        self.scene = scene
        self.drift = np.asarray(drift, float)
        self.drift_noise = float(drift_noise)
        self.rng = np.random.default_rng(int(seed) + 7919)
        self.x = scene.start.astype(float).copy()
        self.t = 0

    def measure(self) -> np.ndarray:
        return self.x.copy()

    def state(self) -> np.ndarray:
        return self.x.copy()

    def clearance(self) -> float:
        return self.scene.clearance(self.x, self.t)

    def step(self, action) -> None:
        u = np.asarray(action, float)
        norm = float(np.linalg.norm(u))
        move = 0.0 if norm == 0 else self.scene.step_size / (1.0 + np.exp(-0.1 * norm)) * u / norm
        self.x = self.x + move + self.drift + self.drift_noise * self.rng.standard_normal(2)
        self.t += 1


def random_drift(seed: int, magnitude: float) -> np.ndarray:
    """A drift of ``magnitude`` per step in a seeded uniform direction."""
    a = np.random.default_rng(int(seed) + 104729).uniform(0, 2 * np.pi)
    return magnitude * np.array([np.cos(a), np.sin(a)])


__all__ = ["Scene", "scene", "MovingCirclesProblem", "Task", "Plant", "random_drift", "START", "TARGET"]
