"""Cost of the per-step diagnostics: ``solve_batch(..., diagnostics=False)`` against ``True``.

The 2D task at Table I settings (``obstacles2d.methods()["eb-mbd"]``: 350 samples,
100 steps, H = 70), 50 seeds in one vectorised batch, both compiled in the same process
before timing. The runs are interleaved (off, on, off, on, ...) so drifts in machine load
hit both alike, and the spread between repeats of the *same* setting is printed as the
noise floor against which "costs nothing measurable" is judged.

It also counts how often the problem's batch evaluator is traced into each compiled
program: the off path must contain exactly the one evaluation per step the algorithm
needs (plus the final one), the on path one more per step (the iterate's g and J).

    /work/venv/bin/python benchmarks/diagnostics_overhead.py [--repeats 3] [--seeds 50]
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax

import ebmbd
from ebmbd.envs import obstacles2d


class CountingProblem:
    """Delegates to a problem and counts how many times ``evaluate`` is traced or called."""

    def __init__(self, problem):
        self._p = problem
        self.decision_shape = problem.decision_shape
        self.batch_sizes: list[int] = []

    def evaluate(self, decisions):
        self.batch_sizes.append(int(decisions.shape[0]))
        return self._p.evaluate(decisions)

    def outputs(self, decision):
        return self._p.outputs(decision)

    def __getattr__(self, name):
        return getattr(self._p, name)


def traced_evaluations(problem, method, diagnostics: bool) -> dict[int, int]:
    """How often ``evaluate`` is traced while compiling a solve, by batch size.

    Batch size N = ``num_samples`` is the per-step sample evaluation, 1 the per-step
    iterate evaluation of the diagnostics, 2 the final (iterate, best sample) check.
    """
    counting = CountingProblem(problem)
    ebmbd.solve_batch(counting, method, seeds=range(2), diagnostics=diagnostics)
    out: dict[int, int] = {}
    for n in counting.batch_sizes:
        out[n] = out.get(n, 0) + 1
    return dict(sorted(out.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per setting (default 3)")
    ap.add_argument("--seeds", type=int, default=50, help="trajectories per batch (default 50)")
    args = ap.parse_args()
    if args.repeats < 2 or args.seeds < 1:
        raise SystemExit("need --repeats >= 2 and --seeds >= 1")

    problem = obstacles2d.problem()
    method = obstacles2d.methods()["eb-mbd"]
    seeds = range(args.seeds)
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {args.seeds} seeds, {args.repeats} repeats")
    print(f"method: {method}")

    for diag in (False, True):  # compile both, and warm up once
        res = ebmbd.solve_batch(problem, method, seeds=seeds, diagnostics=diag)
        print(f"diagnostics={diag!s:5}: compile {res.compile_s:.1f} s")

    times = {False: [], True: []}
    for _ in range(args.repeats):
        for diag in (False, True):
            t0 = time.perf_counter()
            ebmbd.solve_batch(problem, method, seeds=seeds, diagnostics=diag)
            times[diag].append(time.perf_counter() - t0)

    off, on = times[False], times[True]
    med_off, med_on = statistics.median(off), statistics.median(on)
    print("batch wall time (s), per repeat:")
    print("  off: " + " ".join(f"{t:.3f}" for t in off))
    print("  on:  " + " ".join(f"{t:.3f}" for t in on))
    print(f"median off {med_off:.3f} s ({1e3 * med_off / args.seeds:.2f} ms/trajectory)")
    print(f"median on  {med_on:.3f} s ({1e3 * med_on / args.seeds:.2f} ms/trajectory)")
    print(f"ratio on/off (medians): {med_on / med_off:.3f}; (minima): {min(on) / min(off):.3f}")
    spread = (max(off) - min(off)) / med_off
    print(f"noise floor: off-run spread (max - min) / median = {100 * spread:.1f} %")

    n_off = traced_evaluations(problem, method, False)
    n_on = traced_evaluations(problem, method, True)
    print(
        f"evaluate() traced while compiling, {{batch size: times}}: off {n_off}, on {n_on} "
        f"(N = {method.num_samples}: the samples of a step; 1: the iterate, diagnostics only; "
        "2: the final check)"
    )
    h = ebmbd.solve_batch(problem, method, seeds=range(2)).history
    print(
        "recorded per step with diagnostics off: alive_fraction, feasible_fraction, nan_fraction, best_cost, "
        "mean_cost, offset, hardness; iterate_margin/iterate_cost/iterates are None: "
        f"{h.iterate_margin is None and h.iterate_cost is None and h.iterates is None}"
    )


if __name__ == "__main__":
    main()
