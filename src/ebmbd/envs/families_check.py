"""Independent NumPy (float64) recomputation of a plan's feasibility for the task families.

Nothing here imports JAX or calls the families' JAX evaluators: the dynamics are
re-implemented from their definitions (see :mod:`ebmbd.envs.families`), the rollout
is a plain Python loop in float64 from the returned physical actions, and the box
distance uses the clamp form (closest point of the box in its own frame) instead of
the evaluator's max form. A plan is feasible here when every state x_0..x_H is at
signed distance >= -``tolerance`` from every obstacle (``tolerance`` = 1e-4 absorbs
the float32 rounding of the solver's own evaluation, whose margins are computed in
float32; it is in the task's length units, before any constraint scaling).
"""

from __future__ import annotations

import math

import numpy as np

TOLERANCE = 1e-4


def _sigmoid(z: float) -> float:
    return 1.0 / (1.0 + math.exp(-z))


def rollout(dynamics: str, x0: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """States (H+1, n) in float64 from physical actions (H, 2)."""
    x = np.array(x0, dtype=np.float64)
    out = [x.copy()]
    for u in np.asarray(actions, dtype=np.float64):
        if dynamics == "point":
            n = math.hypot(u[0], u[1])
            x = x + (0.3 * _sigmoid(0.1 * n) * u / n if n > 0 else 0.0)
        elif dynamics == "unicycle":
            v, w = 0.3 * math.tanh(u[0]), 0.5 * math.tanh(u[1])
            x = np.array([x[0] + v * math.cos(x[2]), x[1] + v * math.sin(x[2]), x[2] + w])
        elif dynamics == "double-integrator":
            vel = x[2:] + 0.06 * np.tanh(u)
            speed = math.hypot(vel[0], vel[1])
            if speed > 0.3:
                vel = vel * (0.3 / speed)
            x = np.concatenate([x[:2] + vel, vel])
        elif dynamics == "bicycle":
            v, delta = 0.3 * math.tanh(u[0]), 0.5 * math.tanh(u[1])
            th = x[2] + v * math.tan(delta) / 0.5
            x = np.array([x[0] + v * math.cos(th), x[1] + v * math.sin(th), th])
        else:
            raise ValueError(f"unknown dynamics {dynamics!r}")
        out.append(x.copy())
    return np.array(out)


def box_distance(points: np.ndarray, box) -> np.ndarray:
    """Signed distance of ``points`` (T, 2) to one rotated box (cx, cy, hx, hy, angle), clamp form."""
    cx, cy, hx, hy, a = box
    c, s = math.cos(a), math.sin(a)
    rel = points - (cx, cy)
    q = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], -1)
    half = np.array([hx, hy])
    closest = np.clip(q, -half, half)
    outside = np.linalg.norm(q - closest, axis=-1)
    inside = np.min(half - np.abs(q), axis=-1)
    return np.where(outside > 0, outside, -inside)


def margin_2d(task, actions: np.ndarray) -> float:
    """min over states x_0..x_H and obstacles of the signed distance (length units)."""
    x0 = np.zeros(len(np.asarray(task.problem.x0)))
    x0[:] = np.asarray(task.problem.x0, dtype=np.float64)
    x0[:2] = task.start  # the float64 start, not the float32 copy
    states = rollout(task.dynamics, x0, actions)
    p = states[:, :2]
    m = math.inf
    for cx, cy, r in np.asarray(task.circles).reshape(-1, 3):
        m = min(m, float(np.min(np.hypot(p[:, 0] - cx, p[:, 1] - cy) - r)))
    for box in np.asarray(task.boxes).reshape(-1, 5):
        m = min(m, float(np.min(box_distance(p, box))))
    return m


def final_distance(task, actions: np.ndarray) -> float:
    """‖p_H - p_r‖ of the float64 rollout."""
    x0 = np.asarray(task.problem.x0, dtype=np.float64).copy()
    x0[:2] = task.start
    states = rollout(task.dynamics, x0, actions)
    return float(np.linalg.norm(states[-1, :2] - task.target))


def margin_blackbox(task, x: np.ndarray) -> float:
    """min over the black-box constraint entries (unscaled) at ``x``."""
    x = np.asarray(x, dtype=np.float64)
    bb = task.blackbox
    d = [float(np.linalg.norm(x - b[:-1]) - b[-1]) for b in bb["balls"]]
    return min(min(d), bb["outer"] - float(np.linalg.norm(x)))


def feasible(task, result: dict, tolerance: float = TOLERANCE) -> tuple[bool, float]:
    """(feasible by this recomputation, its margin) for a suite result dict."""
    m = margin_2d(task, result["actions"]) if task.kind == "2d" else margin_blackbox(task, result["x"])
    return bool(m >= -tolerance), m
