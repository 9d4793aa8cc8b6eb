"""Procedurally generated task families: problems nobody tuned for.

Each family is a function ``seed -> Task``: a problem in the solver's protocol
(:class:`ObstacleTask` for 2D tasks, :class:`BallsTask` for black-box ones; both
work with ``ebmbd.solve``) plus the metadata needed to score a plan independently
(start, target, arrival threshold, obstacles, dynamics, cost form). Seeds are split
in two halves: **even seeds are tune seeds, odd seeds are test seeds**
(:func:`split_seeds`). Defaults may be chosen on tune seeds only and are reported
on test seeds.

2D obstacle families (every task is guaranteed connected):

* obstacles are circles (cx, cy, r) and rotated boxes (cx, cy, half-width,
  half-height, angle), drawn from a NumPy generator seeded by the task seed in a
  box around the start-target segment; the start-target distance is uniform in the
  family's range (within 5-12) in a random direction; each family has a fixed
  horizon H (40-120), so all its tasks share one compiled solve (``SPECS_2D``);
* "narrow" families put a wall of boxes across the segment with one gap of width
  0.55-0.8 (about two step lengths);
* a draw is kept only if a breadth-first search on a 0.05 grid links start and
  target through cells whose signed distance to every obstacle exceeds
  ``CLEARANCE`` = 0.1 (and start and target themselves are at least 0.3 clear);
  otherwise the generator draws again.

Dynamics (position p = x[:2], every speed bounded by 0.3 per step):

* ``"point"``: the paper's sigmoid point mass p' = p + 0.3 sigmoid(0.1‖u‖) u/‖u‖;
* ``"unicycle"``: (x, y, θ), v = 0.3 tanh(u₀), ω = 0.5 tanh(u₁), θ₀ towards the target;
* ``"double-integrator"``: (x, y, vx, vy), a = 0.06 tanh(u), v' = clip_norm(v + a, 0.3), p' = p + v';
* ``"bicycle"``: kinematic bicycle (x, y, θ), v = 0.3 tanh(u₀), steering δ = 0.5 tanh(u₁),
  θ' = θ + v tan(δ) / 0.5, p' = p + v (cos θ', sin θ').

Decisions y (H, 2) map to actions u = y / 5 for the point mass (the paper's scale)
and u = y for the tanh-bounded dynamics (``ACTION_SCALES``).

Costs on p (u the physical action):

* ``"authors"``: Σ_{t=1}^{H-1} (‖p_t - p_r‖ + 0.1‖u_{t-1}‖) + 20‖p_H - p_r‖ (the paper's);
* ``"dist-quad"``: Σ_{t=1}^{H} ‖p_t - p_r‖ + 0.5 Σ_t ‖u_t‖² + 20‖p_H - p_r‖;
* ``"quadratic"``: Σ_{t=1}^{H} 0.1‖p_t - p_r‖² + 0.05 Σ_t ‖u_t‖² + 10‖p_H - p_r‖².

The constraint has one entry per obstacle (its signed distance, (K,)), so
``aggregation="sum"`` barriers see every obstacle. Scale variants multiply J by
``cost_scale`` (10 or 0.1) or every constraint entry by ``constraint_scale``
(100): the same feasible set and the same minimisers, so a scale-free method must
return the same plans.

Black-box families (``ebmbd.Problem``): min ‖x - a‖² over x ∈ R^d, d ∈ {2, 8, 32},
subject to K non-convex constraints: x outside K balls (one of them covering a)
and inside a big ball; feasible set connected and non-empty by construction
(the origin is at least 0.2 clear of every ball).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.envs.random_field import grid_path_exists

STEP = 0.3
CLEARANCE = 0.1
ENDPOINT_CLEARANCE = 0.3
GRID_RES = 0.05
ARRIVAL_THRESHOLD = 0.5
ACTION_SCALE = 5.0


def split_seeds(split: str, count: int) -> list[int]:
    """The first ``count`` seeds of ``split``: ``"tune"`` = 0, 2, 4, ..., ``"test"`` = 1, 3, 5, ..."""
    if split not in ("tune", "test"):
        raise ValueError(f"split must be 'tune' or 'test', got {split!r}")
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    first = 0 if split == "tune" else 1
    return [first + 2 * i for i in range(int(count))]


def seed_split(seed: int) -> str:
    """``"tune"`` for even seeds, ``"test"`` for odd ones."""
    return "tune" if int(seed) % 2 == 0 else "test"


@dataclass(frozen=True, eq=False)
class Task:
    """One generated task.

    Attributes:
        family: family name (with a scale suffix such as ``"/cost x10"`` for variants).
        seed: the task seed; ``split`` is ``"tune"`` (even) or ``"test"`` (odd).
        problem: the :class:`ObstacleTask` or :class:`BallsTask` to solve.
        kind: ``"2d"`` (an obstacle task) or ``"blackbox"``.
        start, target: (2,) positions (2D tasks; None for black-box).
        threshold: arrival threshold on ‖p_H - p_r‖ (2D tasks; None for black-box).
        circles: (M, 3) rows (cx, cy, r); boxes: (B, 5) rows (cx, cy, hx, hy, angle).
        dynamics, cost, horizon: the 2D task's dynamics and cost names and H.
        cost_scale, constraint_scale: the scale variant's factors.
        blackbox: for black-box tasks, the arrays defining the constraint
            (``balls`` (K, d+1) rows of centre and radius, ``outer`` radius, ``anchor`` a).
    """

    family: str
    seed: int
    split: str
    problem: object
    kind: str
    start: np.ndarray | None = None
    target: np.ndarray | None = None
    threshold: float | None = None
    circles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    dynamics: str | None = None
    cost: str | None = None
    horizon: int | None = None
    cost_scale: float = 1.0
    constraint_scale: float = 1.0
    blackbox: dict | None = None


# ---------------------------------------------------------------------------
# geometry (JAX), per obstacle
# ---------------------------------------------------------------------------

#: Constraint value of a padding row (an obstacle slot a task does not use): constant, never binding.
PAD_VALUE = 1.0e3


def _safe_norm(v, axis=-1):
    sq = jnp.sum(v * v, axis=axis)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def obstacle_distances(p, circles, boxes, over_time: bool = False):
    """Signed distances of points ``p`` (..., 2) to each circle, then each rotated box: (..., M + B).

    With ``over_time=True`` ``p`` is (..., T, 2) and the result is the minimum over T,
    (..., M + B); the circles' square roots are then taken after the minimum (√ is
    monotone, so this is exact). Rows with a non-positive radius or half-width are
    padding and read ``PAD_VALUE``.
    """
    px, py = p[..., None, 0], p[..., None, 1]
    d2 = (px - circles[:, 0]) ** 2 + (py - circles[:, 1]) ** 2
    if over_time:
        d2 = jnp.min(d2, axis=-2)
    dc = jnp.sqrt(d2) - circles[:, 2]
    dc = jnp.where(circles[:, 2] > 0, dc, PAD_VALUE)
    cos, sin = jnp.cos(boxes[:, 4]), jnp.sin(boxes[:, 4])
    rx, ry = px - boxes[:, 0], py - boxes[:, 1]
    qx = jnp.abs(cos * rx + sin * ry) - boxes[:, 2]  # box frame: rotate by -angle
    qy = jnp.abs(-sin * rx + cos * ry) - boxes[:, 3]
    ox, oy = jnp.maximum(qx, 0.0), jnp.maximum(qy, 0.0)
    o2 = ox * ox + oy * oy
    outside = jnp.where(o2 > 0, jnp.sqrt(jnp.where(o2 > 0, o2, 1.0)), 0.0)
    db = outside + jnp.minimum(jnp.maximum(qx, qy), 0.0)
    if over_time:
        db = jnp.min(db, axis=-2)
    db = jnp.where(boxes[:, 2] > 0, db, PAD_VALUE)
    return jnp.concatenate([dc, db], axis=-1)


def numpy_distances(points: np.ndarray, circles: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(..., M + B) signed distances of ``points`` (..., 2) in float64 (used for generation)."""
    p = np.asarray(points, np.float64)[..., None, :]
    out = []
    if len(circles):
        out.append(np.linalg.norm(p - circles[:, :2], axis=-1) - circles[:, 2])
    if len(boxes):
        r = p - boxes[:, :2]
        cs, sn = np.cos(boxes[:, 4]), np.sin(boxes[:, 4])
        qx = np.abs(cs * r[..., 0] + sn * r[..., 1]) - boxes[:, 2]
        qy = np.abs(-sn * r[..., 0] + cs * r[..., 1]) - boxes[:, 3]
        outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
        out.append(outside + np.minimum(np.maximum(qx, qy), 0))
    return np.concatenate(out, axis=-1)


