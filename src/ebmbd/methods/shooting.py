"""Single-shooting NLP baseline: SciPy's SLSQP on the decision, JAX gradients, several starts.

Unlike :class:`ebmbd.DirectNLP`, which needs a CasADi model of the task, this solver
uses nothing but the problem protocol, so it runs on every problem whose ``evaluate``
is differentiable JAX (``ebmbd.TrajectoryProblem``, ``ebmbd.Problem``, the suite's
families; not native MuJoCo rollouts)::

    min_y  J(y)   s.t.  g_j(y) >= 0  for every constraint entry j

with J and g the first row of ``problem.evaluate(y[None])``: for trajectory problems
each entry is the minimum over the states x_0..x_H, so g is continuous but only
piecewise differentiable (its gradient is the one at the active state). SLSQP starts
from ``starts`` draws y ~ N(0, ``init_std``²) of the seed (not from y = 0, where the
paper's point mass has a zero gradient), and from ``init(problem, seed)`` first when
given (a warm start, e.g. a sampling method's plan); every start's answer is
re-evaluated with ``problem.evaluate`` in the solver's float32 and
the cheapest feasible one is returned (otherwise the one with the largest margin).

The objective handed to SLSQP is J / max(|J(y_start)|, 1e-12), so that its
convergence test does not depend on the cost's units.
"""

from __future__ import annotations

import contextlib
import math
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize

from ebmbd.barriers import aggregate_margin
from ebmbd.methods.base import positive_float, positive_int
from ebmbd.result import STATUS_INFEASIBLE, STATUS_ITERATE, History, SolveResult

_FUNCTIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def shooting_functions(evaluate: Callable, outputs: Callable) -> tuple:
    """Jitted functions of ``(params, y)`` for :meth:`ShootingNLP.solve_with`.

    ``evaluate(params, decisions)`` is an ``Evaluation`` of a batch, ``outputs(params, y)``
    the problem's outputs of one decision. Returns (value_and_grad J, g, Jacobian of g,
    final) with ``final(params, y) -> (J, margin, outputs)``; bind ``params`` with
    ``functools.partial``.
    """

    def cost(params, y):
        return evaluate(params, y[None]).cost[0]

    def cons(params, y):
        return evaluate(params, y[None]).constraints[0]

    def final(params, y):
        ev = evaluate(params, y[None])
        return ev.cost[0], aggregate_margin(ev.constraints)[0], outputs(params, y)

    return (
        jax.jit(jax.value_and_grad(cost, argnums=1)),
        jax.jit(cons),
        jax.jit(jax.jacrev(cons, argnums=1)),
        jax.jit(final),
    )


def _functions(problem):
    """:func:`shooting_functions` of ``problem`` (no parameters), cached per problem."""
    try:
        hit = _FUNCTIONS.get(problem)
    except TypeError:
        hit = None
    if hit is not None:
        return hit
    fns = shooting_functions(lambda _, d: problem.evaluate(d), lambda _, y: problem.outputs(y))
    fns = tuple(partial(f, ()) for f in fns)
    with contextlib.suppress(TypeError):  # not weakly referenceable: not cached
        _FUNCTIONS[problem] = fns
    return fns


