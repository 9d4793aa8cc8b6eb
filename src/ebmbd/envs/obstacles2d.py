"""The paper's 2D obstacle-avoidance task (§V-A).

Dynamics ξ_{t+1} = ξ_t + step · sigmoid(0.1‖u‖) · u/‖u‖ (u = 0: no motion),
step = 0.3. Cost, exactly as the authors compute it:

    J = Σ_{t=0}^{H-2} (‖ξ_{t+1} - ξ_r‖ + 0.1‖u_t‖) + 20‖ξ_H - ξ_r‖,

i.e. the stage cost is evaluated on the state *after* each action and summed
over the first H-1 actions, then the terminal cost on ξ_H. g is the signed
distance to the nearest circle, checked at every state ξ_0..ξ_H. Deviation
from the authors' code: they skip ξ_H in the constraint; we check it, so a
"feasible" trajectory here is collision-free end to end.

Decision variables are scaled: u = y / 5 (``action_scale``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.envs.circle_nlp import CircleFieldNLP
from ebmbd.problems import Evaluation, TrajectoryProblem

GRID_X = tuple(float(x) for x in range(-6, 9, 2))
GRID_Y = tuple(float(y) for y in range(-6, 5, 2))


def grid_circles(radius: float = 0.8) -> np.ndarray:
    """The paper's 48 circles, (48, 3) rows of (cx, cy, r), on x ∈ {-6..8}, y ∈ {-6..4}."""
    return np.array([(x, y, radius) for y in GRID_Y for x in GRID_X], dtype=np.float64)


def step_length(u: jnp.ndarray, step_size: float) -> jnp.ndarray:
    """Displacement step·sigmoid(0.1‖u‖)·u/‖u‖, with a NaN-free gradient at u = 0."""
    sq = jnp.sum(u * u)
    nonzero = sq > 0
    norm = jnp.sqrt(jnp.where(nonzero, sq, 1.0))
    direction = jnp.where(nonzero, u / norm, 0.0)
    return step_size * jax.nn.sigmoid(0.1 * jnp.where(nonzero, norm, 0.0)) * direction


def _norm(v):
    """‖v‖ with a finite gradient at 0."""
    sq = jnp.sum(v * v)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def authors_costs(target: Sequence[float], position_dims: int = 2):
    """(stage_cost, terminal_cost, trajectory_cost) of the 2D task, as the authors compute J.

    ℓ(x, u) = ‖p - ξ_r‖ + 0.1‖u‖, ℓ_T(x) = 20‖p - ξ_r‖ with p = x[:position_dims], and
    J = Σ_{t=0}^{H-2} ℓ(x_{t+1}, u_t) + ℓ_T(x_H) (see the module docstring).
    """
    tgt = jnp.asarray(np.asarray(target, dtype=np.float64), jnp.float32)

    def stage_cost(x, u):
        return _norm(x[:position_dims] - tgt) + 0.1 * _norm(u)

    def terminal_cost(x):
        return 20.0 * _norm(x[:position_dims] - tgt)

    def trajectory_cost(states, actions):
        stage = jax.vmap(stage_cost)(states[1:-1], actions[:-1])
        return jnp.sum(stage) + terminal_cost(states[-1])

    return stage_cost, terminal_cost, trajectory_cost


def circle_distance(circles: jnp.ndarray, vector: bool = False):
    """Signed distance to the nearest circle; ``circles`` is (M, 3) of (cx, cy, r).

    With ``vector=True`` the constraint returns every circle's signed distance, (M,),
    so barriers can aggregate the entries (min or sum of logs).
    """
    cx, cy, r = circles[:, 0], circles[:, 1], circles[:, 2]

    def g(x):
        d = jnp.sqrt((x[0] - cx) ** 2 + (x[1] - cy) ** 2) - r
        return d if vector else jnp.min(d)

    return g


