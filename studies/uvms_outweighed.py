"""Could UVMS rollouts also stop for samples *certain to be outweighed*, not only the dead?

``UVMSProblem.evaluate_live`` stops simulating a sample once it is dead for good (g <= -c_s: its
weight is exactly 0). A sample that stays alive has weight exactly 0 in float32 too when its
augmented cost Ĵ = J + b exceeds the step's best by more than about 104 λ (exp underflows). This
probe measures how many rollout steps a rigorous rule of that kind would save, on the samples of a
real solve of Table II's EB-MBD (``uvms.methods()["eb-mbd"]``, ``--samples`` x ``--steps``):

* after each piece of ``evaluate_live`` (10 at the paper's budget), a lower bound on a sample's
  final Ĵ is known: the stage costs of the states simulated so far, its whole control effort (known from the
  controls) and the barrier of its running minimum clearance (b only grows as g falls); the
  terminal cost is bounded below by 0;
* an upper bound U on the step's best Ĵ is the best Ĵ of K = 8 *leaders* (the samples with the
  lowest bound after the first piece), simulated to the horizon first;
* a sample would stop after a piece where its lower bound exceeds U + 120 λ (a margin over 104 λ
  for float32 rounding), or where it died.

For every step it rolls out all samples to the horizon on the host (NumPy clearance), so it is
slow (a few minutes at the paper's budget). It prints the share of every sample's full rollout
that the dead-only rule simulates and that the rule with outweighed samples simulates, and checks
that no sample the rule would stop has a non-negligible weight.

Usage::

    python studies/uvms_outweighed.py --samples 700 --steps 120 --seed 1
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import ebmbd
from ebmbd.envs import uvms
from ebmbd.envs.uvms import geometry, task

LEADERS = 8
MARGIN = 120.0  # in units of λ


def step_shares(
    problem, samples: np.ndarray, offset: float, lam: float, mu: float
) -> tuple[int, int, int, int]:
    """(all steps, dead-only steps, dead-or-outweighed steps, stopped samples with weight) for one step."""
    geo = problem.geometry
    u = np.asarray(problem.actions(jnp.asarray(samples)), np.float64)
    sens = problem.backend.rollout_numpy(u, with_qpos=False, dtype=np.float32)[0]
    g = task.clearance(sens, geo, xp=geometry.HOST_NUMPY).min(-1)  # (N, T): min over the parts
    terms = np.asarray(task.stage_terms(jnp.asarray(sens), geo), np.float64)  # (N, T)
    effort = np.linalg.norm(u * problem.control_weights, axis=-1).sum(-1)
    cost = terms[:, :-1].sum(-1) + effort + 100.0 * terms[:, -1]

    def barrier(margin):
        relaxed = margin + offset
        return np.where(relaxed > 0, -mu * np.log(np.where(relaxed > 0, relaxed, 1.0)), np.inf)

    j_hat = cost + barrier(g.min(-1))
    n, t = g.shape
    pieces = max(1, min(problem.segments, n * t // max(1, problem.min_piece_steps)))  # as evaluate_live
    length = -(-t // pieces)
    ends = [min((p + 1) * length, t) for p in range(-(-t // length))]
    running = np.minimum.accumulate(g, axis=1)
    stage_sums = np.cumsum(terms[:, :-1], axis=1)

    def lower(p):  # a lower bound on Ĵ from the states of pieces 0..p
        e = ends[p]
        if e == t:
            return j_hat
        return stage_sums[:, e - 1] + effort + barrier(running[:, e - 1])

    dead_after = np.full(n, len(ends) - 1)
    for i in range(n):
        hits = [p for p, e in enumerate(ends) if running[i, e - 1] <= -offset]
        if hits:
            dead_after[i] = hits[0]
    first = lower(0)
    leaders = np.argsort(np.where(np.isfinite(first), first, np.inf))[:LEADERS]
    best_leader = np.min(j_hat[leaders])
    stop_after = dead_after.copy()
    if np.isfinite(best_leader):
        bounds = [lower(p) for p in range(len(ends))]
        for i in set(range(n)) - set(leaders.tolist()):
            for p in range(dead_after[i]):
                if bounds[p][i] > best_leader + MARGIN * lam:
                    stop_after[i] = p
                    break
    alive = np.isfinite(j_hat)
    stopped = stop_after < dead_after
    weighty = stopped & alive & ((j_hat - np.min(j_hat[alive], initial=np.inf)) / lam < 104.0)
    return n * t, sum(ends[d] for d in dead_after), sum(ends[d] for d in stop_after), int(weighty.sum())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=700)
    p.add_argument("--steps", type=int, default=120)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    problem = uvms.problem()
    method = dataclasses.replace(uvms.methods()["eb-mbd"], num_samples=a.samples, num_steps=a.steps)
    lam, mu = float(method.temperature), float(method.barrier.mu)
    totals = np.zeros(4)

    def record(samples, level):
        offset = -float(np.asarray(level)[0])
        if np.isfinite(offset):  # the reverse steps (the final pass has levels +-inf)
            totals[:] += step_shares(problem, np.asarray(samples), offset, lam, mu)

    @dataclasses.dataclass(frozen=True, eq=False)
    class Recording:
        inner: object

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def evaluate_live(self, decisions, dead_below):
            jax.debug.callback(record, decisions, dead_below)
            return self.inner.evaluate_live(decisions, dead_below)

    res = ebmbd.solve(Recording(problem), method, seed=a.seed)
    print(f"{a.samples} samples x {a.steps} steps, seed {a.seed}: success {bool(res.success)}")
    print(
        f"simulated share of every sample's full rollout: dead only {totals[1] / totals[0]:.4f}, "
        f"dead or outweighed {totals[2] / totals[0]:.4f}; stopped samples with a weight: {int(totals[3])}"
    )


if __name__ == "__main__":
    main()
