"""Direct-transcription NLP baseline through CasADi and IPOPT (not a sampling method).

The task supplies its own CasADi model in ``problem.info["nlp"]``, an object with
the :class:`Transcription` methods (the circle-field tasks carry
:class:`ebmbd.envs.circle_nlp.CircleFieldNLP`). ``DirectNLP`` creates the
variables (states ξ_0..ξ_H with ξ_0 fixed, controls of every step), lets the
model add its dynamics, constraints and objective, starts IPOPT from an initial
guess and maps the solution back to the task's actions.

Initial guess (``init``): ``"straight"``, the model's own guess for the seed, or a
callable ``init(problem, seed) -> decision`` (shape ``problem.decision_shape``)
whose decision is rolled out with ``problem.outputs`` to give the states, e.g.
:func:`ebmbd.presets.eb_mbd_warm_start`.

Whatever IPOPT returns, cost, margin and feasibility are recomputed with the
problem's own evaluator on the returned actions; ``status``/``message`` of the
:class:`~ebmbd.result.SolveResult` carry IPOPT's return status verbatim.
"""

from __future__ import annotations

import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Protocol

import numpy as np

from ebmbd.methods.base import positive_float
from ebmbd.result import STATUS_INFEASIBLE, STATUS_ITERATE, History, SolveResult


