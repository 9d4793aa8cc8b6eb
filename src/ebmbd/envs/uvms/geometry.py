"""Analytic signed distances for the UVMS constraint g, in JAX (shared by every backend).

All obstacle boxes are static and axis-aligned in the world frame, so every
distance reduces to one primitive, :func:`segment_box_distance`: the signed
distance between a line segment and an axis-aligned box, computed exactly.

* capsule-to-box: segment-to-box distance minus the capsule radius;
* box-to-box (the hull against the obstacle's outer shell): for two disjoint
  convex polyhedra the closest pair of points always lies on an edge of one of
  them, so the distance is the minimum over the 12 edges of each box of the
  edge-to-other-box distance (the obstacle's edges are moved into the hull's
  frame for the second half).

Exterior distances are exact (up to float32 rounding). Inside contact the value
is negative and measures penetration (the most negative box SDF among the
candidate points), which is what the emerging barrier needs; it is not the
exact penetration depth.
"""

from __future__ import annotations

import itertools

import jax.numpy as jnp
import numpy as np

_BIG = 1e6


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

    The squared exterior distance f(t) = Σ_i max(0, |a_i + t d_i| - h_i)² is convex
    and piecewise quadratic in t ∈ [0, 1], with knots where a coordinate crosses a
    face plane. Between consecutive knots the active faces are fixed, so the
    minimiser of that piece is closed form; the minimum over the pieces is exact.
    """
    a, b, half = jnp.broadcast_arrays(a, b, half)
    d = b - a
    safe_d = jnp.where(jnp.abs(d) > 1e-12, d, 1.0)
    knots = jnp.concatenate(
        [
            jnp.where(jnp.abs(d) > 1e-12, (half - a) / safe_d, 0.0),
            jnp.where(jnp.abs(d) > 1e-12, (-half - a) / safe_d, 0.0),
            jnp.zeros(a.shape[:-1] + (1,), a.dtype),
            jnp.ones(a.shape[:-1] + (1,), a.dtype),
        ],
        axis=-1,
    )
    knots = jnp.sort(jnp.clip(knots, 0.0, 1.0), axis=-1)  # (..., 8)
    lo, hi = knots[..., :-1], knots[..., 1:]  # (..., 7) pieces
    mid = 0.5 * (lo + hi)
    x_mid = a[..., None, :] + mid[..., None] * d[..., None, :]  # (..., 7, 3)
    h = half[..., None, :]
    side = jnp.where(x_mid > h, 1.0, jnp.where(x_mid < -h, -1.0, 0.0))
    offset = a[..., None, :] - side * h  # active coordinate: offset + t d
    dd = d[..., None, :]
    active = side != 0.0
    num = jnp.sum(jnp.where(active, offset * dd, 0.0), axis=-1)
    den = jnp.sum(jnp.where(active, dd * dd, 0.0), axis=-1)
    t = jnp.where(den > 1e-18, -num / jnp.where(den > 1e-18, den, 1.0), mid)
    t = jnp.clip(t, lo, hi)
    pts = a[..., None, :] + t[..., None] * dd
    return jnp.min(box_sdf(pts, h), axis=-1)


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
    """
    s, e = box_edges(half)
    s, e = jnp.asarray(s, centre.dtype), jnp.asarray(e, centre.dtype)
    # Edges of the moving box, in the static box frame.
    off = (centre - jnp.asarray(box_centre, centre.dtype))[..., None, :]
    a1 = off + jnp.einsum("...ij,kj->...ki", rot, s)
    b1 = off + jnp.einsum("...ij,kj->...ki", rot, e)
    d1 = segment_box_distance(a1, b1, jnp.asarray(box_half, centre.dtype))
    # Edges of the static box, in the moving box frame.
    s2, e2 = box_edges(box_half)
    rel_s = jnp.asarray(s2 + np.asarray(box_centre), centre.dtype) - centre[..., None, :]
    rel_e = jnp.asarray(e2 + np.asarray(box_centre), centre.dtype) - centre[..., None, :]
    a2 = jnp.einsum("...ji,...kj->...ki", rot, rel_s)
    b2 = jnp.einsum("...ji,...kj->...ki", rot, rel_e)
    d2 = segment_box_distance(a2, b2, jnp.asarray(half, centre.dtype))
    return jnp.minimum(jnp.min(d1, axis=-1), jnp.min(d2, axis=-1))


def quat_to_mat(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in MuJoCo's (w, x, y, z) order."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(row, axis=-1) for row in r], axis=-2)