def connected(circles, boxes, start, target, lo, hi, clearance: float = CLEARANCE, res: float = GRID_RES):
    """Whether grid cells at signed distance > ``clearance`` from every obstacle link start and target."""
    xs = np.arange(lo[0] - 1.0, hi[0] + 1.0, res)
    ys = np.arange(lo[1] - 1.0, hi[1] + 1.0, res)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    d = numpy_distances(np.stack([gx, gy], -1), circles, boxes).min(axis=-1)
    free = d > clearance

    return grid_path_exists(free, xs, ys, res, start, target)


# ---------------------------------------------------------------------------
# dynamics and costs (JAX), batched over leading axes
# ---------------------------------------------------------------------------

DYNAMICS = ("point", "unicycle", "double-integrator", "bicycle")
COSTS = ("authors", "dist-quad", "quadratic")
STATE_DIM = {"point": 2, "unicycle": 3, "double-integrator": 4, "bicycle": 3}
#: u = y / action_scale: the paper's 5 for its point mass, 1 for the tanh-bounded dynamics.
ACTION_SCALES = {"point": 5.0, "unicycle": 1.0, "double-integrator": 1.0, "bicycle": 1.0}


def step_fn(name: str) -> Callable:
    """x' = f(x, u) on arrays x (..., n), u (..., 2)."""
    if name not in DYNAMICS:
        raise ValueError(f"dynamics must be one of {DYNAMICS}, got {name!r}")

    def f(x, u):
        if name == "point":
            n = _safe_norm(u)[..., None]
            gain = jnp.where(n > 0, STEP * jax.nn.sigmoid(0.1 * n) / jnp.where(n > 0, n, 1.0), 0.0)
            return x + gain * u
        if name == "unicycle":
            v, w = STEP * jnp.tanh(u[..., 0]), 0.5 * jnp.tanh(u[..., 1])
            th = x[..., 2]
            return jnp.stack([x[..., 0] + v * jnp.cos(th), x[..., 1] + v * jnp.sin(th), th + w], -1)
        if name == "double-integrator":
            v = x[..., 2:] + 0.06 * jnp.tanh(u)
            n = _safe_norm(v)[..., None]
            v = v * jnp.minimum(1.0, STEP / jnp.maximum(n, 1e-12))
            return jnp.concatenate([x[..., :2] + v, v], -1)
        v, delta = STEP * jnp.tanh(u[..., 0]), 0.5 * jnp.tanh(u[..., 1])
        th = x[..., 2] + v * jnp.tan(delta) / 0.5
        return jnp.stack([x[..., 0] + v * jnp.cos(th), x[..., 1] + v * jnp.sin(th), th], -1)

    return f


