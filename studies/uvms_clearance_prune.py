"""Fewer capsule-wall distances for the UVMS clearance: measured, not adopted.

The clearance g is the largest part of a UVMS evaluation after the rollouts (about 37 ms for
700 x 101 states against 230 ms of rollouts, ``docs/speed.md``), and 27 of the 39 exact
segment-box distances per state are the three arm capsules against the nine walls. This probe
computes the minima over the states of ``task.clearance`` (what ``UVMSProblem.evaluate`` and
``evaluate_live`` read) with far fewer of them:

* every point of the box's convex shell that lies outside its window belongs to a wall
  (:func:`uncovered_face_rectangle` finds the window by exact rectangle arithmetic, also for
  ``uvms.BoxLayout`` variants), so a capsule outside the shell that is farther from the window
  than from the shell is exactly as far from the nearest wall as from the shell: two distances
  (shell, window) instead of nine;
* the other states (a capsule near the window or inside the shell) are gathered
  (``jnp.nonzero`` with a fixed size, ``capacity`` of the states per round of a ``while_loop``,
  so the result is exact whatever their number) and measured against all nine walls.

It prints the share of the capsule states that need the nine walls, the largest difference to
``jnp.min(task.clearance(...), axis=-2)``, and best-of-15 times of both at the size of one
evaluation (700 x 101 states) and of one of ``evaluate_live``'s ten pieces (700 x 11), on samples
around a plan of Table II's EB-MBD.

With ``--solve R`` it also times the skipping solve of Table II's EB-MBD at the paper's budget
with the pruned clearance in each piece against the library's (R alternating pairs).

Usage::

    python studies/uvms_clearance_prune.py [--solve 2]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import ebmbd
from ebmbd.envs import uvms
from ebmbd.envs.uvms import geometry, task

sys.path.insert(0, str(Path(__file__).parent))
import uvms_default  # noqa: E402


def uncovered_face_rectangle(
    shell_centre: np.ndarray, shell_half: np.ndarray, wall_centre: np.ndarray, wall_half: np.ndarray, tol=1e-9
):
    """The part of a convex shell's surface that no wall covers, as one flat box (centre, half).

    Args:
        shell_centre, shell_half: (3,) the axis-aligned shell (the obstacle's convex hull).
        wall_centre, wall_half: (W, 3) the axis-aligned walls, each inside the shell.
    Returns:
        ``(centre (3,), half (3,))``: the smallest axis-aligned rectangle on one face of the
        shell that holds every surface point lying in no wall (the window of the UVMS box,
        half size 0 across the face), or None where a wall reaches outside the shell, where the
        surface is covered entirely, or where uncovered points lie on more than one face.

    Why: every point of the shell's surface outside this rectangle is a point of some wall.
    So for a segment outside the shell whose distance to the rectangle exceeds its distance to
    the shell, a closest point of the shell lies on a wall, and the distance to the nearest
    wall equals the distance to the shell (:func:`clearance_min` uses this).
    The computation is exact rectangle arithmetic: each face is cut at every wall's edges, and
    each cell is tested at its centre.
    """
    sc, sh = np.asarray(shell_centre, float), np.asarray(shell_half, float)
    wc, wh = np.asarray(wall_centre, float), np.asarray(wall_half, float)
    if np.any(wc - wh < sc - sh - tol) or np.any(wc + wh > sc + sh + tol):
        return None
    found = []
    for axis in range(3):
        u, v = [i for i in range(3) if i != axis]
        for side in (-1.0, 1.0):
            plane = sc[axis] + side * sh[axis]
            lo_u, hi_u, lo_v, hi_v = sc[u] - sh[u], sc[u] + sh[u], sc[v] - sh[v], sc[v] + sh[v]
            # walls that reach this face plane, and their rectangles on it
            on = np.abs(wc[:, axis] + side * wh[:, axis] - plane) <= tol
            rect = np.stack(
                [wc[on, u] - wh[on, u], wc[on, u] + wh[on, u], wc[on, v] - wh[on, v], wc[on, v] + wh[on, v]],
                1,
            )
            cuts_u = np.unique(np.clip(np.concatenate([[lo_u, hi_u], rect[:, 0], rect[:, 1]]), lo_u, hi_u))
            cuts_v = np.unique(np.clip(np.concatenate([[lo_v, hi_v], rect[:, 2], rect[:, 3]]), lo_v, hi_v))
            for i in range(len(cuts_u) - 1):
                for j in range(len(cuts_v) - 1):
                    if cuts_u[i + 1] - cuts_u[i] <= tol or cuts_v[j + 1] - cuts_v[j] <= tol:
                        continue  # a sliver between two cuts that differ by rounding only
                    cu, cv = 0.5 * (cuts_u[i] + cuts_u[i + 1]), 0.5 * (cuts_v[j] + cuts_v[j + 1])
                    covered = np.any(
                        (rect[:, 0] - tol <= cu)
                        & (cu <= rect[:, 1] + tol)
                        & (rect[:, 2] - tol <= cv)
                        & (cv <= rect[:, 3] + tol)
                    )
                    if not covered:
                        found.append((axis, side, cuts_u[i], cuts_u[i + 1], cuts_v[j], cuts_v[j + 1]))
    if not found or len({(f[0], f[1]) for f in found}) > 1:
        return None
    axis, side = found[0][0], found[0][1]
    u, v = [i for i in range(3) if i != axis]
    cells = np.array([f[2:] for f in found])
    centre, half = np.zeros(3), np.zeros(3)
    centre[axis] = sc[axis] + side * sh[axis]
    centre[u], half[u] = (
        0.5 * (cells[:, 0].min() + cells[:, 1].max()),
        0.5 * (cells[:, 1].max() - cells[:, 0].min()),
    )
    centre[v], half[v] = (
        0.5 * (cells[:, 2].min() + cells[:, 3].max()),
        0.5 * (cells[:, 3].max() - cells[:, 2].min()),
    )
    return centre, half


PRUNE_TOLERANCE = 1e-5


def clearance_min(sens: jnp.ndarray, geo, window, simulated=None, capacity: float = 0.125) -> jnp.ndarray:
    """The minima over the states of ``task.clearance``, (..., 4), from sensordata (..., T, ns).

    ``window``: (centre, half) of :func:`uncovered_face_rectangle`, or None (then this is
    ``task.clearance``). ``simulated`` (..., T) bool, optional: only those states count (+inf
    where a row has none). The values are those of ``jnp.min(task.clearance(sens, geo), axis=-2)``
    to float32 rounding. An arm capsule is measured against the box's convex shell and against
    its window; every point of the shell's surface outside the window belongs to a wall, so a
    capsule outside the shell that is farther from the window than from the shell is exactly as
    far from the nearest wall as from the shell (both distances exact). The other states get the
    nine wall distances, gathered into batches of ``capacity`` times the states, in as many
    rounds as needed. The hull is measured as in ``task.clearance``.
    """
    lead, steps = sens.shape[:-2], sens.shape[-2]
    if window is None:
        g = task.clearance(sens, geo)
        if simulated is not None:
            g = jnp.where(simulated[..., None], g, jnp.inf)
        return jnp.min(g, axis=-2)
    reading = task.readings(sens, geo)
    count = math.prod(sens.shape[:-1])
    win_centre, win_half = np.asarray(window[0])[None], np.asarray(window[1])[None]
    sim = None if simulated is None else jnp.broadcast_to(simulated, (*lead, steps)).reshape(-1)

    hull = task.hull_clearance(reading, geo)
    dist, flags, inputs = [], [], [[] for _ in range(8)]
    for i, c in enumerate(task.CAPSULES):
        cen, ax = reading(f"{c}_pos"), reading(f"{c}_axis")
        hl, r = float(geo.capsule_half_length[i]), float(geo.capsule_radius[i])
        shell = geometry.capsule_boxes_distance(cen, ax, hl, r, geo.shell_centre[None], geo.shell_half[None])
        opening = geometry.capsule_boxes_distance(cen, ax, hl, r, win_centre, win_half)
        near = (shell + r <= PRUNE_TOLERANCE) | (opening <= shell + PRUNE_TOLERANCE)
        flags.append(near if sim is None else near & sim)
        dist.append(shell)
        for k, a in enumerate([*cen, *ax, jnp.full_like(shell, hl), jnp.full_like(shell, r)]):
            inputs[k].append(a)
    caps = _refine(
        jnp.concatenate(dist),
        jnp.concatenate(flags),
        [jnp.concatenate(a) for a in inputs],
        lambda v: geometry.capsule_boxes_distance(v[:3], v[3:6], v[6], v[7], geo.wall_centre, geo.wall_half),
        capacity,
    ).reshape(len(task.CAPSULES), count)
    g = jnp.stack([hull, *caps], axis=-1).reshape(*lead, steps, len(task.CONSTRAINT_NAMES))
    if simulated is not None:
        g = jnp.where(simulated[..., None], g, jnp.inf)
    return jnp.min(g, axis=-2)


def _refine(value, open_, inputs: list, exact, capacity: float) -> jnp.ndarray:
    """``value`` (n,) with its ``open_`` entries replaced by ``exact(inputs at those entries)``.

    The open entries are gathered in batches of ``ceil(capacity n)``, one batch per round of a
    ``while_loop``, until none is left (one round where at most that many are open).
    """
    total = value.shape[0]
    size = max(1, min(total, math.ceil(capacity * total)))

    def measure(carry):
        value, open_ = carry
        rows = jnp.nonzero(open_, size=size, fill_value=total)[0]
        exact_rows = exact([jnp.take(a, rows, mode="clip") for a in inputs])
        return value.at[rows].set(exact_rows, mode="drop"), open_.at[rows].set(False, mode="drop")

    value, _ = jax.lax.while_loop(lambda carry: jnp.any(carry[1]), measure, (value, open_))
    return value


_LIBRARY_CLEARANCE = task.clearance


def clearance_pruned(sens: jnp.ndarray, geo, window, capacity: float = 0.125, xp=jnp) -> jnp.ndarray:
    """``task.clearance`` (..., T, 4) with the capsules pruned as in :func:`clearance_min`, per state.

    Each state gets the exact value: the shell distance where that settles it, else the nine
    walls. ``xp`` other than ``jax.numpy`` (the host's NumPy clearance) is ``task.clearance``.
    """
    if xp is not jnp:
        return _LIBRARY_CLEARANCE(sens, geo, xp=xp)
    flat = sens.reshape(-1, 1, sens.shape[-1])
    pieces = [clearance_min(flat[:, :, :], geo, window, capacity=capacity)]
    return pieces[0].reshape(*sens.shape[:-1], len(task.CONSTRAINT_NAMES))


def time_solves(repeats: int) -> None:
    """The skipping solve of Table II's EB-MBD at the paper's budget, with and without the pruning.

    ``UVMSProblem.evaluate_live`` reads ``task.clearance`` per state in each piece; here one of
    two compiled solves is traced with :func:`clearance_pruned` in its place. They alternate
    ``repeats`` times on seeds 1, 2, ... (best of each), with the raw rollouts of
    ``benchmarks/uvms_rollout.py`` timed between them.
    """
    import dataclasses

    sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
    from uvms_rollout import raw_rollouts

    problem = uvms.problem()
    geo = problem.geometry
    window = uncovered_face_rectangle(geo.shell_centre, geo.shell_half, geo.wall_centre, geo.wall_half)
    method = dataclasses.replace(uvms.methods()["eb-mbd"], num_samples=700, num_steps=120)
    library = task.clearance
    plain, pruned = problem, dataclasses.replace(problem)
    ebmbd.solve(plain, method, seed=0)  # compiled with the library's clearance
    task.clearance = lambda s, g, xp=jnp: clearance_pruned(s, g, window, xp=xp)
    try:
        ebmbd.solve(pruned, method, seed=0)  # compiled with the pruned one
    finally:
        task.clearance = library
    times = {"raw rollouts": [], "library clearance": [], "pruned clearance": []}
    success = {"library clearance": [], "pruned clearance": []}
    for r in range(repeats):
        times["raw rollouts"].append(raw_rollouts(problem, 700, 120))
        for name, p in (("library clearance", plain), ("pruned clearance", pruned)):
            res = ebmbd.solve(p, method, seed=1 + r)
            times[name].append(float(res.runtime_s))
            success[name].append(bool(res.success))
    raw = min(times["raw rollouts"])
    for name, t in times.items():
        extra = "" if name == "raw rollouts" else f"  ({min(t) / raw:.3f}x raw; successes {success[name]})"
        print(f"{name:18s}: {min(t):7.2f} s best of {repeats}{extra}")


def best_ms(fn, *args, rounds: int = 15, calls: int = 3) -> float:
    jax.block_until_ready(fn(*args))
    best = math.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(calls):
            jax.block_until_ready(fn(*args))
        best = min(best, (time.perf_counter() - t0) / calls)
    return 1e3 * best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=700)
    p.add_argument("--capacity", type=float, default=0.125)
    p.add_argument(
        "--solve", type=int, default=0, metavar="R", help="also time R pairs of solves (paper's budget)"
    )
    a = p.parse_args()
    if a.solve:
        time_solves(a.solve)
    problem = uvms.problem()
    geo = problem.geometry
    window = uncovered_face_rectangle(geo.shell_centre, geo.shell_half, geo.wall_centre, geo.wall_half)
    print(f"window: centre {np.round(window[0], 4).tolist()}, half {np.round(window[1], 4).tolist()}")
    plan = ebmbd.solve(problem, uvms_default.configs()["table2"], seed=105)
    y_plan = np.asarray(plan.actions) * problem.action_scale
    rng = np.random.default_rng(1)
    old = jax.jit(lambda s: jnp.min(task.clearance(s, geo), axis=-2))
    new = jax.jit(lambda s: clearance_min(s, geo, window, capacity=a.capacity))
    old_piece = jax.jit(
        lambda s, m: jnp.min(jnp.where(m[..., None], task.clearance(s, geo), jnp.inf), axis=-2)
    )
    new_piece = jax.jit(lambda s, m: clearance_min(s, geo, window, m, capacity=a.capacity))
    for sigma in (1.0, 0.3, 0.05):
        y = (y_plan[None] + sigma * rng.normal(size=(a.samples, *y_plan.shape))).astype(np.float32)
        u = np.asarray(problem.actions(jnp.asarray(y)), np.float64)
        sens = jnp.asarray(problem.backend.rollout_numpy(u, with_qpos=False, dtype=np.float32)[0])
        piece, mask = sens[:, :11], jnp.asarray(rng.random((a.samples, 11)) < 0.85)
        diff = max(
            float(jnp.max(jnp.abs(old(sens) - new(sens)))),
            float(jnp.max(jnp.abs(old_piece(piece, mask) - new_piece(piece, mask)))),
        )
        flat = np.asarray(sens).reshape(-1, sens.shape[-1])
        shares = []
        for i, c in enumerate(task.CAPSULES):
            start = geo.slices[f"{c}_pos"][0], geo.slices[f"{c}_axis"][0]
            cen = [flat[:, start[0] + k] for k in range(3)]
            ax = [flat[:, start[1] + k] for k in range(3)]
            hl, r = float(geo.capsule_half_length[i]), float(geo.capsule_radius[i])
            shell = geometry.capsule_boxes_distance(
                cen, ax, hl, r, geo.shell_centre[None], geo.shell_half[None], np
            )
            win = geometry.capsule_boxes_distance(cen, ax, hl, r, window[0][None], window[1][None], np)
            shares.append(np.mean((shell + r <= PRUNE_TOLERANCE) | (win <= shell + PRUNE_TOLERANCE)))
        times = [best_ms(old, sens), best_ms(new, sens), best_ms(old_piece, piece, mask, calls=30)]
        times.append(best_ms(new_piece, piece, mask, calls=30))
        print(
            f"noise {sigma}: nine walls needed at {', '.join(f'{100 * v:.1f}' for v in shares)} % of the "
            f"housing, upper arm, forearm states; largest difference {diff:.1e} m"
        )
        print(
            f"   700 x 101: {times[0]:.2f} ms now, {times[1]:.2f} ms pruned ({times[1] / times[0]:.2f}x); "
            f"a piece, 700 x 11: {times[2]:.2f} ms now, {times[3]:.2f} ms pruned ({times[3] / times[2]:.2f}x)"
        )


if __name__ == "__main__":
    main()
