"""When UVMS samples die: the share of the steps a skipping rollout simulates, per piece count.

Solves Table II's EB-MBD (fixed emerging schedule) on the native backend with every sample
simulated to the horizon, and records, at every step, the first state at which each sample's
clearance is at or below the dead level -c_s (``Method.dead_threshold``). From these it prints
the share of the rollout steps that ``UVMSProblem(skip_dead=True, segments=K)`` simulates
(a sample runs to the end of the piece holding that state), for several K, and the share with
one-step pieces (the least any piece count can reach). Counts only: no timing.

Usage::

    python benchmarks/uvms_death_times.py                           # fast budget, seeds 1 and 2
    python benchmarks/uvms_death_times.py --samples 700 --steps 120 # the paper's budget
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import ebmbd
from ebmbd.envs import uvms
from ebmbd.envs.uvms import task
from ebmbd.problems import Evaluation


@dataclasses.dataclass(frozen=True, eq=False)
class _Recording(uvms.UVMSProblem):
    """The full evaluation, reporting each sample's first dead state to ``record``."""

    record: list = dataclasses.field(default_factory=list)

    def evaluate_live(self, decisions, dead_below):
        u = self.actions(decisions)
        sens = self.backend.sensordata(u)
        g = task.clearance(sens, self.geometry)
        dead = jnp.min(g, -1) <= dead_below
        first = jnp.where(jnp.any(dead, -1), jnp.argmax(dead, -1), g.shape[-2])
        jax.debug.callback(lambda f: self.record.append(np.asarray(f)), first)
        cost = task.trajectory_cost(sens, u, self.geometry, self.control_weights)
        return Evaluation(cost, jnp.min(g, -2))


def main() -> None:
    default = uvms.methods()["eb-mbd"]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=default.num_samples)
    p.add_argument("--steps", type=int, default=default.num_steps)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    a = p.parse_args()
    base = uvms.problem()
    problem = _Recording(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base)})
    method = dataclasses.replace(default, num_samples=a.samples, num_steps=a.steps)
    for seed in a.seeds:
        res = ebmbd.solve(problem, method, seed=seed)
        print(f"seed {seed}: success {bool(res.success)}")
    first = np.stack(problem.record[-len(a.seeds) * a.steps :])  # (seeds x steps, samples)
    states = base.horizon + 1
    print(f"{a.samples} samples x {a.steps} steps: {100 * np.mean(first < states):.1f} % of the samples die")
    for pieces in (2, 5, 10, 20, states):
        length = -(-states // pieces)
        simulated = np.minimum((first // length + 1) * length, states)
        label = "one-step pieces" if pieces == states else f"segments={pieces:<3d}"
        print(f"{label}: {100 * simulated.mean() / states:.1f} % of the steps simulated")


if __name__ == "__main__":
    main()