def trajectory_cost(name: str, states, actions, target, scale=1.0):
    """J of trajectories ``states`` (..., H+1, n), ``actions`` (..., H, 2) (see the module doc)."""
    d = _safe_norm(states[..., 1:, :2] - target)  # (..., H)
    if name == "authors":
        j = jnp.sum(d[..., :-1], -1) + 0.1 * jnp.sum(_safe_norm(actions[..., :-1, :]), -1) + 20.0 * d[..., -1]
    elif name == "dist-quad":
        j = jnp.sum(d, -1) + 0.5 * jnp.sum(actions**2, (-1, -2)) + 20.0 * d[..., -1]
    elif name == "quadratic":
        j = 0.1 * jnp.sum(d**2, -1) + 0.05 * jnp.sum(actions**2, (-1, -2)) + 10.0 * d[..., -1] ** 2
    else:
        raise ValueError(f"cost must be one of {COSTS}, got {name!r}")
    return scale * j


@dataclass(frozen=True, eq=False)
class ObstacleTask:
    """A 2D obstacle task in the solver's problem protocol (``decision_shape``, ``evaluate``, ``outputs``).

    The arrays may be NumPy arrays or JAX tracers, so one compiled solve serves every
    task of a family (the suite vmaps over them). Decision y (H, 2), u = y / ``action_scale``.
    Constraint: (M + B,) per-obstacle signed distances, minimum over the states x_0..x_H,
    times ``constraint_scale``.
    """

    x0: object  # (n,)
    target: object  # (2,)
    circles: object  # (M, 3)
    boxes: object  # (B, 5)
    dynamics: str
    cost: str
    horizon: int
    cost_scale: float = 1.0
    constraint_scale: float = 1.0
    name: str = "family"

    @property
    def action_scale(self) -> float:
        return ACTION_SCALES[self.dynamics]

    @property
    def decision_shape(self) -> tuple[int, int]:
        return (self.horizon, 2)

    @property
    def info(self) -> dict:
        return {"circles": np.asarray(self.circles), "boxes": np.asarray(self.boxes),
                "target": np.asarray(self.target), "start": np.asarray(self.x0)[:2]}  # fmt: skip

    def rollout(self, actions):
        """States (..., H+1, n) from physical actions (..., H, 2)."""
        f = step_fn(self.dynamics)
        x0 = jnp.broadcast_to(jnp.asarray(self.x0, actions.dtype), (*actions.shape[:-2], len(self.x0)))

        def step(x, u):
            nx = f(x, u)
            return nx, nx

        _, xs = jax.lax.scan(step, x0, jnp.moveaxis(actions, -2, 0))
        return jnp.concatenate([x0[..., None, :], jnp.moveaxis(xs, 0, -2)], axis=-2)

    def evaluate(self, decisions):
        from ebmbd.problems import Evaluation

        u = decisions / self.action_scale
        states = self.rollout(u)
        tgt = jnp.asarray(self.target, decisions.dtype)
        cost = trajectory_cost(self.cost, states, u, tgt, self.cost_scale)
        circles = jnp.asarray(self.circles, decisions.dtype)
        boxes = jnp.asarray(self.boxes, decisions.dtype)
        g = obstacle_distances(states[..., :2], circles, boxes, over_time=True)
        return Evaluation(cost, self.constraint_scale * g)

    def outputs(self, decision):
        u = decision / self.action_scale
        return {"actions": u, "states": self.rollout(u)}


