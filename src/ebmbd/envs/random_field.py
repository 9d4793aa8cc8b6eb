"""Randomly generated obstacle fields for the 2D task, with point-mass or unicycle dynamics.

A field is ``num_circles`` circles (default 30) with centres uniform in a box around
the start-target segment and radii uniform in ``radius_range``, drawn from a NumPy
generator seeded by ``seed``. Circles that come within ``clearance`` of the start or
the target are redrawn, and a field whose free space does not connect start and
target (checked by a breadth-first search on a 0.05-resolution grid, with the
robot's clearance) is redrawn with the next draw of the same generator, so every
field has a feasible path. Same cost as :mod:`ebmbd.envs.obstacles2d`.

Dynamics:

* ``"point"``: the paper's sigmoid point mass (:func:`ebmbd.envs.obstacles2d.step_length`).
* ``"unicycle"``: state (x, y, θ), actions (speed, turn rate) squashed by tanh:
  v = v_max tanh(u₀), ω = ω_max tanh(u₁); x' = x + v cos θ, y' = y + v sin θ,
  θ' = θ + ω (unit time step). θ₀ points from start to target.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from ebmbd.envs import obstacles2d
from ebmbd.envs.circle_nlp import CircleFieldNLP
from ebmbd.problems import TrajectoryProblem

BOX_MARGIN = 3.0


def random_circles(
    seed: int,
    num_circles: int = 30,
    radius_range: tuple[float, float] = (0.3, 1.0),
    start: Sequence[float] = (-1.0, -2.0),
    target: Sequence[float] = (5.0, 3.0),
    clearance: float = 0.3,
    max_draws: int = 100,
) -> np.ndarray:
    """(num_circles, 3) rows of (cx, cy, r) for ``seed``; start and target kept clear, path guaranteed."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(num_circles, bool) or not isinstance(num_circles, int | np.integer) or num_circles <= 0:
        raise ValueError(f"num_circles must be a positive integer, got {num_circles!r}")
    lo_r, hi_r = (float(v) for v in radius_range)
    if not 0 < lo_r <= hi_r:
        raise ValueError(f"radius_range must be (low, high) with 0 < low <= high, got {radius_range}")
    if not clearance >= 0:
        raise ValueError(f"clearance must be >= 0, got {clearance}")
    start, target = np.asarray(start, float), np.asarray(target, float)
    lo = np.minimum(start, target) - BOX_MARGIN
    hi = np.maximum(start, target) + BOX_MARGIN
    rng = np.random.default_rng(int(seed))
    for _ in range(max_draws):
        rows = []
        while len(rows) < num_circles:
            c = rng.uniform(lo, hi)
            r = rng.uniform(lo_r, hi_r)
            if min(np.linalg.norm(c - start), np.linalg.norm(c - target)) >= r + clearance:
                rows.append((c[0], c[1], r))
        circles = np.array(rows)
        if _connected(circles, start, target, lo, hi, clearance):
            return circles
    raise ValueError(f"no connected field in {max_draws} draws for seed {seed}; use fewer or smaller circles")


def _connected(circles, start, target, lo, hi, clearance, res: float = 0.05) -> bool:
    """Whether free space (distance > clearance/2 from every circle) links start and target."""
    pad = 1.0
    xs = np.arange(lo[0] - pad, hi[0] + pad, res)
    ys = np.arange(lo[1] - pad, hi[1] + pad, res)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    d = np.full(gx.shape, np.inf)
    for cx, cy, r in circles:
        d = np.minimum(d, np.hypot(gx - cx, gy - cy) - r)
    free = d > clearance / 2

    return grid_path_exists(free, xs, ys, res, start, target)