@dataclass(frozen=True)
class SDFGrid:
    """A signed-distance map sampled on a regular grid, queried by bilinear interpolation.

    ``lower_bound(x, y)`` returns interp(x, y) - h/√2, which never exceeds the
    true signed distance: for a 1-Lipschitz SDF f and bilinear weights w_i on
    the cell corners c_i, |f(p) - Σ w_i f(c_i)| <= Σ w_i ‖p - c_i‖
    <= (Σ w_i ‖p - c_i‖²)^½ = h (a(1-a) + b(1-b))^½ <= h/√2. So a state that is
    feasible on the grid is feasible for the true geometry, and the reported
    margin is a certified lower bound, at most √2·h below the truth inside the grid.
    Outside the grid, every obstacle is at least ``clearance`` away (the grid
    covers the obstacles' bounding box grown by it), so the bound there is
    ``clearance`` plus the distance to the grid.

    Build it with :meth:`from_circles`. ``values`` has shape (ny, nx).
    """

    values: np.ndarray
    x_min: float
    y_min: float
    resolution: float
    clearance: float

    @classmethod
    def from_circles(cls, circles: np.ndarray, resolution: float, clearance: float = 1.0) -> SDFGrid:
        if not resolution > 0:
            raise ValueError(f"sdf_resolution must be positive, got {resolution}")
        lo = (circles[:, :2] - circles[:, 2:3]).min(axis=0) - clearance
        hi = (circles[:, :2] + circles[:, 2:3]).max(axis=0) + clearance
        n = np.ceil((hi - lo) / resolution).astype(int) + 1
        if n.prod() > 2e7:
            raise ValueError(f"sdf_resolution {resolution} gives a {n[0]}x{n[1]} grid; use a coarser one")
        xs = lo[0] + resolution * np.arange(n[0])
        ys = lo[1] + resolution * np.arange(n[1])
        gx, gy = np.meshgrid(xs, ys)  # (ny, nx)
        d = np.full(gx.shape, np.inf)
        for cx, cy, r in circles:  # float64, exact at the nodes
            d = np.minimum(d, np.hypot(gx - cx, gy - cy) - r)
        return cls(d, float(lo[0]), float(lo[1]), float(resolution), float(clearance))

    def lower_bound(self, x: jnp.ndarray, y: jnp.ndarray) -> jnp.ndarray:
        """Certified lower bound of the signed distance at points (x, y) of any shape."""
        ny, nx = self.values.shape
        h = self.resolution
        table = jnp.asarray(self.values.reshape(-1), x.dtype)
        fx = (x - self.x_min) / h
        fy = (y - self.y_min) / h
        inside = (fx >= 0) & (fx <= nx - 1) & (fy >= 0) & (fy <= ny - 1)
        i = jnp.clip(jnp.floor(fx), 0, nx - 2).astype(jnp.int32)
        j = jnp.clip(jnp.floor(fy), 0, ny - 2).astype(jnp.int32)
        a = jnp.clip(fx - i, 0.0, 1.0)
        b = jnp.clip(fy - j, 0.0, 1.0)
        k = j * nx + i
        v00, v01 = table[k], table[k + 1]
        v10, v11 = table[k + nx], table[k + nx + 1]
        interp = (1 - b) * ((1 - a) * v00 + a * v01) + b * ((1 - a) * v10 + a * v11)
        inner = interp - h / np.sqrt(2.0)
        ox = jnp.maximum(jnp.maximum(-fx, fx - (nx - 1)), 0.0) * h
        oy = jnp.maximum(jnp.maximum(-fy, fy - (ny - 1)), 0.0) * h
        outer = self.clearance + jnp.sqrt(ox * ox + oy * oy)
        return jnp.where(inside, inner, outer)