# ---------------------------------------------------------------------------
# generators
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Spec2D:
    """Parameters of a 2D obstacle family (counts are inclusive ranges)."""

    dynamics: str
    cost: str
    horizon: int
    distance: tuple[float, float]
    circles: tuple[int, int] = (0, 0)
    boxes: tuple[int, int] = (0, 0)
    radius: tuple[float, float] = (0.3, 1.0)
    box_half: tuple[float, float] = (0.2, 0.9)
    rotated: bool = True
    narrow: bool = False  # a wall across the segment with one gap of 0.55-0.8

    @property
    def slots(self) -> tuple[int, int]:
        """(circle rows, box rows) of every task's arrays: the maxima, unused rows padded."""
        return self.circles[1], self.boxes[1] + (2 if self.narrow else 0)


def _draw_2d(spec: Spec2D, seed: int, max_draws: int = 200):
    rng = np.random.default_rng(int(seed))
    for _ in range(max_draws):
        d = rng.uniform(*spec.distance)
        a = rng.uniform(0, 2 * np.pi)
        start = rng.uniform(-2, 2, size=2)
        target = start + d * np.array([np.cos(a), np.sin(a)])
        lo, hi = np.minimum(start, target) - 2.5, np.maximum(start, target) + 2.5
        circles, boxes = [], []
        if spec.narrow:
            # wall perpendicular to the segment at 35-65 % of the way, one gap of width 0.55-0.8
            frac = rng.uniform(0.35, 0.65)
            centre = start + frac * (target - start)
            normal = np.array([-np.sin(a), np.cos(a)])
            gap = rng.uniform(0.55, 0.8)
            offset = rng.uniform(-1.5, 1.5)  # gap position along the wall
            half_len = 6.0
            for side in (-1, 1):  # each wall half runs from the gap edge outwards
                mid = offset + side * (gap / 2 + half_len / 2)
                c = centre + mid * normal
                boxes.append((c[0], c[1], 0.15, half_len / 2, a))
        nc = rng.integers(spec.circles[0], spec.circles[1] + 1)
        nb = rng.integers(spec.boxes[0], spec.boxes[1] + 1)
        while len(circles) < nc:
            c = rng.uniform(lo, hi)
            circles.append((c[0], c[1], rng.uniform(*spec.radius)))
        while len(boxes) < nb + (2 if spec.narrow else 0):
            c = rng.uniform(lo, hi)
            hx, hy = rng.uniform(*spec.box_half, size=2)
            boxes.append((c[0], c[1], hx, hy, rng.uniform(0, np.pi) if spec.rotated else 0.0))
        circles = np.array(circles, float).reshape(-1, 3)
        boxes = np.array(boxes, float).reshape(-1, 5)
        ends = np.stack([start, target])
        # random obstacles too close to start or target are dropped (the wall never is)
        if len(circles):
            dc = numpy_distances(ends, circles, np.zeros((0, 5))).min(axis=0)
            circles = circles[dc >= ENDPOINT_CLEARANCE]
        if len(boxes):
            keep = numpy_distances(ends, np.zeros((0, 3)), boxes).min(axis=0) >= ENDPOINT_CLEARANCE
            if spec.narrow:
                if not keep[:2].all():
                    continue
                keep[:2] = True
            boxes = boxes[keep]
        if connected(circles, boxes, start, target, lo, hi):
            return start, target, circles, boxes
    raise ValueError(f"no connected task in {max_draws} draws for seed {seed}")


