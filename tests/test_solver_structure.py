"""The compiled solve holds the problem's evaluation once (the final pair is evaluated in a final
pass through the loop's own call site) and gives the results of the earlier structure: a loop of
S steps, then the final iterate and the best late sample evaluated on their own."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import point_problem

import ebmbd
from ebmbd.barriers import aggregate_margin
from ebmbd.methods.base import feasible_mask
from ebmbd.solver import _keys, output_rule, run, sanitize


class CountingProblem:
    """A problem that counts how often its ``evaluate`` is traced (called in Python); each
    call is a jitted ``counted_evaluate``, so a program's jaxpr names each call site."""

    def __init__(self, base):
        self.base = base
        self.decision_shape = base.decision_shape
        self.calls = 0

    def evaluate(self, decisions):
        self.calls += 1

        def counted_evaluate(d):
            return self.base.evaluate(d)

        return jax.jit(counted_evaluate)(decisions)

    def outputs(self, decision):
        return self.base.outputs(decision)


def _circle(x):
    return jnp.sum((x - 1.5) ** 2) - 0.5**2  # a disc of radius 0.5 on the way to (3, 3)


def _traces(method, diagnostics=False) -> int:
    problem = CountingProblem(point_problem(_circle, horizon=6))
    jax.jit(partial(run, problem, method, diagnostics=diagnostics)).lower(_keys([0])[0])
    return problem.calls


def _sites(method, diagnostics=False) -> int:
    problem = CountingProblem(point_problem(_circle, horizon=6))
    jaxpr = jax.make_jaxpr(partial(run, problem, method, diagnostics=diagnostics))(_keys([0])[0])
    return str(jaxpr).count("name=counted_evaluate")


@pytest.mark.parametrize(
    "method",
    [
        ebmbd.MBD(num_samples=8, num_steps=3),
        ebmbd.EBMBD(num_samples=8, num_steps=3, barrier=ebmbd.EmergingBarrier(c_max=0.3)),
        ebmbd.EBMBD(num_samples=8, num_steps=3),
        ebmbd.MPPI(num_samples=8, num_steps=3),
    ],
    ids=type,
)
def test_the_compiled_solve_traces_evaluate_once(method):
    assert _traces(method) == 1
    assert _sites(method) == 1
    # diagnostics evaluate the iterate at each step: a second site, by request
    assert _sites(method, diagnostics=True) == 2


def test_one_sample_a_step_evaluates_the_final_pair_after_the_loop():
    assert _sites(ebmbd.MBD(num_samples=1, num_steps=3)) == 2
    res = ebmbd.solve(point_problem(_circle, horizon=6), ebmbd.MBD(num_samples=1, num_steps=3), 0)
    assert res.history.best_cost.shape == (3,)


def previous_run(problem, method, key):
    """The solver's earlier structure: S steps in a scan, then ``evaluate`` of the final pair."""
    shape = tuple(problem.decision_shape)
    num_steps = method.num_steps
    window_start = num_steps - max(1, math.ceil(method.fallback_window * num_steps))
    key, init_key = jax.random.split(key)
    state = method.init(shape, init_key)
    dtype = method.iterate(state).dtype

    def body(carry, k):
        state, key, best_cost, best_x = carry
        key, sample_key = jax.random.split(key)
        samples = method.sample(state, k, sample_key, shape)
        ev, nan = sanitize(problem.evaluate(samples))
        cand = jnp.where(feasible_mask(ev) & (k >= window_start), ev.cost, jnp.inf)
        i = jnp.argmin(cand)
        better = cand[i] < best_cost
        best_cost = jnp.where(better, cand[i], best_cost)
        best_x = jnp.where(better, samples[i], best_x)
        state, alive = method.step(state, k, samples, ev, problem)
        alive = alive & ~nan
        return (state, key, best_cost, best_x), jnp.min(jnp.where(alive, ev.cost, jnp.inf))

    init = (state, key, jnp.asarray(jnp.inf, dtype), jnp.zeros(shape, dtype))
    (state, _, best_cost, best_x), best = jax.lax.scan(body, init, jnp.arange(num_steps))
    final = method.iterate(state)
    ev, _ = sanitize(problem.evaluate(jnp.stack([final, best_x])))
    margins = aggregate_margin(ev.constraints)
    use_best, feasible, status = output_rule(
        ev.cost[0], margins[0], ev.cost[1], margins[1], jnp.isfinite(best_cost), method.output_rule
    )
    pick = jnp.where(use_best, 1, 0)
    return {
        "decision": jnp.where(use_best, best_x, final),
        "cost": ev.cost[pick],
        "margin": margins[pick],
        "feasible": feasible,
        "status": status,
        "best_cost": best,
    }


@pytest.mark.parametrize(
    "method",
    [
        ebmbd.MBD(num_samples=16, num_steps=8, output_rule="lowest-cost"),
        ebmbd.EBMBD(num_samples=16, num_steps=8, barrier=ebmbd.EmergingBarrier(c_max=0.3)),
    ],
    ids=type,
)
def test_results_equal_the_previous_structure(method):
    """The same samples, steps and final pair: equal results on a small 2D problem.

    XLA compiles the new loop body (with its final pass) into a different program, so
    float32 results may differ by rounding; here they agree to 1e-5, and the status, the
    feasibility and every step's best cost agree exactly.
    """
    problem = point_problem(_circle, horizon=6)
    for seed in range(4):
        key = _keys([seed])[0]
        new = jax.jit(partial(run, problem, method))(key)
        old = jax.jit(partial(previous_run, problem, method))(key)
        for name in ("status", "feasible"):
            assert int(new[name]) == int(old[name]), (seed, name)
        for name in ("decision", "cost", "margin"):
            np.testing.assert_allclose(new[name], old[name], rtol=1e-5, atol=1e-5, err_msg=name)
        np.testing.assert_allclose(new["history"]["best_cost"], old["best_cost"], rtol=1e-5)
        assert new["history"]["best_cost"].shape == (method.num_steps,)