@dataclass(frozen=True, eq=False)
class CircleFieldProblem(TrajectoryProblem):
    """The 2D task with a closed-form batch evaluator.

    ``evaluate`` computes exactly what ``TrajectoryProblem.evaluate`` computes
    from the same callables (a test checks they agree), but laid out for XLA:
    the additive dynamics are a prefix sum (one matmul) instead of a sequential scan,
    x and y are separate (N, H) arrays, and the square root of each circle's
    distance is taken after the minimum over time (√ is monotone, so
    min_t √d²_t = √(min_t d²_t) holds exactly), which turns (N, H+1, M)
    square roots into (N, M). On a lattice map (equal circles on an evenly spaced
    full grid, like the paper's) the nearest circle of each state is found in O(1)
    by rounding each coordinate, which is exact, so the cost does not grow with
    the number of circles.
    """

    # Without YNNPACK fusions XLA fuses each reduction here with the elementwise code that
    # feeds it instead of writing that code's output to memory first (benchmarks/run.py,
    # Table I batch: 0.053 -> 0.047 s per trajectory). Generic scan evaluators run faster
    # with them, so this is per problem (ebmbd._devices.compiler_options).
    compiler_options = {"xla_cpu_experimental_ynn_fusion_type": ""}

    def positions(self, decisions: jnp.ndarray):
        """The rollout: states x_1..x_H as (N, H) arrays ``px, py``, and ‖u_t‖ as ``unorm`` (N, H)."""
        step = self.info["step_size"]
        u = self.actions(decisions)
        ux, uy = u[..., 0], u[..., 1]
        sq = ux * ux + uy * uy
        moving = sq > 0
        norm = jnp.sqrt(jnp.where(moving, sq, 1.0))
        gain = jnp.where(moving, step * jax.nn.sigmoid(0.1 * norm) / norm, 0.0)
        x0 = self.x0.astype(decisions.dtype)
        horizon = ux.shape[-1]
        # prefix sums as one matmul with an upper-triangular ones matrix: on the CPU this is
        # several times faster than cumsum; HIGHEST keeps full float32 accuracy on GPUs.
        tri = jnp.triu(jnp.ones((horizon, horizon), decisions.dtype))
        pos = jnp.matmul(jnp.stack([gain * ux, gain * uy]), tri, precision=jax.lax.Precision.HIGHEST)
        return x0[0] + pos[0], x0[1] + pos[1], jnp.where(moving, norm, 0.0)

    def evaluate(self, decisions: jnp.ndarray) -> Evaluation:
        info = self.info
        tx, ty = info["target"]
        circles = jnp.asarray(info["circles"], decisions.dtype)
        px, py, unorm = self.positions(decisions)
        x0 = self.x0.astype(decisions.dtype)
        # States x_1..x_H only, (N, H): x_0 is fixed, so its constraint value is one scalar that
        # is folded into each minimum below (no (N, H+1) concatenation pass).
        sx, sy = x0[0].reshape(1, 1), x0[1].reshape(1, 1)

        def over_states(per_state):
            """min over x_0..x_H of ``per_state(x, y)``, an (N, H) or (1, 1) array."""
            return jnp.minimum(jnp.min(per_state(px, py), axis=-1), per_state(sx, sy)[:, 0])

        def dist(x, y):
            return jnp.sqrt((x - tx) ** 2 + (y - ty) ** 2)

        # stage costs on x_1..x_{H-1}, the terminal cost on x_H: the states are sliced before the
        # distance, so XLA writes the H-1 stage distances once (the same numbers as slicing after
        # it, which wrote all H and then a copy of H-1; benchmarks/default_step_parts.py)
        stage = jnp.sum(dist(px[:, :-1], py[:, :-1]), axis=-1) + 0.1 * jnp.sum(unorm[:, :-1], axis=-1)
        cost = stage + 20.0 * dist(px[:, -1], py[:, -1])
        grid = info.get("sdf_grid")
        if grid is not None:
            return Evaluation(cost, over_states(grid.lower_bound)[:, None])
        lattice = info.get("lattice")
        if lattice is not None and not info["vector_constraint"]:
            # equal circles on a full rectangular lattice: the nearest centre is the rounded
            # coordinate in each axis (the squared distance separates), so one distance per state.
            (x_lo, dx, nx), (y_lo, dy, ny), radius = lattice

            def nearest_d2(x, y):
                cx = x_lo + dx * jnp.clip(jnp.round((x - x_lo) / dx), 0, nx - 1)
                cy = y_lo + dy * jnp.clip(jnp.round((y - y_lo) / dy), 0, ny - 1)
                return (x - cx) ** 2 + (y - cy) ** 2

            return Evaluation(cost, jnp.sqrt(over_states(nearest_d2))[:, None] - radius)
        if circles.shape[0] <= 64:  # one fused reduction per circle beats an (N, H+1, M) temporary
            d2 = jnp.stack(
                [
                    over_states(lambda x, y, cx=cx, cy=cy: (x - cx) ** 2 + (y - cy) ** 2)
                    for cx, cy in info["circles"][:, :2]
                ],
                axis=-1,
            )
        else:
            d2 = jnp.minimum(
                jnp.min((px[..., None] - circles[:, 0]) ** 2 + (py[..., None] - circles[:, 1]) ** 2, axis=1),
                (sx[0] - circles[:, 0]) ** 2 + (sy[0] - circles[:, 1]) ** 2,
            )
        per_circle = jnp.sqrt(d2) - circles[:, 2]  # (N, M)
        if info["vector_constraint"]:
            return Evaluation(cost, per_circle)
        return Evaluation(cost, jnp.min(per_circle, axis=-1, keepdims=True))


