"""Research probe: overlap each rollout piece of ``evaluate_live`` with the clearance of the last.

    PYTHONPATH=src python studies/uvms_overlap.py --samples 700 --steps 120 --repeats 2

``UVMSProblem.evaluate_live`` runs piece k's rollout (MuJoCo, every core), then piece k's
clearance and stage costs (XLA, one core) while MuJoCo waits. Here one ordered
``io_callback`` per piece waits for piece k's rollout, starts piece k+1's on a background
thread and returns piece k's sensor readings, so XLA computes piece k's clearance while
piece k+1 is simulated. The price: piece k+1 starts before piece k's deaths are known, so
a sample is simulated one piece past the piece it died in (its readings are masked out:
J and g of the samples that stay alive are those of ``evaluate_live``).

Prints, per repeat, the raw rollout of every sample, the library's skipping solve and the
overlapping solve (seeds 1, 2, ...), their ratios, whether they succeed, and the wall time
spent in the pieces' rollouts (``segment_numpy``) in each solve.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import io_callback

import ebmbd
from ebmbd.envs import uvms
from ebmbd.envs.uvms import task
from ebmbd.problems import Evaluation

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
from uvms_rollout import raw_rollouts  # noqa: E402


class _Pipeline:
    """Host side: one background rollout at a time; the full physics states stay on the host."""

    def __init__(self, backend):
        self.backend = backend
        self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
        self.job = None
        self.states = None

    def start(self, ctrl: np.ndarray, rows: np.ndarray, steps: int) -> None:
        self.job = self.pool.submit(self.backend.segment_numpy, ctrl, self.states, rows, np.float32, steps)

    def begin(self, ctrl, rows, steps) -> None:
        """Start the first piece from x_0, for the ``rows`` asked for."""
        self.states = np.repeat(self.backend.initial_state, rows.shape[0], axis=0)
        self.start(np.asarray(ctrl), np.asarray(rows, bool), int(steps))

    def exchange(self, ctrl_next, alive, steps_next):
        """Wait for piece k, start piece k+1 (rows ``alive``), return piece k's readings."""
        sens, self.states = self.job.result()
        if int(steps_next) > 0:
            self.start(np.asarray(ctrl_next), np.asarray(alive, bool), int(steps_next))
        return sens


@dataclasses.dataclass(frozen=True)
class OverlapUVMS(uvms.UVMSProblem):
    """``UVMSProblem`` whose skipping evaluation overlaps piece k+1's rollout with piece k's clearance."""

    def evaluate_live(self, decisions, dead_below):
        u = self.actions(decisions)
        lead, h = u.shape[:-2], u.shape[-2]
        if len(lead) != 1:
            return super().evaluate_live(decisions, dead_below)
        threshold = jnp.broadcast_to(jnp.asarray(dead_below, u.dtype), lead)
        needed = threshold < jnp.inf
        rows = lead[0]
        segments = min(self.segments, rows * (h + 1) // max(1, self.min_piece_steps)) if self.skip_dead else 1
        if segments <= 1:
            return super().evaluate_live(decisions, dead_below)
        pipe = _PIPES.get(id(self.backend)) or _PIPES.setdefault(id(self.backend), _Pipeline(self.backend))
        length = -(-(h + 1) // segments)
        pieces = -(-(h + 1) // length)
        steps = length * pieces
        nu = u.shape[-1]
        ns = self.backend.model.nsensordata
        ctrl = jnp.concatenate([u, jnp.zeros((*lead, steps - h, nu), u.dtype)], axis=-2)
        ctrl = jnp.moveaxis(ctrl.reshape(*lead, pieces, length, nu), -3, 0)  # (P, N, L, nu)
        valid = jnp.asarray([min(length, h + 1 - i * length) for i in range(pieces)], jnp.int32)
        ctrl_next = jnp.concatenate([ctrl[1:], jnp.zeros_like(ctrl[:1])], axis=0)
        valid_next = jnp.concatenate([valid[1:], jnp.zeros((1,), jnp.int32)])
        t = jnp.arange(length)
        shape = jax.ShapeDtypeStruct((rows, length, ns), u.dtype)

        def piece(alive, xs):
            c_next, n, n_next = xs
            # alive: through piece k-1; piece k was simulated for the rows alive through k-2.
            sens = io_callback(pipe.exchange, shape, c_next, alive, n_next, ordered=True)
            simulated = alive[..., None] & (t < n)
            g = jnp.where(simulated[..., None], task.clearance(sens, self.geometry), jnp.inf)
            g = jnp.min(g, axis=-2)
            terms = jnp.where(simulated, task.stage_terms(sens, self.geometry), 0.0)
            alive = alive & jnp.all(g > threshold[..., None], axis=-1)
            return alive, (g, terms)

        io_callback(pipe.begin, None, ctrl[0], needed, valid[0], ordered=True)
        xs = (ctrl_next, valid, valid_next)
        _, (g, terms) = jax.lax.scan(piece, needed, xs)
        terms = jnp.moveaxis(terms, 0, -2).reshape(*lead, steps)[..., : h + 1]
        cost = task.cost_from_terms(terms, u, self.control_weights)
        return Evaluation(cost, jnp.min(g, axis=0))


_PIPES: dict = {}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=700)
    p.add_argument("--steps", type=int, default=120)
    p.add_argument("--repeats", type=int, default=2)
    a = p.parse_args()
    base = uvms.problem(horizon=100)
    overlap = OverlapUVMS(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base)})
    method = dataclasses.replace(uvms.methods()["eb-mbd"], num_samples=a.samples, num_steps=a.steps)
    print(f"{os.cpu_count()} cores, jax {jax.__version__}; {a.samples} samples x {a.steps} steps", flush=True)
    rollout_s = [0.0]
    segment = base.backend.segment_numpy  # the two problems share the backend

    def timed_segment(*args, **kwargs):
        t0 = time.perf_counter()
        out = segment(*args, **kwargs)
        rollout_s[0] += time.perf_counter() - t0
        return out

    base.backend.segment_numpy = timed_segment
    for prob in (base, overlap):
        ebmbd.solve(prob, method, seed=0)  # compile
    raw, lib, ovl = [], [], []
    for r in range(a.repeats):
        raw.append(raw_rollouts(base, a.samples, a.steps))
        rollout_s[0] = 0.0
        s1 = ebmbd.solve(base, method, seed=1 + r)
        lib_rollouts, rollout_s[0] = rollout_s[0], 0.0
        s2 = ebmbd.solve(overlap, method, seed=1 + r)
        lib.append(float(s1.runtime_s))
        ovl.append(float(s2.runtime_s))
        same = np.allclose(np.asarray(s1.decision), np.asarray(s2.decision), atol=1e-5)
        print(
            f"seed {1 + r}: raw {raw[-1]:.2f} s, library {lib[-1]:.2f} s ({lib[-1] / raw[-1]:.3f}x), "
            f"overlap {ovl[-1]:.2f} s ({ovl[-1] / raw[-1]:.3f}x); success {bool(s1.success)} / "
            f"{bool(s2.success)}; same plan {same}; time in the pieces' rollouts {lib_rollouts:.2f} s / "
            f"{rollout_s[0]:.2f} s",
            flush=True,
        )
    print(
        f"best of {a.repeats}: library {min(lib) / min(raw):.3f}x raw, overlap {min(ovl) / min(raw):.3f}x raw"
    )


if __name__ == "__main__":
    main()
