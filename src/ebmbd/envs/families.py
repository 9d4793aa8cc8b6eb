"""Procedurally generated task families: problems nobody tuned for.

Each family is a function ``seed -> Task``: a problem (``ebmbd.TrajectoryProblem``
or ``ebmbd.Problem``) plus the metadata needed to score a plan independently
(start, target, arrival threshold, obstacles, dynamics, cost form). Seeds are split
in two halves: **even seeds are tune seeds, odd seeds are test seeds**
(:func:`split_seeds`). Defaults may be chosen on tune seeds only and are reported
on test seeds.

2D obstacle families (every task is guaranteed connected):

* obstacles are circles (cx, cy, r) and rotated boxes (cx, cy, half-width,
  half-height, angle), drawn from a NumPy generator seeded by the task seed in a
  box around the start-target segment; start-target distance is uniform in [5, 12]
  in a random direction, and the horizon is H = clip(round(2 d / 0.3), 40, 120)
  (d the distance, 0.3 the step length of every dynamics);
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

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.problems import Problem, TrajectoryProblem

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
        problem: the ``TrajectoryProblem`` or ``Problem`` to solve.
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


def _safe_norm(v, axis=-1):
    sq = jnp.sum(v * v, axis=axis)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def obstacle_distances(circles: np.ndarray, boxes: np.ndarray) -> Callable:
    """``p (2,) -> (M + B,)`` signed distances to each circle, then each rotated box."""
    c = jnp.asarray(circles, jnp.float32).reshape(-1, 3)
    b = jnp.asarray(boxes, jnp.float32).reshape(-1, 5)
    cos, sin = jnp.cos(b[:, 4]), jnp.sin(b[:, 4])

    def g(p):
        dc = _safe_norm(p[None, :2] - c[:, :2]) - c[:, 2]
        rx, ry = p[0] - b[:, 0], p[1] - b[:, 1]
        qx = jnp.abs(cos * rx + sin * ry) - b[:, 2]  # box frame: rotate by -angle
        qy = jnp.abs(-sin * rx + cos * ry) - b[:, 3]
        outside = _safe_norm(jnp.stack([jnp.maximum(qx, 0.0), jnp.maximum(qy, 0.0)], -1))
        db = outside + jnp.minimum(jnp.maximum(qx, qy), 0.0)
        return jnp.concatenate([dc, db])

    return g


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


# ---------------------------------------------------------------------------
# dynamics and costs (JAX)
# ---------------------------------------------------------------------------

DYNAMICS = ("point", "unicycle", "double-integrator", "bicycle")
COSTS = ("authors", "dist-quad", "quadratic")


def _dynamics(name: str) -> tuple[Callable, int]:
    """(f(x, u) -> x', state dimension n)."""
    if name == "point":

        def f(x, u):
            n = _safe_norm(u)
            gain = jnp.where(n > 0, STEP * jax.nn.sigmoid(0.1 * n) / jnp.where(n > 0, n, 1.0), 0.0)
            return x + gain * u

        return f, 2
    if name == "unicycle":

        def f(x, u):
            v, w = STEP * jnp.tanh(u[0]), 0.5 * jnp.tanh(u[1])
            return jnp.stack([x[0] + v * jnp.cos(x[2]), x[1] + v * jnp.sin(x[2]), x[2] + w])

        return f, 3
    if name == "double-integrator":

        def f(x, u):
            v = x[2:] + 0.06 * jnp.tanh(u)
            n = _safe_norm(v)
            v = v * jnp.minimum(1.0, STEP / jnp.maximum(n, 1e-12))
            return jnp.concatenate([x[:2] + v, v])

        return f, 4
    if name == "bicycle":

        def f(x, u):
            v, delta = STEP * jnp.tanh(u[0]), 0.5 * jnp.tanh(u[1])
            th = x[2] + v * jnp.tan(delta) / 0.5
            return jnp.stack([x[0] + v * jnp.cos(th), x[1] + v * jnp.sin(th), th])

        return f, 3
    raise ValueError(f"dynamics must be one of {DYNAMICS}, got {name!r}")


def _trajectory_cost(name: str, target: np.ndarray, scale: float) -> Callable:
    tgt = jnp.asarray(target, jnp.float32)

    def cost(states, actions):
        d = _safe_norm(states[1:, :2] - tgt)  # (H,)
        if name == "authors":
            j = jnp.sum(d[:-1]) + 0.1 * jnp.sum(_safe_norm(actions[:-1])) + 20.0 * d[-1]
        elif name == "dist-quad":
            j = jnp.sum(d) + 0.5 * jnp.sum(actions**2) + 20.0 * d[-1]
        else:
            j = 0.1 * jnp.sum(d**2) + 0.05 * jnp.sum(actions**2) + 10.0 * d[-1] ** 2
        return scale * j

    if name not in COSTS:
        raise ValueError(f"cost must be one of {COSTS}, got {name!r}")
    return cost


def trajectory_problem(
    circles, boxes, start, target, horizon: int, dynamics: str, cost: str,
    cost_scale: float = 1.0, constraint_scale: float = 1.0, name: str = "family",
) -> TrajectoryProblem:  # fmt: skip
    """A 2D obstacle task as an ``ebmbd.TrajectoryProblem`` (decision y = 5 u)."""
    f, n = _dynamics(dynamics)
    start, target = np.asarray(start, float), np.asarray(target, float)
    x0 = np.zeros(n)
    x0[:2] = start
    if dynamics in ("unicycle", "bicycle"):
        x0[2] = np.arctan2(*(target - start)[::-1])
    dist = obstacle_distances(circles, boxes)
    traj_cost = _trajectory_cost(cost, target, cost_scale)
    scale = float(constraint_scale)

    return TrajectoryProblem(
        dynamics=f,
        stage_cost=lambda x, u: jnp.zeros(()),
        terminal_cost=lambda x: jnp.zeros(()),
        trajectory_cost=traj_cost,
        constraint=lambda x: scale * dist(x[:2]),
        x0=x0,
        horizon=int(horizon),
        action_dim=2,
        action_scale=ACTION_SCALE,
        name=name,
        info={"circles": np.asarray(circles), "boxes": np.asarray(boxes), "start": start, "target": target},
    )


# ---------------------------------------------------------------------------
# generators
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Spec2D:
    """Parameters of a 2D obstacle family."""

    dynamics: str
    cost: str
    circles: tuple[int, int] = (0, 0)  # count range, inclusive
    boxes: tuple[int, int] = (0, 0)
    radius: tuple[float, float] = (0.3, 1.0)
    box_half: tuple[float, float] = (0.2, 0.9)
    rotated: bool = True
    narrow: bool = False  # a wall across the segment with one gap of 0.55-0.8
    distance: tuple[float, float] = (5.0, 12.0)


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
            for side in (-1, 1):
                # each wall half runs from the gap edge outwards, length half_len
                inner = offset + side * gap / 2
                mid = inner + side * half_len / 2
                c = centre + mid * normal
                boxes.append((c[0], c[1], 0.15, half_len / 2, a))
        nc = rng.integers(spec.circles[0], spec.circles[1] + 1)
        nb = rng.integers(spec.boxes[0], spec.boxes[1] + 1)
        while len(circles) < nc:
            c = rng.uniform(lo, hi)
            r = rng.uniform(*spec.radius)
            circles.append((c[0], c[1], r))
        while len(boxes) < nb + (2 if spec.narrow else 0):
            c = rng.uniform(lo, hi)
            hx, hy = rng.uniform(*spec.box_half, size=2)
            ang = rng.uniform(0, np.pi) if spec.rotated else 0.0
            boxes.append((c[0], c[1], hx, hy, ang))
        circles = np.array(circles, float).reshape(-1, 3)
        boxes = np.array(boxes, float).reshape(-1, 5)
        ends = numpy_distances(np.stack([start, target]), circles, boxes).min(axis=-1)
        if np.any(ends < ENDPOINT_CLEARANCE):
            # drop the offending random obstacles (not the wall) and keep the rest
            ends2 = np.stack([start, target])
            if len(circles):
                dc = numpy_distances(ends2, circles, np.zeros((0, 5)))
                circles = circles[dc.min(axis=0) >= ENDPOINT_CLEARANCE]
            if len(boxes):
                db = numpy_distances(np.stack([start, target]), np.zeros((0, 3)), boxes).min(axis=0)
                keep = db >= ENDPOINT_CLEARANCE
                if spec.narrow:
                    keep[:2] = True
                boxes = boxes[keep]
            ends = numpy_distances(np.stack([start, target]), circles, boxes).min(axis=-1)
            if np.any(ends < ENDPOINT_CLEARANCE):
                continue
        if connected(circles, boxes, start, target, lo, hi):
            return start, target, circles, boxes
    raise ValueError(f"no connected task in {max_draws} draws for seed {seed}")


def horizon_for(start, target) -> int:
    """H = clip(round(2 ‖target - start‖ / 0.3), 40, 120)."""
    return int(np.clip(round(2 * np.linalg.norm(np.asarray(target) - np.asarray(start)) / STEP), 40, 120))


SPECS_2D: dict[str, Spec2D] = {
    "circles-sparse/point/authors": Spec2D("point", "authors", circles=(6, 12)),
    "circles-cluttered/unicycle/dist-quad": Spec2D("unicycle", "dist-quad", circles=(30, 45)),
    "boxes/double-integrator/quadratic": Spec2D("double-integrator", "quadratic", boxes=(10, 18)),
    "mixed/bicycle/authors": Spec2D("bicycle", "authors", circles=(8, 14), boxes=(5, 9)),
    "narrow/point/dist-quad": Spec2D("point", "dist-quad", circles=(3, 8), narrow=True),
    "narrow/unicycle/authors": Spec2D("unicycle", "authors", boxes=(2, 5), narrow=True, rotated=False),
}

SCALE_VARIANTS: dict[str, tuple[float, float]] = {
    "cost x10": (10.0, 1.0),
    "cost x0.1": (0.1, 1.0),
    "constraint x100": (1.0, 100.0),
}


def task_2d(family: str, seed: int, cost_scale: float = 1.0, constraint_scale: float = 1.0) -> Task:
    """The task of 2D ``family`` (a key of ``SPECS_2D``) for ``seed``."""
    spec = SPECS_2D[family]
    start, target, circles, boxes = _draw_2d(spec, seed)
    horizon = horizon_for(start, target)
    label = family + _variant_suffix(cost_scale, constraint_scale)
    prob = trajectory_problem(
        circles, boxes, start, target, horizon, spec.dynamics, spec.cost, cost_scale, constraint_scale, label
    )
    return Task(
        family=label, seed=int(seed), split=seed_split(seed), problem=prob, kind="2d",
        start=start, target=target, threshold=ARRIVAL_THRESHOLD, circles=circles, boxes=boxes,
        dynamics=spec.dynamics, cost=spec.cost, horizon=horizon,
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


def task_blackbox(dim: int, seed: int, cost_scale: float = 1.0, constraint_scale: float = 1.0) -> Task:
    """min ‖x - a‖² s.t. x outside K balls (one covers a) and ‖x‖ <= R; d = ``dim``.

    a is at distance 2 from the origin in a random direction; ball 0 has centre a
    (plus a small random shift) and radius 0.8-1.2, so the unconstrained minimiser
    is infeasible; K - 1 = 2 d more balls of radius 0.2-0.6 are scattered within
    ‖c‖ <= 3, each kept at least 0.2 away from the origin, which is feasible with
    that clearance. R = 4.
    """
    rng = np.random.default_rng(int(seed) + 7919 * int(dim))
    u = rng.normal(size=dim)
    anchor = 2.0 * u / np.linalg.norm(u)
    balls = [np.concatenate([anchor + 0.2 * rng.normal(size=dim) / np.sqrt(dim), [rng.uniform(0.8, 1.2)]])]
    balls[0][-1] = min(balls[0][-1], np.linalg.norm(balls[0][:-1]) - 0.2)
    while len(balls) < 2 * dim + 1:
        c = rng.normal(size=dim)
        c *= rng.uniform(0.5, 3.0) / np.linalg.norm(c)
        r = rng.uniform(0.2, 0.6)
        if np.linalg.norm(c) - r >= 0.2:
            balls.append(np.concatenate([c, [r]]))
    balls = np.array(balls)
    outer = 4.0
    cj = jnp.asarray(balls[:, :-1], jnp.float32)
    rj = jnp.asarray(balls[:, -1], jnp.float32)
    aj = jnp.asarray(anchor, jnp.float32)
    cs, gs = float(cost_scale), float(constraint_scale)

    def cost(x):
        return cs * jnp.sum((x - aj) ** 2)

    def constraint(x):
        d = _safe_norm(x[None, :] - cj) - rj
        return gs * jnp.concatenate([d, (outer - _safe_norm(x))[None]])

    family = f"blackbox-balls/d{dim}" + _variant_suffix(cost_scale, constraint_scale)
    prob = Problem(cost=cost, constraint=constraint, dim=int(dim), name=family)
    return Task(
        family=family, seed=int(seed), split=seed_split(seed), problem=prob, kind="blackbox",
        cost_scale=cs, constraint_scale=gs,
        blackbox={"balls": balls, "outer": outer, "anchor": anchor},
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