class Transcription(Protocol):
    """What ``DirectNLP`` needs from a task's CasADi model (``problem.info["nlp"]``).

    ``relaxation`` is ``"exact"`` or one of ``relaxations``.
    """

    relaxations: tuple[str, ...]

    def build(self, opti: Any, X: Any, U: Any, relaxation: str) -> Any:
        """Add the constraints to ``opti`` for states ``X`` (n, H+1), controls ``U`` (m, H); the objective."""

    def initial_guess(
        self, x0: np.ndarray, horizon: int, seed: int, relaxation: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """(states (H+1, n), controls (H, m)) to start from."""

    def controls_from(self, states: np.ndarray, actions: np.ndarray, relaxation: str) -> np.ndarray:
        """The controls (H, m) of a trajectory given as task states and actions."""

    def actions_from(self, controls: np.ndarray, relaxation: str) -> np.ndarray:
        """The task's actions (H, m) for the NLP's controls."""


@dataclass(frozen=True)
class DirectNLP:
    """Direct transcription solved by IPOPT.

    Attributes:
        dynamics: ``"exact"`` (the task's dynamics) or a relaxation the task's model
            offers, e.g. ``"single_integrator"`` on the 2D point task.
        init: ``"straight"`` or a callable ``(problem, seed) -> decision`` (see module doc).
        max_iter: IPOPT's iteration limit.
        tol: IPOPT's convergence tolerance.
        max_cpu_time: IPOPT's time limit per solve (s).
    """

    dynamics: Literal["exact", "single_integrator"] = "exact"
    init: Literal["straight"] | Callable[[Any, int], Any] = "straight"
    max_iter: int = 1000
    tol: float = 1e-6
    max_cpu_time: float = 60.0

    name: ClassVar[str] = "direct-nlp"

    def __post_init__(self):
        if not isinstance(self.dynamics, str) or self.dynamics not in ("exact", "single_integrator"):
            raise ValueError(f"dynamics must be 'exact' or 'single_integrator', got {self.dynamics!r}")
        if isinstance(self.init, str) and self.init == "eb-mbd":
            raise ValueError(
                "init='eb-mbd' is spelled init=ebmbd.presets.eb_mbd_warm_start (any callable "
                "(problem, seed) -> decision works)"
            )
        if not ((isinstance(self.init, str) and self.init == "straight") or callable(self.init)):
            raise ValueError(
                f"init must be 'straight' or a callable (problem, seed) -> decision, got {self.init!r}"
            )
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter <= 0:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        positive_float("tol", self.tol)
        if isinstance(self.max_cpu_time, bool) or not isinstance(self.max_cpu_time, numbers.Real):
            raise TypeError(
                f"max_cpu_time must be a number of seconds, got {type(self.max_cpu_time).__name__} "
                f"{self.max_cpu_time!r}; pass e.g. max_cpu_time=60.0"
            )
        if not self.max_cpu_time > 0:
            raise ValueError(
                f"max_cpu_time must be positive (seconds; inf: no limit), got {self.max_cpu_time}"
            )

    # ------------------------------------------------------------------
    def check_problem(self, problem) -> None:
        info = getattr(problem, "info", None) or {}
        model = info.get("nlp")
        if model is None:
            raise TypeError(
                "DirectNLP needs a CasADi model of the task in problem.info['nlp'] (the circle-field "
                "tasks ebmbd.envs.obstacles2d and ebmbd.envs.random_field carry one); "
                f"{type(problem).__name__} named {getattr(problem, 'name', None)!r} has none"
            )
        if self.dynamics != "exact" and self.dynamics not in model.relaxations:
            offered = ", ".join(model.relaxations) or "none"
            raise ValueError(
                f"dynamics={self.dynamics!r} is not offered by this task's model (relaxations: {offered}); "
                "use dynamics='exact'"
            )

    def solve(self, problem, seed: int = 0) -> SolveResult:
        """One IPOPT solve from the initial guess of ``seed``; a scalar SolveResult."""
        self.check_problem(problem)
        out = self._solve_one(problem, int(seed))
        return _result([out], batch=False)

    def solve_batch(self, problem, seeds) -> SolveResult:
        """One IPOPT solve per seed (sequential); a SolveResult with a leading seed axis."""
        self.check_problem(problem)
        seeds = [int(s) for s in seeds]
        if not seeds:
            raise ValueError("seeds is empty; pass at least one seed, e.g. seeds=range(5)")
        return _result([self._solve_one(problem, s) for s in seeds], batch=True)

    # ------------------------------------------------------------------
    def _initial_guess(self, problem, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """(states (H+1, n), controls (H, m)) to start IPOPT from."""
        model = problem.info["nlp"]
        if self.init == "straight":
            return model.initial_guess(np.asarray(problem.x0, float), problem.horizon, seed, self.dynamics)
        import jax.numpy as jnp

        decision = jnp.asarray(self.init(problem, seed))
        outs = problem.outputs(decision)
        states, actions = np.asarray(outs["states"], float), np.asarray(outs["actions"], float)
        return states, model.controls_from(states, actions, self.dynamics)

    def _solve_one(self, problem, seed: int) -> dict:
        import casadi as ca

        t0 = time.perf_counter()
        model = problem.info["nlp"]
        H, n = problem.horizon, int(problem.x0.shape[0])
        m = problem.action_dim
        opti = ca.Opti()
        X = opti.variable(n, H + 1)
        U = opti.variable(m, H)
        opti.subject_to(X[:, 0] == np.asarray(problem.x0, float))
        opti.minimize(model.build(opti, X, U, self.dynamics))
        xs0, us0 = self._initial_guess(problem, seed)
        opti.set_initial(X, xs0.T)
        opti.set_initial(U, us0.T)
        opti.solver(
            "ipopt",
            {"print_time": False},
            {
                "max_iter": self.max_iter,
                "tol": self.tol,
                "max_cpu_time": self.max_cpu_time,
                "print_level": 0,
                "sb": "yes",
            },
        )
        try:
            sol = opti.solve()
            stats = sol.stats()
            uval, xval = np.asarray(sol.value(U)).reshape(m, H), np.asarray(sol.value(X))
        except RuntimeError:
            stats = opti.stats()
            uval = np.asarray(opti.debug.value(U)).reshape(m, H)
            xval = np.asarray(opti.debug.value(X))
        status = str(stats.get("return_status", "unknown"))
        iters = int(stats.get("iter_count", -1))
        actions = model.actions_from(uval.T, self.dynamics)
        return _evaluate(problem, actions, status, iters, time.perf_counter() - t0, seed, xval.T)


def _evaluate(problem, actions, status, iters, runtime, seed, nlp_states) -> dict:
    """Recompute cost/margin/feasibility with the problem's evaluator on ``actions`` (H, m)."""
    import jax.numpy as jnp

    from ebmbd.barriers import aggregate_margin

    decision = np.asarray(actions, np.float32) * problem.action_scale
    ev = problem.evaluate(jnp.asarray(decision)[None])
    cost = float(ev.cost[0])
    margin = float(aggregate_margin(ev.constraints)[0])
    feasible = bool(margin >= 0 and np.isfinite(cost))
    outs = {k: np.asarray(v) for k, v in problem.outputs(jnp.asarray(decision)).items()}
    return {
        "decision": decision,
        "cost": cost,
        "margin": margin,
        "feasible": feasible,
        "ipopt_status": status,
        "iterations": iters,
        "runtime_s": runtime,
        "seed": seed,
        "actions": outs.get("actions"),
        "states": outs.get("states"),
        "nlp_states": np.asarray(nlp_states),
    }


def _result(outs: list[dict], batch: bool) -> SolveResult:
    def msg(o):
        verdict = "feasible" if o["feasible"] else f"infeasible (margin {o['margin']:.4g})"
        return (
            f"IPOPT returned {o['ipopt_status']} after {o['iterations']} iterations; "
            f"re-evaluated with the task's dynamics: {verdict}"
        )

    def stack(key):
        vals = [o[key] for o in outs]
        return np.asarray(vals) if batch else np.asarray(vals[0])

    feasible = stack("feasible")
    status = np.where(feasible, STATUS_ITERATE, STATUS_INFEASIBLE)
    empty = np.zeros((len(outs), 0) if batch else (0,))
    history = History(*(empty for _ in range(7)))
    return SolveResult(
        decision=stack("decision"),
        cost=stack("cost"),
        margin=stack("margin"),
        feasible=feasible,
        status=status,
        message=[msg(o) for o in outs] if batch else msg(outs[0]),
        iterate_feasible=feasible,
        runtime_s=stack("runtime_s"),
        compile_s=0.0,
        seed=stack("seed"),
        history=history,
        nan_count=np.zeros(len(outs), int) if batch else np.asarray(0),
        dead_steps=np.zeros(len(outs), int) if batch else np.asarray(0),
        actions=stack("actions"),
        states=stack("states"),
        extras={
            "ipopt_status": stack("ipopt_status"),
            "ipopt_success": stack("ipopt_status") == "Solve_Succeeded",
            "iterations": stack("iterations"),
        },
    )


def solve_direct(problem, method: DirectNLP | None = None, seed: int = 0) -> SolveResult:
    """Solve ``problem`` with a direct NLP (default ``DirectNLP()``)."""
    return (method or DirectNLP()).solve(problem, seed)


__all__ = ["DirectNLP", "Transcription", "solve_direct"]
