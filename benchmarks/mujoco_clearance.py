"""Cost of MuJoCo-computed clearance and of the generic ``ebmbd.MujocoProblem`` path, in one process.

For one batch of ``--samples`` random decisions (one diffusion step's evaluation at the
paper's UVMS budget by default: 700 samples, horizon 100), the best of ``--repeats``:

* UVMS, raw rollouts (``mujoco.rollout`` on the backend's thread pool, sensors only):
  the file's model (no distance sensors) and the generic problem's model (28 distance
  sensors: hull vs shell, 3 capsules x 9 walls); their ratio is what MuJoCo's clearance costs;
* UVMS ``evaluate`` (jitted, J and g from the rollout): hand-written ``uvms.problem()``,
  generic with MuJoCo clearance, generic with the analytic clearance; each against its own
  raw rollout (the generic path's overhead; target <= 1.3) and against the hand-written one;
* the same raw-vs-evaluate ratios for the dm_control reacher-around-a-post example
  (``ebmbd.envs.robots``), if dm_control is installed.

Usage::

    python benchmarks/mujoco_clearance.py                    # 700 samples x H = 100 (paper budget, one step)
    python benchmarks/mujoco_clearance.py --samples 128      # Table II fast budget

Wall times depend on the machine and its load; compare the ratios, which are taken in one
process on the same batch.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.envs import uvms

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, compiled_like_solver  # noqa: E402


def raw_time(problem, u: np.ndarray, repeats: int) -> float:
    """Seconds of one bare batch rollout of controls ``u`` (B, T, nu), sensors only."""
    be = problem.backend
    b, t, nu = u.shape
    ctrl = np.zeros((b, t + 1, nu))
    ctrl[:, :t] = u
    sens = np.empty((b, t + 1, be.model.nsensordata))
    chunk = be.chunk_size or max(1, b // (4 * be.nthread))

    def once():
        be._pool.rollout(be.model, be._datas, be.initial_state, ctrl, sensordata=sens, chunk_size=chunk)

    once()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        once()
        best = min(best, time.perf_counter() - t0)
    return best


def eval_time(problem, y, repeats: int) -> float:
    fn = compiled_like_solver(problem, problem.evaluate, y)
    return best_time(fn, y, repeats=repeats)


def uvms_rows(samples: int, horizon: int, repeats: int) -> list[tuple[str, float]]:
    hand = uvms.problem(horizon=horizon)
    mj = uvms.problem(horizon=horizon, clearance="mujoco")
    ana = uvms.generic_problem(horizon=horizon, clearance="analytic")
    y = jnp.asarray(np.random.default_rng(0).normal(size=(samples, horizon, 11)), jnp.float32)
    u = np.asarray(hand.actions(y), dtype=np.float64)
    raw_plain = raw_time(hand, u, repeats)
    raw_dist = raw_time(mj, u, repeats)
    ev_hand = eval_time(hand, y, repeats)
    ev_mj = eval_time(mj, y, repeats)
    ev_ana = eval_time(ana, y, repeats)
    return [
        ("UVMS raw rollout, file model (s)", raw_plain),
        ("UVMS raw rollout, + 28 distance sensors (s)", raw_dist),
        ("  clearance sensors: raw with / raw without", raw_dist / raw_plain),
        ("UVMS evaluate, hand-written analytic (s)", ev_hand),
        ("UVMS evaluate, generic MuJoCo clearance (s)", ev_mj),
        ("UVMS evaluate, generic analytic clearance (s)", ev_ana),
        ("  generic MuJoCo: evaluate / its raw rollout", ev_mj / raw_dist),
        ("  generic MuJoCo: evaluate / raw rollout without clearance", ev_mj / raw_plain),
        ("  hand-written: evaluate / its raw rollout", ev_hand / raw_plain),
        ("  generic analytic / hand-written evaluate", ev_ana / ev_hand),
        ("  generic MuJoCo / hand-written evaluate", ev_mj / ev_hand),
    ]


def reacher_rows(samples: int, repeats: int) -> list[tuple[str, float]]:
    try:
        from ebmbd.envs import robots

        with_post = robots.reacher_post()
        free = robots.reacher_post(clearance=[])
    except ImportError as e:
        print(f"(reacher skipped: {e})")
        return []
    h, nu = with_post.decision_shape
    y = jnp.asarray(np.random.default_rng(0).normal(size=(samples, h, nu)), jnp.float32)
    u = np.asarray(jnp.repeat(with_post.actions(y), with_post.frame_skip, axis=-2), dtype=np.float64)
    raw_free, raw_post = raw_time(free, u, repeats), raw_time(with_post, u, repeats)
    ev_free, ev_post = eval_time(free, y, repeats), eval_time(with_post, y, repeats)
    return [
        ("reacher raw rollout, no clearance (s)", raw_free),
        ("reacher raw rollout, + 3 distance sensors (s)", raw_post),
        ("  clearance sensors: raw with / raw without", raw_post / raw_free),
        ("  generic: evaluate / its raw rollout", ev_post / raw_post),
        ("  generic: evaluate / raw rollout without clearance", ev_post / raw_free),
        ("  no clearance: evaluate / raw rollout", ev_free / raw_free),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=700)
    ap.add_argument("--horizon", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-reacher", action="store_true")
    args = ap.parse_args()
    print(f"jax {jax.__version__}, {len(jax.devices())} CPU device(s); samples {args.samples}")
    rows = uvms_rows(args.samples, args.horizon, args.repeats)
    if not args.no_reacher:
        rows += reacher_rows(args.samples, args.repeats)
    for name, v in rows:
        print(f"{name:62s} {v:8.3f}")


if __name__ == "__main__":
    main()