SPECS_2D: dict[str, Spec2D] = {
    "circles-sparse/point/authors": Spec2D("point", "authors", 70, (5.0, 8.0), circles=(6, 12)),
    "circles-short/unicycle/quadratic": Spec2D("unicycle", "quadratic", 40, (5.0, 6.0), circles=(8, 14)),
    "circles-cluttered/unicycle/dist-quad": Spec2D("unicycle", "dist-quad", 60, (6.0, 9.0), circles=(30, 45)),
    "boxes/double-integrator/quadratic": Spec2D(
        "double-integrator", "quadratic", 80, (5.0, 8.0), boxes=(10, 18)
    ),
    "mixed/bicycle/authors": Spec2D("bicycle", "authors", 100, (8.0, 12.0), circles=(8, 14), boxes=(5, 9)),
    "narrow/point/dist-quad": Spec2D("point", "dist-quad", 90, (5.0, 8.0), circles=(3, 8), narrow=True),
    "narrow/unicycle/authors": Spec2D(
        "unicycle", "authors", 120, (9.0, 12.0), boxes=(2, 5), narrow=True, rotated=False
    ),
}

SCALE_VARIANTS: dict[str, tuple[float, float]] = {
    "cost x10": (10.0, 1.0),
    "cost x0.1": (0.1, 1.0),
    "constraint x100": (1.0, 100.0),
}


def _pad(rows: np.ndarray, count: int, width: int) -> np.ndarray:
    out = np.zeros((count, width))
    out[: len(rows)] = rows
    return out


def task_2d(family: str, seed: int, cost_scale: float = 1.0, constraint_scale: float = 1.0) -> Task:
    """The task of 2D ``family`` (a key of ``SPECS_2D``) for ``seed``."""
    spec = SPECS_2D[family]
    start, target, circles, boxes = _draw_2d(spec, seed)
    label = family + _variant_suffix(cost_scale, constraint_scale)
    x0 = np.zeros(STATE_DIM[spec.dynamics])
    x0[:2] = start
    if spec.dynamics in ("unicycle", "bicycle"):
        x0[2] = np.arctan2(*(target - start)[::-1])  # heading towards the target
    m, b = spec.slots
    prob = ObstacleTask(
        x0=x0, target=target, circles=_pad(circles, m, 3), boxes=_pad(boxes, b, 5),
        dynamics=spec.dynamics, cost=spec.cost, horizon=spec.horizon,
        cost_scale=float(cost_scale), constraint_scale=float(constraint_scale), name=label,
    )  # fmt: skip
    return Task(
        family=label, seed=int(seed), split=seed_split(seed), problem=prob, kind="2d",
        start=start, target=target, threshold=ARRIVAL_THRESHOLD, circles=circles, boxes=boxes,
        dynamics=spec.dynamics, cost=spec.cost, horizon=spec.horizon,
        cost_scale=float(cost_scale), constraint_scale=float(constraint_scale),
    )  # fmt: skip