def grid_path_exists(free: np.ndarray, xs: np.ndarray, ys: np.ndarray, res: float, start, target) -> bool:
    """Breadth-first search on the grid ``free`` (len(xs), len(ys)) of spacing ``res``: whether
    4-connected free cells link the cells of ``start`` and ``target``."""

    def cell(p):
        return int(round((p[0] - xs[0]) / res)), int(round((p[1] - ys[0]) / res))

    s, t = cell(start), cell(target)
    if not (free[s] and free[t]):
        return False
    seen = np.zeros_like(free)
    seen[s] = True
    queue = deque([s])
    while queue:
        i, j = queue.popleft()
        if (i, j) == t:
            return True
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                queue.append((a, b))
    return False


def unicycle_problem(
    circles: np.ndarray,
    start: Sequence[float] = (-1.0, -2.0),
    target: Sequence[float] = (5.0, 3.0),
    horizon: int = 70,
    v_max: float = 0.3,
    omega_max: float = 1.0,
    action_scale: float = 5.0,
    vector_constraint: bool = False,
) -> TrajectoryProblem:
    """Unicycle on a circle field: state (x, y, θ), actions (speed, turn rate), cost as the 2D task."""
    circles = np.asarray(circles, dtype=np.float64)
    if circles.ndim != 2 or circles.shape[1] != 3 or circles.shape[0] == 0:
        raise ValueError(f"circles must be a non-empty (M, 3) array of (cx, cy, r), got {circles.shape}")
    if not (v_max > 0 and omega_max > 0):
        raise ValueError(f"v_max and omega_max must be positive, got {v_max}, {omega_max}")
    start, target_arr = np.asarray(start, float), np.asarray(target, float)
    heading = float(np.arctan2(*(target_arr - start)[::-1]))
    dist = obstacles2d.circle_distance(jnp.asarray(circles, jnp.float32), vector=bool(vector_constraint))

    def dynamics(x, u):
        v = v_max * jnp.tanh(u[0])
        w = omega_max * jnp.tanh(u[1])
        return jnp.stack([x[0] + v * jnp.cos(x[2]), x[1] + v * jnp.sin(x[2]), x[2] + w])

    stage_cost, terminal_cost, trajectory_cost = obstacles2d.authors_costs(target_arr)

    return TrajectoryProblem(
        dynamics=dynamics,
        stage_cost=stage_cost,
        terminal_cost=terminal_cost,
        constraint=lambda x: dist(x[:2]),
        x0=np.array([start[0], start[1], heading]),
        horizon=horizon,
        action_dim=2,
        action_scale=action_scale,
        trajectory_cost=trajectory_cost,
        name="unicycle",
        info={
            "circles": circles,
            "start": start,
            "target": target_arr,
            "radius": None,
            "nlp": CircleFieldNLP(circles, start, target_arr, "unicycle", float(v_max), float(omega_max)),
        },
    )


def problem(
    seed: int = 0,
    num_circles: int = 30,
    radius_range: tuple[float, float] = (0.3, 1.0),
    dynamics: str = "point",
    start: Sequence[float] = (-1.0, -2.0),
    target: Sequence[float] = (5.0, 3.0),
    horizon: int = 70,
    vector_constraint: bool = False,
) -> TrajectoryProblem:
    """A random field of ``num_circles`` circles for ``seed``, with ``dynamics`` "point" or "unicycle"."""
    circles = random_circles(seed, num_circles, radius_range, start, target)
    if dynamics == "point":
        p = obstacles2d.problem(
            circles=circles, start=start, target=target, horizon=horizon, vector_constraint=vector_constraint
        )
    elif dynamics == "unicycle":
        p = unicycle_problem(circles, start, target, horizon, vector_constraint=vector_constraint)
    else:
        raise ValueError(f"dynamics must be 'point' or 'unicycle', got {dynamics!r}")
    p.info["field_seed"] = int(seed)
    return p


def methods() -> dict:
    """EB-MBD with the adaptive barrier and the paper's fixed one, at Table I sizes."""
    from ebmbd import presets

    return {n: presets.method(n, **presets.TABLE1_BUDGET) for n in ("mbd", "eb-mbd", "eb-mbd-adaptive")}
