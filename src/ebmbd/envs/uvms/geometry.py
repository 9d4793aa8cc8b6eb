"""Analytic signed distances for the UVMS constraint g, in JAX (shared by every backend).

All obstacle boxes are static and axis-aligned in the world frame, so every
distance reduces to one primitive, :func:`segment_box_distance`: the signed
distance between a line segment and an axis-aligned box, computed exactly.

* capsule-to-box: segment-to-box distance minus the capsule radius;
* box-to-box (the hull against the obstacle's outer shell): for two disjoint
  boxes a closest pair of points is vertex-face, edge-edge or face-vertex, so
  the distance is the minimum of the 12 edge-to-box distances of the hull and
  the 8 corner-to-hull distances of the obstacle (moved into the hull frame).

Every primitive also has a structure-of-arrays form (``*_soa``, one array per
coordinate), which the task uses: XLA fuses elementwise code on separate
coordinate arrays into vectorised loops several times faster than code that
slices a trailing axis of 3. The task's obstacle boxes (and the hull's edges and
the shell's corners) go on a leading axis of these arrays, (K, states): one
elementwise pass for all of them, with the boxes as constants. Unrolling the
boxes in Python instead gives the same values but a program about ten times
larger, which XLA compiles and runs several times slower.

Exterior distances are exact (up to float32 rounding). Inside contact the value
is minus the penetration depth of the segment (the smallest translation that
separates it, by separating axes), so it keeps decreasing as a link goes deeper
and points the way out, which the emerging barrier needs. For the hull the
inside value is the most negative corner or edge SDF (a penetration measure).
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

_BIG = 1e6


class _HostNumpy:
    """NumPy with JAX's promotion of Python scalars, as ``xp`` for host computations.

    NumPy already keeps an array's float32 in ``array op 1.0`` (NEP 50), but ``np.where(c, 1.0, 0.0)``
    with no array operand is float64 where ``jnp.where`` is float32: this ``where`` gives such
    results the default float dtype of JAX (float32), so a NumPy computation keeps the dtypes,
    and therefore the rounding, of the traced one.
    """

    def __getattr__(self, name: str):
        return getattr(np, name)

    @staticmethod
    def where(condition, x, y):
        arrays = [v for v in (x, y) if isinstance(v, np.ndarray | np.generic)]
        dtype = np.result_type(*arrays) if arrays else np.float32
        return np.where(condition, x, y).astype(dtype, copy=False)


#: ``xp`` for the distances on the host: ``task.clearance(sens, geo, xp=geometry.HOST_NUMPY)``.
HOST_NUMPY = _HostNumpy()


def box_sdf(x: jnp.ndarray, half: jnp.ndarray) -> jnp.ndarray:
    """Signed distance of points ``x`` (..., 3), in the box frame, to boxes of half sizes ``half``."""
    q = jnp.abs(x) - half
    outside = jnp.sqrt(jnp.sum(jnp.square(jnp.maximum(q, 0.0)), axis=-1))
    inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
    return outside + inside


def segment_box_distance(a: jnp.ndarray, b: jnp.ndarray, half: jnp.ndarray) -> jnp.ndarray:
    """Signed distance between segments [a, b] and boxes centred at the origin.

    Args:
        a, b: segment end points in the box frame, shape (..., 3).
        half: box half sizes, broadcastable to (..., 3).

    Returns:
        (...,) the distance, exact when the segment is outside the box.

    The squared exterior distance f(t) = Σ_i max(0, |a_i + t d_i| - h_i)² is convex,
    continuously differentiable and piecewise quadratic in t ∈ [0, 1], with knots
    where a coordinate crosses a face plane. With L the largest knot where f' < 0
    and R the smallest where f' >= 0 (L = 0, R = 1 if there is none), the minimiser lies
    in [L, R] and no knot lies strictly inside, so the active faces are fixed there
    and the minimiser is closed form. No sorting is needed. For a segment that
    enters the box the value is minus the penetration depth (separating axes).
    """
    a, b, half = jnp.broadcast_arrays(a, b, half)
    start = [a[..., i] for i in range(3)]
    return _segment_box_soa(
        start, direction([b[..., i] - start[i] for i in range(3)]), [half[..., i] for i in range(3)]
    )


class Direction(NamedTuple):
    """The terms of a segment direction d = b - a that do not depend on the box.

    A capsule is measured against several walls, and four edges of a box share each
    direction, so these are computed once per direction (:func:`direction`).
    """

    d: list  # 3 arrays, d's coordinates
    nonzero: list  # |d_i| > 0
    inverse: list  # 1 / d_i (1 where d_i = 0)
    cross: tuple  # the separating axes d x e_k, 3 x 3 (0.0 for the structural zeros)
    cross_ok: list  # |d x e_k| > 0
    cross_inverse_norm: list  # 1 / |d x e_k| (0 where it is 0)


def direction(d: list, xp=jnp) -> Direction:
    """:class:`Direction` of segment directions given as 3 arrays of one shape."""
    nonzero = [xp.abs(di) > 1e-12 for di in d]
    inverse = [1.0 / xp.where(nz, di, 1.0) for nz, di in zip(nonzero, d, strict=True)]
    cross = ((0.0, d[2], -d[1]), (-d[2], 0.0, d[0]), (d[1], -d[0], 0.0))
    ok, inv_norm = [], []
    for axis in cross:
        norm = xp.sqrt(sum(xp.square(c) for c in axis if not isinstance(c, float)))
        ok.append(norm > 1e-9)
        inv_norm.append(xp.where(ok[-1], 1.0 / xp.where(ok[-1], norm, 1.0), 0.0))
    return Direction(list(d), nonzero, inverse, cross, ok, inv_norm)


def _segment_box_soa(a: list, seg: Direction, h: list, xp=jnp) -> jnp.ndarray:
    """:func:`segment_box_distance` on coordinates given as 3 separate arrays each.

    Args:
        a: the segments' start points in the box frame, 3 arrays.
        seg: their directions b - a (:func:`direction`).
        h: the box half sizes, 3 arrays or floats.

    Structure of arrays: every operation is elementwise on (...,) arrays, which XLA
    fuses into one vectorised loop (about 10 times faster than a trailing axis of 3).
    """
    d, nz, inv = seg.d, seg.nonzero, seg.inverse
    t_p = [xp.where(nz[i], (h[i] - a[i]) * inv[i], 0.0) for i in range(3)]
    t_m = [xp.where(nz[i], (-h[i] - a[i]) * inv[i], 0.0) for i in range(3)]
    zero = xp.zeros_like(a[0] + d[0])
    one = zero + 1.0
    lo, hi = zero, one
    # The ends 0 and 1 need no slope test: lo = 0, hi = 1 already bound the interval, and
    # if f'(0) >= 0 (f'(1) < 0) the closed form below clips to that end by convexity.
    for k in [xp.clip(t, 0.0, 1.0) for t in t_p + t_m]:
        slope = zero  # f'(k) / 2 = Σ_i (x_i - clip(x_i, -h_i, h_i)) d_i
        for i in range(3):
            x = a[i] + k * d[i]
            slope = slope + (x - xp.clip(x, -h[i], h[i])) * d[i]
        lo = xp.where(slope < 0, xp.maximum(lo, k), lo)
        hi = xp.where(slope >= 0, xp.minimum(hi, k), hi)
    hi = xp.maximum(hi, lo)
    mid = 0.5 * (lo + hi)
    num, den = zero, zero
    for i in range(3):
        x = a[i] + mid * d[i]
        side = xp.where(x > h[i], 1.0, xp.where(x < -h[i], -1.0, 0.0))
        active = side != 0.0
        num = num + xp.where(active, (a[i] - side * h[i]) * d[i], 0.0)
        den = den + xp.where(active, d[i] * d[i], 0.0)
    t = xp.where(den > 1e-18, -num / xp.where(den > 1e-18, den, 1.0), mid)
    t = xp.clip(t, lo, hi)
    # The part of the segment inside all three slabs, [enter, leave], and its middle.
    enter, leave = zero, one
    for i in range(3):
        enter = xp.where(nz[i], xp.maximum(enter, xp.minimum(t_p[i], t_m[i])), enter)
        leave = xp.where(nz[i], xp.minimum(leave, xp.maximum(t_p[i], t_m[i])), leave)
    enter = xp.clip(enter, 0.0, 1.0)
    inner = 0.5 * (enter + xp.maximum(xp.clip(leave, 0.0, 1.0), enter))

    def sdf(t):
        q = [xp.abs(a[i] + t * d[i]) - h[i] for i in range(3)]
        out = xp.sqrt(xp.maximum(q[0], 0.0) ** 2 + xp.maximum(q[1], 0.0) ** 2 + xp.maximum(q[2], 0.0) ** 2)
        return out + xp.minimum(xp.maximum(xp.maximum(q[0], q[1]), q[2]), 0.0)

    outside = xp.minimum(sdf(t), sdf(inner))
    # Inside contact: minus the penetration depth, the smallest overlap over the separating axes
    # of a segment and a box (the 3 face normals and the 3 cross products d x e_k). It tells
    # how far the segment must move to get out (for an arm link through a wall next to the
    # window: the distance to the window's edge), so it grows smoothly with the penetration.
    b = [a[i] + d[i] for i in range(3)]
    depths = [xp.minimum(xp.maximum(a[i], b[i]) + h[i], h[i] - xp.minimum(a[i], b[i])) for i in range(3)]
    for axis, ok, inv_norm in zip(seg.cross, seg.cross_ok, seg.cross_inverse_norm, strict=True):
        radius = sum(h[i] * xp.abs(axis[i]) for i in range(3) if not isinstance(axis[i], float))
        proj = sum(a[i] * axis[i] for i in range(3) if not isinstance(axis[i], float))
        depths.append(xp.where(ok, (radius - xp.abs(proj)) * inv_norm, xp.inf))
    penetration = functools.reduce(xp.minimum, depths)
    return xp.where(outside > 0, outside, -xp.maximum(penetration, 0.0))


def capsule_box_distance(
    centre: jnp.ndarray, axis: jnp.ndarray, half_length, radius, box_centre: jnp.ndarray, box_half
) -> jnp.ndarray:
    """Signed distance between capsules and axis-aligned boxes.

    Args:
        centre, axis: capsule centres and unit axes (world frame), shape (..., 3).
        half_length, radius: capsule half length and radius (scalars or broadcastable).
        box_centre, box_half: box centres and half sizes, broadcastable to (..., 3).
    """
    hl = jnp.asarray(half_length)[..., None]
    a = centre - hl * axis - box_centre
    b = centre + hl * axis - box_centre
    return segment_box_distance(a, b, box_half) - radius


def capsule_boxes_distance(
    centre: list,
    axis: list,
    half_length: float,
    radius: float,
    box_centre: np.ndarray,
    box_half: np.ndarray,
    xp=jnp,
) -> jnp.ndarray:
    """Signed distance of capsules to the nearest of W static axis-aligned boxes, structure of arrays.

    Args:
        centre, axis: 3 arrays each (one per world coordinate), all of one shape (...).
        half_length, radius: the capsule's.
        box_centre, box_half: (W, 3) the boxes.
    Returns:
        (...,) the minimum over the boxes of :func:`capsule_box_distance`.

    The W boxes go on a new leading axis, (W, ...), so the distance is one elementwise pass
    vectorised along the capsules' own (long) axis; a trailing axis of W would vectorise
    poorly. The terms of the capsule's direction are shared by every box.
    """
    seg = direction([2.0 * half_length * axis[i] for i in range(3)], xp)
    start = [centre[i] - half_length * axis[i] for i in range(3)]
    box_centre, box_half = _columns(box_centre, start[0], xp), _columns(box_half, start[0], xp)
    dist = _segment_box_soa([start[i] - box_centre[i] for i in range(3)], seg, box_half, xp)
    return xp.min(dist, axis=0) - radius


def _columns(points: np.ndarray, like: jnp.ndarray, xp=jnp) -> list:
    """(K, 3) constants -> 3 arrays (K, 1, ..., 1) of ``like``'s dtype, broadcasting as (K, *like.shape).

    The K boxes (or corners, or edges) go on a new leading axis: every operation is then
    one elementwise pass over (K, *like.shape), vectorised along the long last axis.
    """
    points = np.asarray(points, np.float64)
    shape = (points.shape[0],) + (1,) * xp.ndim(like)
    return [xp.asarray(points[:, i].reshape(shape), xp.result_type(like)) for i in range(3)]


def box_corners(half: np.ndarray) -> np.ndarray:
    """The 8 corners of a box with half sizes ``half`` (3,), shape (8, 3), in its own frame."""
    return np.array([[sx, sy, sz] for sx, sy, sz in itertools.product((-1, 1), repeat=3)]) * np.asarray(half)


def box_edges(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 12 edges of a box as end points (12, 3), (12, 3) in its own frame."""
    c = box_corners(half)
    starts, ends = [], []
    for i, j in itertools.combinations(range(8), 2):
        if np.count_nonzero(c[i] != c[j]) == 1:
            starts.append(c[i])
            ends.append(c[j])
    return np.array(starts), np.array(ends)