def _variant_suffix(cost_scale, constraint_scale) -> str:
    for name, (cs, gs) in SCALE_VARIANTS.items():
        if (cs, gs) == (cost_scale, constraint_scale):
            return " / " + name
    if (cost_scale, constraint_scale) == (1.0, 1.0):
        return ""
    return f" / cost x{cost_scale:g}, constraint x{constraint_scale:g}"


BLACKBOX_DIMS = (2, 8, 32)


@dataclass(frozen=True, eq=False)
class BallsTask:
    """Black-box task in the solver's problem protocol: min ‖x - a‖² s.t. x outside K balls, ‖x‖ <= R.

    Constraint entries (K + 1,): ‖x - c_j‖ - r_j for each ball, then R - ‖x‖, times
    ``constraint_scale``. Arrays may be tracers (one compiled solve serves every task of a dim).
    """

    anchor: object  # (d,)
    balls: object  # (K, d + 1): centre, radius
    outer: float
    dim: int
    cost_scale: float = 1.0
    constraint_scale: float = 1.0
    name: str = "blackbox"

    @property
    def decision_shape(self) -> tuple[int]:
        return (self.dim,)

    def evaluate(self, decisions):
        from ebmbd.problems import Evaluation

        a = jnp.asarray(self.anchor, decisions.dtype)
        balls = jnp.asarray(self.balls, decisions.dtype)
        cost = self.cost_scale * jnp.sum((decisions - a) ** 2, -1)
        d = _safe_norm(decisions[:, None, :] - balls[:, :-1]) - balls[:, -1]
        outer = self.outer - _safe_norm(decisions)
        return Evaluation(cost, self.constraint_scale * jnp.concatenate([d, outer[:, None]], -1))

    def outputs(self, decision):
        return {"x": decision}


def task_blackbox(dim: int, seed: int, cost_scale: float = 1.0, constraint_scale: float = 1.0) -> Task:
    """min ‖x - a‖² s.t. x outside K balls (one covers a) and ‖x‖ <= R = 4; x ∈ R^``dim``.

    a is at distance 2 from the origin in a random direction; ball 0 is centred near a
    with radius 0.8-1.2 (kept 0.2 short of the origin), so the unconstrained minimiser
    is infeasible; 2 d more balls of radius 0.2-0.6 are scattered within ‖c‖ <= 3,
    each kept at least 0.2 away from the origin, so the origin is feasible with that
    clearance: every task has a strictly feasible point.
    """
    rng = np.random.default_rng(int(seed) + 7919 * int(dim))
    u = rng.normal(size=dim)
    anchor = 2.0 * u / np.linalg.norm(u)
    first = np.concatenate([anchor + 0.2 * rng.normal(size=dim) / np.sqrt(dim), [rng.uniform(0.8, 1.2)]])
    first[-1] = min(first[-1], np.linalg.norm(first[:-1]) - 0.2)
    balls = [first]
    while len(balls) < 2 * dim + 1:
        c = rng.normal(size=dim)
        c *= rng.uniform(0.5, 3.0) / np.linalg.norm(c)
        r = rng.uniform(0.2, 0.6)
        if np.linalg.norm(c) - r >= 0.2:
            balls.append(np.concatenate([c, [r]]))
    balls = np.array(balls)
    family = f"blackbox-balls/d{dim}" + _variant_suffix(cost_scale, constraint_scale)
    prob = BallsTask(anchor, balls, 4.0, int(dim), float(cost_scale), float(constraint_scale), family)
    return Task(
        family=family, seed=int(seed), split=seed_split(seed), problem=prob, kind="blackbox",
        cost_scale=float(cost_scale), constraint_scale=float(constraint_scale),
        blackbox={"balls": balls, "outer": 4.0, "anchor": anchor},
    )  # fmt: skip


def family_names(scale_variants: bool = True, blackbox: bool = True) -> list[str]:
    """Every family name, base 2D families first, then their scale variants, then black-box."""
    names = list(SPECS_2D)
    if scale_variants:
        names += [f"{f} / {v}" for f in SPECS_2D for v in SCALE_VARIANTS]
    if blackbox:
        names += [f"blackbox-balls/d{d}" for d in BLACKBOX_DIMS]
    return names