def lattice_of(circles: np.ndarray):
    """((x_lo, dx, nx), (y_lo, dy, ny), r) if ``circles`` are equal circles on a full, evenly
    spaced rectangular lattice (like the paper's map), else None."""
    if not np.all(circles[:, 2] == circles[0, 2]):
        return None
    axes = []
    for col in (0, 1):
        vals = np.unique(circles[:, col])
        step = float(vals[1] - vals[0]) if vals.size > 1 else 1.0
        if vals.size > 1 and not np.allclose(np.diff(vals), step, rtol=0, atol=1e-9):
            return None
        axes.append((float(vals[0]), step, int(vals.size)))
    if (
        axes[0][2] * axes[1][2] != circles.shape[0]
        or len({tuple(c) for c in circles[:, :2]}) != circles.shape[0]
    ):
        return None
    return axes[0], axes[1], float(circles[0, 2])


def problem(
    radius: float = 0.8,
    start: Sequence[float] = (-1.0, -2.0),
    target: Sequence[float] = (5.0, 3.0),
    horizon: int = 70,
    circles: Sequence[Sequence[float]] | np.ndarray | None = None,
    step_size: float = 0.3,
    action_scale: float = 5.0,
    vector_constraint: bool = False,
    sdf_resolution: float | None = None,
) -> TrajectoryProblem:
    """The 2D task. ``circles`` (rows of cx, cy, r) replaces the default grid of ``radius``.

    ``vector_constraint=True`` makes g(x) the (M,) per-circle signed distances instead
    of their minimum (same feasible set; lets ``aggregation="sum"`` see every circle).

    ``sdf_resolution=h`` replaces the exact circle distances in the solver's
    batch evaluator by a precomputed signed-distance grid with spacing h and
    bilinear lookup (:class:`SDFGrid`), whose cost does not grow with the
    number of obstacles. The grid value is a certified lower bound (within
    √2·h) of the true distance, so "feasible" still means feasible for the
    true circles; ``outputs``, rollouts and projections keep the exact geometry.
    """
    if circles is None:
        if not radius > 0:
            raise ValueError(f"radius must be positive, got {radius}")
        circles = grid_circles(radius)
    circles = np.asarray(circles, dtype=np.float64)
    if circles.ndim != 2 or circles.shape[1] != 3 or circles.shape[0] == 0:
        raise ValueError(f"circles must be a non-empty (M, 3) array of (cx, cy, r), got {circles.shape}")
    if not isinstance(vector_constraint, bool):
        raise TypeError(f"vector_constraint must be True or False, got {vector_constraint!r}")
    if np.any(circles[:, 2] <= 0):
        raise ValueError("every circle radius must be positive")
    if sdf_resolution is not None and vector_constraint:
        raise ValueError("sdf_resolution needs the scalar constraint; drop vector_constraint=True")
    grid = None if sdf_resolution is None else SDFGrid.from_circles(circles, float(sdf_resolution))
    start = np.asarray(start, dtype=np.float64)
    target_arr = np.asarray(target, dtype=np.float64)
    for nm, v in (("start", start), ("target", target_arr)):
        if v.shape != (2,):
            raise ValueError(f"{nm} must be a 2-D point (x, y), got shape {v.shape}")
    stage_cost, terminal_cost, trajectory_cost = authors_costs(target_arr)

    def dynamics(x, u):
        return x + step_length(u, step_size)

    return CircleFieldProblem(
        dynamics=dynamics,
        stage_cost=stage_cost,
        terminal_cost=terminal_cost,
        constraint=circle_distance(jnp.asarray(circles, jnp.float32), vector=bool(vector_constraint)),
        x0=start,
        horizon=horizon,
        action_dim=2,
        action_scale=action_scale,
        trajectory_cost=trajectory_cost,
        name="obstacles2d",
        info={
            "circles": circles,
            "start": start,
            "target": target_arr,
            "radius": radius,
            "step_size": float(step_size),
            "vector_constraint": bool(vector_constraint),
            "sdf_grid": grid,
            "lattice": lattice_of(circles),
            "nlp": CircleFieldNLP(circles, start, target_arr, "point", float(step_size)),
        },
    )


def final_distance(states: np.ndarray, target: Sequence[float] = (5.0, 3.0)) -> np.ndarray:
    """‖ξ_H - ξ_r‖ at the last state; ``states`` (..., H+1, 2)."""
    return np.linalg.norm(np.asarray(states)[..., -1, :] - np.asarray(target), axis=-1)


def methods() -> dict:
    """The configured methods of the paper's Table I."""
    from ebmbd import presets

    names = ("mbd", "eb-mbd", "projected-mbd", "dpcc-mbd")
    return {n: presets.method(n, **presets.TABLE1_BUDGET) for n in names}
