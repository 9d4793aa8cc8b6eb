"""Research probe: where the default does not arrive, is there a cheaper plan that does?

    PYTHONPATH=src python studies/arrival_vs_cost.py --family circles-cluttered/unicycle/dist-quad \
        --records runs/suite-60-variants

For every task of ``--family`` whose record (from ``ebmbd reproduce suite``, the default
``eb-mbd``) is feasible but did not arrive, this searches for feasible plans that arrive and
compares their cost J, the task's own cost, with the default's. The search solves the task
with the default EB-MBD on a *modified* cost, J + w‖p_H - p_r‖ (w = ``--weights``, a pull
to the target that J itself lacks), at 350 samples from ``--restarts`` seeds and at 3500
samples from one, plus the unmodified task at 3500 samples (seed = task seed). Every plan
found is rolled out again and checked in NumPy float64 (``ebmbd.envs.families_check``);
its J is the unmodified task's, evaluated by the task itself.

Prints one line per task: the default's J and final distance, the length of the shortest
obstacle-free path from the start to the arrival disc on a 0.05 grid (8-connected, so a
slight overestimate) against the farthest the dynamics can travel in H steps (0.3 H), then
the cheapest feasible arriving plan found (its J, final distance and the search that found it), and whether it
is cheaper than the default's plan. A task where every arriving plan costs more than the
default's plan is one where J itself prefers to stop short, as far as this search can tell.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

import ebmbd
from ebmbd.envs import families as F
from ebmbd.envs import families_check
from ebmbd.problems import Evaluation


@dataclass(frozen=True, eq=False)
class TerminalPull:
    """``task`` with J + ``weight`` ‖p_H - p_r‖ as its cost; the same constraint."""

    task: F.ObstacleTask
    weight: float

    @property
    def decision_shape(self):
        return self.task.decision_shape

    def evaluate(self, decisions):
        ev = self.task.evaluate(decisions)
        states = self.task.rollout(decisions / self.task.action_scale)
        d = jnp.linalg.norm(states[..., -1, :2] - jnp.asarray(self.task.target, decisions.dtype), axis=-1)
        return Evaluation(ev.cost + self.weight * d, ev.constraints)

    def outputs(self, decision):
        return self.task.outputs(decision)


def grid_path_length(task: F.Task, res: float = 0.05) -> float:
    """Shortest 8-connected path through free grid cells (signed distance > 0) to the arrival disc."""
    lo = np.minimum(task.start, task.target) - 3.0
    hi = np.maximum(task.start, task.target) + 3.0
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], res), np.arange(lo[1], hi[1], res), indexing="ij")
    free = F.numpy_distances(np.stack([gx, gy], -1), task.circles, task.boxes).min(-1) > 0.0
    nx, ny = free.shape
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, lengths = [], [], []
    for a, b, step in (
        ((slice(0, nx - 1), slice(None)), (slice(1, nx), slice(None)), 1.0),
        ((slice(None), slice(0, ny - 1)), (slice(None), slice(1, ny)), 1.0),
        ((slice(0, nx - 1), slice(0, ny - 1)), (slice(1, nx), slice(1, ny)), np.sqrt(2.0)),
        ((slice(0, nx - 1), slice(1, ny)), (slice(1, nx), slice(0, ny - 1)), np.sqrt(2.0)),
    ):
        ok = free[a] & free[b]
        rows.append(idx[a][ok])
        cols.append(idx[b][ok])
        lengths.append(np.full(int(ok.sum()), res * step))
    edges = (np.concatenate(rows), np.concatenate(cols))
    graph = coo_matrix((np.concatenate(lengths), edges), (nx * ny,) * 2)
    start = idx[int(round((task.start[0] - lo[0]) / res)), int(round((task.start[1] - lo[1]) / res))]
    dist = dijkstra(graph.tocsr(), directed=False, indices=start).reshape(nx, ny)
    return float(np.min(dist[np.hypot(gx - task.target[0], gy - task.target[1]) <= task.threshold]))


def plans(task: F.Task, weights: list[float], restarts: int):
    """(search label, decision (H, 2)) of every plan the search returns."""
    found = []
    searches = [(f"w={w:g}, 350 samples, seed {s}", TerminalPull(task.problem, w), 350, s)
                for w in weights for s in range(restarts)]  # fmt: skip
    searches += [(f"w={w:g}, 3500 samples", TerminalPull(task.problem, w), 3500, task.seed) for w in weights]
    searches.append(("J, 3500 samples", task.problem, 3500, task.seed))
    batched: dict = {}
    for label, problem, n, seed in searches:
        batched.setdefault((id(problem), n), (problem, n, []))[2].append((label, seed))
    for problem, n, runs in batched.values():
        method = ebmbd.EBMBD(num_samples=n, num_steps=100, noise_correlation=0.0)
        res = ebmbd.solve_batch(problem, method, seeds=[s for _, s in runs])
        for i, (label, _) in enumerate(runs):
            found.append((label, np.asarray(res.actions[i]) * task.problem.action_scale))
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--family", required=True)
    ap.add_argument("--records", required=True, help="an `ebmbd reproduce suite` output directory")
    ap.add_argument("--method", default="eb-mbd")
    ap.add_argument("--weights", default="100", help="comma-separated terminal pulls w")
    ap.add_argument("--restarts", type=int, default=4)
    a = ap.parse_args()
    weights = [float(w) for w in a.weights.split(",")]
    stem = a.family.replace("/", "_")
    recs = sorted(Path(a.records, "records").glob(f"{stem}__{a.method}__seed*.json"))
    if not recs:
        raise SystemExit(f"no records {stem}__{a.method}__seed*.json in {a.records}/records")
    missed = cheaper = 0
    for path in recs:
        rec = json.loads(path.read_text())
        if not (rec["feasible_numpy"] and rec["final_distance"] > rec["threshold"]):
            continue
        missed += 1
        task = F.make_task(a.family, int(rec["seed"]))
        best = None
        for label, y in plans(task, weights, a.restarts):
            u = y / task.problem.action_scale
            ok, _ = families_check.feasible(task, {"actions": u})
            dist = families_check.final_distance(task, u)
            if not (ok and dist <= task.threshold):
                continue
            j = float(task.problem.evaluate(jnp.asarray(y, jnp.float32)[None]).cost[0])
            if best is None or j < best[0]:
                best = (j, dist, label)
        head = (
            f"seed {rec['seed']:3d}: default J {rec['cost']:8.2f}, "
            f"final distance {rec['final_distance']:.2f}, "
            f"path {grid_path_length(task):5.2f} of {0.3 * task.horizon:g}"
        )
        if best is None:
            print(f"{head}; no feasible arriving plan found", flush=True)
            continue
        cheaper += best[0] < rec["cost"]
        verdict = "cheaper: the default missed it"
        if best[0] >= rec["cost"]:
            verdict = "dearer: J prefers stopping short"
        found = f"best arriving J {best[0]:8.2f} (final distance {best[1]:.2f}, {best[2]})"
        print(f"{head}; {found}: {verdict}", flush=True)
    print(f"{missed} feasible plans that did not arrive; a cheaper arriving plan was found for {cheaper}")


if __name__ == "__main__":
    main()
