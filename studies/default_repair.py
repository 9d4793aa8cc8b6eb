"""Research probe: a gradient-free local repair of the default's final iterate.

    PYTHONPATH=src python studies/default_repair.py --seeds 30 --verbose \\
        --families circles-cluttered/unicycle/dist-quad

Where the default EB-MBD does not arrive, its last iterate often does reach the target, but
through circles (``studies/default_trace.py``). This probe asks whether a local search from
that iterate can make it feasible and keep it near the target. After each solve it runs a
(1+N) evolution strategy on the decision: N = 350 candidates a round around the incumbent,
the noise white or smoothed over ℓ steps (``ebmbd.methods.mbd.correlated``), σ grown 1.5x
after a round that improves and shrunk 0.6x after one that does not (starting at 0.3), for
``--rounds`` rounds. Candidates are ranked by one of three keys:

* ``violation``: the constraint violation max(0, -min g) first, then J;
* ``violation-smooth``: the same with noise smoothed over ℓ = 10 steps;
* ``capped-smooth``: J's excess over the iterate's J plus 5 % |J| first, then the violation,
  then J (a repair that may not pay more than 5 % of the cost), smooth noise.

The repaired decision is the output where it is feasible; elsewhere the solver's output
stands. The rounds are evaluations beyond the solve's budget (50 rounds: half of it again).
Prints, per family and key, feasible % and arrived % of the solver's outputs and of the
repaired ones. TUNE seeds only.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import ebmbd
from ebmbd.envs import families as F
from ebmbd.methods.mbd import correlated

KEYS = {"violation": 0.0, "violation-smooth": 10.0, "capped-smooth": 10.0}


def repair(evaluate, x: jnp.ndarray, key: str, rounds: int, samples: int, seed: int) -> jnp.ndarray:
    """The incumbent after ``rounds`` rounds of the (1+N) strategy from ``x`` under ``key``;
    ``evaluate`` is the problem's (jitted) batch evaluation."""
    ell = KEYS[key]

    def rank(ev, j_cap):
        cost, g = (np.asarray(a, np.float64) for a in ev)
        violation = np.maximum(0.0, -np.min(g, axis=-1))
        excess = np.maximum(0.0, cost - j_cap) if key == "capped-smooth" else np.zeros_like(cost)
        return excess, violation, cost

    start = evaluate(x[None])
    j0 = float(np.asarray(start.cost)[0])
    j_cap = j0 + 0.05 * abs(j0)
    best = tuple(float(a[0]) for a in rank(start, j_cap))
    sigma, rng = 0.3, jax.random.PRNGKey(seed)
    for _ in range(rounds):
        rng, k = jax.random.split(rng)
        z = jax.random.normal(k, (samples, *x.shape), x.dtype)
        if ell > 0:
            z = correlated(z, ell)
        candidates = x[None] + sigma * z
        excess, violation, cost = rank(evaluate(candidates), j_cap)
        i = int(np.lexsort((cost, violation, excess))[0])
        if (excess[i], violation[i], cost[i]) < best:
            best, x, sigma = (excess[i], violation[i], cost[i]), candidates[i], sigma * 1.5
        else:
            sigma *= 0.6
    return x


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--families", default="circles-cluttered/unicycle/dist-quad")
    ap.add_argument("--seeds", type=int, default=10, help="number of tune seeds per family")
    ap.add_argument("--keys", default=",".join(KEYS))
    ap.add_argument("--rounds", type=int, default=50)
    ap.add_argument("--verbose", action="store_true", help="a line per seed and key")
    a = ap.parse_args()
    method = ebmbd.EBMBD(num_samples=350, num_steps=100, noise_correlation=0.0)
    keys = a.keys.split(",")
    for fam in a.families.split(","):
        tasks = [F.make_task(fam, s) for s in F.split_seeds("tune", a.seeds)]
        base, after = [], {k: [] for k in keys}
        for t in tasks:
            p = t.problem
            r = ebmbd.solve(p, method, t.seed, diagnostics=True)
            out = p.outputs(jnp.asarray(r.decision))
            d = float(np.linalg.norm(np.asarray(out["states"])[-1, :2] - t.target))
            base.append((bool(r.feasible), bool(r.feasible) and d <= t.threshold))
            iterate = jnp.asarray(np.asarray(r.history.iterates)[-1])
            evaluate = jax.jit(p.evaluate)  # compiled once per task, for every key
            for k in keys:
                x = repair(evaluate, iterate, k, a.rounds, method.num_samples, t.seed)
                margin = float(np.min(np.asarray(p.evaluate(x[None]).constraints)))
                dx = float(np.linalg.norm(np.asarray(p.outputs(x)["states"])[-1, :2] - t.target))
                after[k].append((True, dx <= t.threshold) if margin >= 0 else base[-1])
                if a.verbose:
                    print(
                        f"  seed {t.seed:3d} output feasible {base[-1][0]!s:5s} distance {d:5.2f}; "
                        f"repaired ({k}) margin {margin:7.3f} distance {dx:5.2f}",
                        flush=True,
                    )
        rows = [("solver output", base)] + [(f"repaired, {k}", v) for k, v in after.items()]
        for name, v in rows:
            f, arr = np.mean([x[0] for x in v]), np.mean([x[1] for x in v])
            print(f"{fam:40s} {name:28s} feasible {100 * f:5.1f} %  arrived {100 * arr:5.1f} %", flush=True)


if __name__ == "__main__":
    main()