def box_box_distance(
    centre: jnp.ndarray, rot: jnp.ndarray, half: np.ndarray, box_centre: np.ndarray, box_half: np.ndarray
) -> jnp.ndarray:
    """Signed distance between an oriented box and one static axis-aligned box.

    Args:
        centre: (..., 3) centre of the moving box (world frame).
        rot: (..., 3, 3) its rotation matrix (columns are its axes in the world frame).
        half: (3,) its half sizes.
        box_centre, box_half: (3,) the static axis-aligned box.
    Returns:
        (...,) the distance: the minimum of the 12 edge-to-box distances of the moving
        box and the 8 corner-to-box distances of the static one.
    """
    c = [centre[..., i] for i in range(3)]
    r = [[rot[..., i, j] for j in range(3)] for i in range(3)]
    return box_box_distance_soa(c, r, half, box_centre, box_half)


def box_box_distance_soa(
    c: list, r: list, half: np.ndarray, box_centre: np.ndarray, box_half: np.ndarray, xp=jnp
):
    """:func:`box_box_distance` on a structure of arrays: ``c`` is 3 arrays (...,), ``r`` 3 x 3 of them."""
    bc = np.asarray(box_centre, np.float64)
    box_h = [float(x) for x in box_half]
    like = c[0] + r[0][0]
    starts, ends = box_edges(half)
    parts = []
    # Edges of the moving box, in the static box frame: start c + R s - box_centre, direction
    # R (e - s) = 2 h_j R[:, j]. The 4 edges along the box's axis j share that direction and
    # are measured together, on a leading axis of 4.
    for j in range(3):
        seg = direction([2.0 * float(half[j]) * r[i][j] for i in range(3)], xp)
        along = [int(np.flatnonzero(e != s)[0]) == j for s, e in zip(starts, ends, strict=True)]
        s_j = _columns(starts[np.array(along)], like, xp)
        start = [c[i] - float(bc[i]) + sum(r[i][k] * s_j[k] for k in range(3)) for i in range(3)]
        parts.append(xp.min(_segment_box_soa(start, seg, box_h, xp), axis=0))
    # Corners of the static box, in the moving box frame: R^T (p - c), on a leading axis of 8.
    # Every closest pair not involving an edge of the moving box involves a corner of the
    # static box (corner to face).
    p = _columns(box_corners(box_half) + bc, like, xp)
    q = [xp.abs(sum(r[i][j] * (p[i] - c[i]) for i in range(3))) - float(half[j]) for j in range(3)]
    outside = xp.sqrt(sum(xp.maximum(qj, 0.0) ** 2 for qj in q))
    parts.append(xp.min(outside + xp.minimum(xp.maximum(xp.maximum(q[0], q[1]), q[2]), 0.0), axis=0))
    return functools.reduce(xp.minimum, parts)


def quat_to_mat(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in MuJoCo's (w, x, y, z) order."""
    r = quat_to_mat_soa(*(q[..., i] for i in range(4)))
    return jnp.stack([jnp.stack(row, axis=-1) for row in r], axis=-2)


def quat_to_mat_soa(w, x, y, z) -> list:
    """The rotation matrix of unit quaternions (w, x, y, z) as 3 x 3 nested lists of arrays."""
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