@dataclass(frozen=True)
class ShootingNLP:
    """Single shooting solved by SLSQP from several starts (see the module docstring).

    Attributes:
        starts: number of random SLSQP starts per solve.
        init_std: standard deviation of the random starts' decisions.
        init: ``None`` or a callable ``(problem, seed) -> decision``, one more start, tried first.
        max_iter: SLSQP's iteration limit per start.
        tol: SLSQP's ``ftol`` on the normalised objective.
    """

    starts: int = 4
    init_std: float = 1.0
    init: Callable[[Any, int], Any] | None = None
    max_iter: int = 200
    tol: float = 1e-6

    name: ClassVar[str] = "shooting-nlp"

    def __post_init__(self):
        positive_int("starts", self.starts)
        positive_float("init_std", self.init_std)
        positive_int("max_iter", self.max_iter)
        positive_float("tol", self.tol)
        if self.init is not None and not callable(self.init):
            raise ValueError(
                f"init must be None or a callable (problem, seed) -> decision, got {self.init!r}"
            )

    def check_problem(self, problem: Any) -> None:
        for attr in ("decision_shape", "evaluate", "outputs"):
            if not hasattr(problem, attr):
                raise TypeError(
                    f"ShootingNLP needs an ebmbd problem; {type(problem).__name__} has no {attr!r}"
                )
        try:
            jax.eval_shape(jax.grad(lambda y: problem.evaluate(y[None]).cost[0]), _zeros(problem))
        except Exception as err:  # a host callback or non-JAX code cannot be differentiated
            raise TypeError(
                f"ShootingNLP needs a problem whose evaluate is differentiable JAX; {type(problem).__name__} "
                f"is not ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}). "
                "Use a sampling method such as ebmbd.EBMBD instead"
            ) from None

    def solve(self, problem: Any, seed: int = 0) -> SolveResult:
        """The best of ``starts`` SLSQP runs for ``seed``; a scalar SolveResult."""
        self.check_problem(problem)
        return _result([self._solve_one(problem, int(seed))], batch=False)

    def solve_batch(self, problem: Any, seeds) -> SolveResult:
        """One multi-start solve per seed (sequential); a SolveResult with a leading seed axis."""
        self.check_problem(problem)
        seeds = [int(s) for s in seeds]
        if not seeds:
            raise ValueError("seeds is empty; pass at least one seed, e.g. seeds=range(5)")
        return _result([self._solve_one(problem, s) for s in seeds], batch=True)

    def _solve_one(self, problem: Any, seed: int) -> dict:
        warm = None if self.init is None else np.asarray(self.init(problem, seed), np.float64)
        return self.solve_with(_functions(problem), tuple(problem.decision_shape), seed, warm)

    def solve_with(self, functions: tuple, shape: tuple[int, ...], seed: int, warm=None) -> dict:
        """The multi-start solve on given functions of one decision y (``shape``).

        ``functions`` is ``(value_and_grad J, g, Jacobian of g, final)`` with
        ``final(y) -> (J, margin, outputs)``, as built per problem by this module (the
        suite builds them once per task family with the task's arrays as arguments).
        ``warm`` is an extra start tried first. Returns a dict with ``decision``, ``cost``,
        ``margin``, ``feasible``, ``outputs``, ``iterations``, ``runtime_s``, ``seed``, ``starts``.
        """
        t0 = time.perf_counter()
        value_grad, cons, cons_jac, final = functions
        rng = np.random.default_rng(seed)
        starts = [self.init_std * rng.standard_normal(shape) for _ in range(self.starts)]
        if warm is not None:
            if warm.shape != shape:
                raise ValueError(f"init(problem, seed) returned shape {warm.shape}, expected {shape}")
            starts.insert(0, warm)
        best, iterations = None, 0
        for y0 in starts:
            y, its = self._slsqp(value_grad, cons, cons_jac, y0, shape)
            iterations += its
            cand = _evaluate(final, y)
            if best is None or _better(cand, best):
                best = cand
        best.update(iterations=iterations, runtime_s=time.perf_counter() - t0, seed=seed, starts=len(starts))
        return best

    def _slsqp(self, value_grad, cons, cons_jac, y0: np.ndarray, shape) -> tuple[np.ndarray, int]:
        def as_jax(y):
            return jnp.asarray(y.reshape(shape), jnp.float32)

        j0 = float(value_grad(as_jax(y0))[0])
        scale = max(abs(j0), 1e-12) if math.isfinite(j0) else 1.0

        def objective(y):
            v, g = value_grad(as_jax(y))
            v, g = float(v), np.asarray(g, np.float64).reshape(-1)
            if not (math.isfinite(v) and np.all(np.isfinite(g))):
                return 1e30, np.zeros_like(y)
            return v / scale, g / scale

        def constraint(y):
            return np.nan_to_num(np.asarray(cons(as_jax(y)), np.float64), nan=-1e30, neginf=-1e30)

        def jacobian(y):
            jac = np.asarray(cons_jac(as_jax(y)), np.float64)
            return np.nan_to_num(jac.reshape(jac.shape[0], -1))

        has_constraints = constraint(y0.reshape(-1)).size > 0
        res = minimize(
            objective,
            y0.reshape(-1),
            jac=True,
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": constraint, "jac": jacobian}] if has_constraints else [],
            options={"maxiter": self.max_iter, "ftol": self.tol},
        )
        y = res.x if np.all(np.isfinite(res.x)) else y0.reshape(-1)
        return y.reshape(shape), int(res.nit)


def _zeros(problem) -> jax.ShapeDtypeStruct:
    return jax.ShapeDtypeStruct(tuple(problem.decision_shape), jnp.float32)


def _better(a: dict, b: dict) -> bool:
    """Feasible before infeasible; then lower cost (feasible) or larger margin (infeasible)."""
    if a["feasible"] != b["feasible"]:
        return a["feasible"]
    return a["cost"] < b["cost"] if a["feasible"] else a["margin"] > b["margin"]


def _evaluate(final, y: np.ndarray) -> dict:
    """Cost, margin and feasibility of ``y`` by the problem's own evaluator (float32), and its outputs."""
    decision = jnp.asarray(y, jnp.float32)
    cost, margin, outputs = final(decision)
    cost, margin = float(cost), float(margin)
    if math.isnan(cost) or math.isnan(margin):
        cost, margin = math.inf, -math.inf
    out = {k: np.asarray(v) for k, v in outputs.items()}
    return {
        "decision": np.asarray(decision),
        "cost": cost,
        "margin": margin,
        "feasible": bool(margin >= 0 and math.isfinite(cost)),
        "outputs": out,
    }


def _result(outs: list[dict], batch: bool) -> SolveResult:
    def msg(o):
        verdict = "feasible" if o["feasible"] else f"infeasible (margin {o['margin']:.4g})"
        return f"best of {o['starts']} SLSQP starts ({o['iterations']} iterations in all): {verdict}"

    def stack(vals):
        return np.asarray(vals) if batch else np.asarray(vals[0])

    feasible = stack([o["feasible"] for o in outs])
    n = len(outs)
    empty = np.zeros((n, 0) if batch else (0,))
    keys = outs[0]["outputs"].keys()
    outputs = {k: stack([o["outputs"][k] for o in outs]) for k in keys}
    return SolveResult(
        decision=stack([o["decision"] for o in outs]),
        cost=stack([o["cost"] for o in outs]),
        margin=stack([o["margin"] for o in outs]),
        feasible=feasible,
        status=np.where(feasible, STATUS_ITERATE, STATUS_INFEASIBLE),
        message=[msg(o) for o in outs] if batch else msg(outs[0]),
        iterate_feasible=feasible,
        runtime_s=stack([o["runtime_s"] for o in outs]),
        compile_s=0.0,
        seed=stack([o["seed"] for o in outs]),
        history=History(*(empty for _ in range(7))),
        nan_count=np.zeros(n, int) if batch else np.asarray(0),
        dead_steps=np.zeros(n, int) if batch else np.asarray(0),
        actions=outputs.pop("actions", None),
        states=outputs.pop("states", None),
        x=outputs.pop("x", None),
        extras={"iterations": stack([o["iterations"] for o in outs]), **outputs},
    )


__all__ = ["ShootingNLP"]