def make_task(family: str, seed: int) -> Task:
    """The task of ``family`` (a name from :func:`family_names`) for ``seed``."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    base, _, variant = family.partition(" / ")
    scales = (1.0, 1.0)
    if variant:
        if variant not in SCALE_VARIANTS:
            raise ValueError(f"unknown scale variant {variant!r}; choose one of {list(SCALE_VARIANTS)}")
        scales = SCALE_VARIANTS[variant]
    if base in SPECS_2D:
        return task_2d(base, int(seed), *scales)
    if base.startswith("blackbox-balls/d"):
        dim = int(base.rsplit("d", 1)[1])
        return task_blackbox(dim, int(seed), *scales)
    raise ValueError(f"unknown family {family!r}; choose one of: {', '.join(family_names())}")


def problem(family: str = "circles-sparse/point/authors", seed: int = 1):
    """``ebmbd.envs`` protocol: the problem of ``family`` for ``seed`` (default: a test seed)."""
    return make_task(family, seed).problem


def methods() -> dict:
    """The default EB-MBD and MBD at Table I sizes (350 samples x 100 steps)."""
    from ebmbd.methods import EBMBD, MBD

    return {"eb-mbd": EBMBD(num_samples=350, num_steps=100), "mbd": MBD(num_samples=350, num_steps=100)}


# ---------------------------------------------------------------------------
# sweep families: task sets with the seeds kept for tuning (``ebmbd sweep --family NAME``)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Family:
    """Tasks indexed by a task seed, with the seeds kept for tuning.

    Attributes:
        name: the ``ebmbd sweep --family`` name.
        build: ``build(task_seed) -> problem``; picklable (a module-level function or a
            ``functools.partial`` of one), so that Ray workers can build the tasks.
        tune_tasks: task seeds to tune on (``--tasks N`` keeps the first N).
        tune_seeds: solve seeds per task (``--seeds A:B`` replaces them).
        methods: ``methods() -> {name: method}``, the base methods ``--method`` picks from.
        description: one line for ``--help``.
    """

    name: str
    build: Callable[[int], object]
    tune_tasks: tuple[int, ...]
    tune_seeds: tuple[int, ...]
    methods: Callable[[], dict]
    description: str = ""


#: Every sweepable family by name: :func:`family_names`' generated families (tune tasks: the
#: first 10 tune seeds, 0, 2, ..., 18), the random circle fields and the UVMS task.
FAMILIES: dict[str, Family] = {}


def register_family(family: Family) -> Family:
    """Add ``family`` to :data:`FAMILIES` (``ebmbd sweep --family NAME``)."""
    FAMILIES[family.name] = family
    return family


def _generated_problem(task_seed: int, family: str):
    return make_task(family, int(task_seed)).problem


def _field_problem(task_seed: int, dynamics: str = "point"):
    from ebmbd.envs import random_field

    return random_field.problem(seed=int(task_seed), dynamics=dynamics)


def _field_methods() -> dict:
    from ebmbd.envs import random_field

    return random_field.methods()


def _uvms_problem(task_seed: int):
    from ebmbd.envs import uvms

    return uvms.problem(backend="mujoco")


def _uvms_methods() -> dict:
    """Table II's methods, and its EB-MBD with :class:`~ebmbd.barriers.AdaptiveBarrier` defaults."""
    import dataclasses

    from ebmbd.barriers import AdaptiveBarrier
    from ebmbd.envs import uvms

    out = uvms.methods()
    out["eb-mbd-adaptive"] = dataclasses.replace(out["eb-mbd"], barrier=AdaptiveBarrier())
    return out


def _register_builtin() -> None:
    from functools import partial

    for dynamics, suffix in (("point", ""), ("unicycle", "-unicycle")):
        register_family(
            Family(
                "random-field" + suffix,
                partial(_field_problem, dynamics=dynamics),
                tuple(range(10)),
                tuple(range(4)),
                _field_methods,
                f"random circle fields, {dynamics} dynamics (field seeds 0-9 x solve seeds 0-3)",
            )
        )
    register_family(
        Family(
            "uvms", _uvms_problem, (0,), tuple(range(50, 70)), _uvms_methods, "the UVMS task (seeds 50-69)"
        )
    )
    for name in family_names():
        register_family(
            Family(
                name,
                partial(_generated_problem, family=name),
                tuple(split_seeds("tune", 10)),
                tuple(range(4)),
                methods,
                "generated tasks (tune seeds 0, 2, ..., 18 x solve seeds 0-3)",
            )
        )


_register_builtin()
