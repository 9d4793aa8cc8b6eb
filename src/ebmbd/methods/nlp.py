"""Direct-transcription NLP baseline through CasADi and IPOPT (not a sampling method).

Decision variables: the states ξ_1..ξ_H and the controls of every step; ξ_0 is
fixed. Constraints: the dynamics at every step and ‖ξ_t - c_j‖² >= r_j² for every
state t = 1..H and circle j (the squared form of the signed-distance constraint,
the same feasible set, smooth; tightened by ``SAFETY`` = 1e-3). Objective: the
task's cost J. Supported problems:
the circle-field tasks (:mod:`ebmbd.envs.obstacles2d`, :mod:`ebmbd.envs.random_field`,
point or unicycle), identified by ``problem.info["circles"]`` and ``problem.name``.

Dynamics (``dynamics``):

* ``"exact"``: the task's own dynamics. For the 2D task that is
  ξ' = ξ + 0.3·sigmoid(0.1‖u‖)·u/‖u‖, whose step length jumps from 0 to 0.15 at
  u = 0; ‖u‖ is smoothed as sqrt(‖u‖² + 1e-8). IPOPT often fails on it (see the
  comparison table); the status is reported as IPOPT returns it.
* ``"single_integrator"`` (2D point task only): the smooth relaxation
  ξ' = ξ + v with ‖v‖² <= (0.3·0.999)², objective Σ‖ξ_t - ξ_r‖ + 20‖ξ_H - ξ_r‖
  (the control term 0.1‖u‖ has no smooth counterpart in v and is dropped).
  The solution is mapped back to the task's actions by inverting the step law:
  u = 10·logit(‖v‖/0.3)·v/‖v‖ where ‖v‖ >= 0.15, u = 0 where ‖v‖ < 0.075,
  and a 0.15 step otherwise, so the reported trajectory is what the real
  dynamics do with those actions.

Initial guess (``init``): ``"straight"`` (the straight line from start to target,
perturbed by N(0, 0.05²) per state with the seed, so seeds differ) or ``"eb-mbd"``
(the solution of EB-MBD with the adaptive barrier for the same seed).

Whatever IPOPT returns, cost, margin and feasibility are recomputed with the
problem's own evaluator on the returned actions; ``status``/``message`` of the
:class:`~ebmbd.result.SolveResult` carry IPOPT's return status verbatim.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from ebmbd.result import STATUS_INFEASIBLE, STATUS_ITERATE, History, SolveResult

STEP_SIZE = 0.3
#: The NLP keeps 1e-3 off each circle, so an active constraint still reads as
#: feasible after the float32 re-evaluation (a documented deviation).
SAFETY = 1e-3


@dataclass(frozen=True)
class DirectNLP:
    """Direct transcription solved by IPOPT.

    Attributes:
        dynamics: ``"exact"`` or ``"single_integrator"`` (see module doc).
        init: ``"straight"`` or ``"eb-mbd"``.
        max_iter: IPOPT's iteration limit.
        tol: IPOPT's convergence tolerance.
        max_cpu_time: IPOPT's time limit per solve (s).
    """

    dynamics: Literal["exact", "single_integrator"] = "exact"
    init: Literal["straight", "eb-mbd"] = "straight"
    max_iter: int = 1000
    tol: float = 1e-6
    max_cpu_time: float = 60.0

    name: ClassVar[str] = "direct-nlp"
    direct: ClassVar[bool] = True

    def __post_init__(self):
        if self.dynamics not in ("exact", "single_integrator"):
            raise ValueError(f"dynamics must be 'exact' or 'single_integrator', got {self.dynamics!r}")
        if self.init not in ("straight", "eb-mbd"):
            raise ValueError(f"init must be 'straight' or 'eb-mbd', got {self.init!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter <= 0:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        if not (self.tol > 0 and self.max_cpu_time > 0):
            raise ValueError(f"tol and max_cpu_time must be positive, got {self.tol}, {self.max_cpu_time}")

    # ------------------------------------------------------------------
    def check_problem(self, problem) -> None:
        info = getattr(problem, "info", None) or {}
        if "circles" not in info or getattr(problem, "name", None) not in ("obstacles2d", "unicycle"):
            raise TypeError(
                "DirectNLP supports the circle-field tasks (ebmbd.envs.obstacles2d, "
                "ebmbd.envs.random_field); "
                f"got {type(problem).__name__} named {getattr(problem, 'name', None)!r}"
            )
        if self.dynamics == "single_integrator" and problem.name != "obstacles2d":
            raise ValueError("dynamics='single_integrator' is the relaxation of the 2D point task only")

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
        info = problem.info
        H = problem.horizon
        if self.init == "eb-mbd":
            from ebmbd.barriers import AdaptiveBarrier
            from ebmbd.methods.mbd import EBMBD
            from ebmbd.solver import solve

            res = solve(problem, EBMBD(temperature=0.01, barrier=AdaptiveBarrier()), seed)
            states, actions = np.asarray(res.states, float), np.asarray(res.actions, float)
            if self.dynamics == "single_integrator":
                return states, np.diff(states, axis=0)
            return states, actions
        start, target = np.asarray(info["start"], float), np.asarray(info["target"], float)
        rng = np.random.default_rng(seed)
        delta = target - start
        dist = np.linalg.norm(delta)
        n_reach = min(H, int(np.ceil(dist / (0.9 * STEP_SIZE * 0.9))))
        frac = np.minimum(np.arange(H + 1) / max(n_reach, 1), 1.0)
        pos = start + frac[:, None] * delta
        pos[1:] += rng.normal(0.0, 0.05, pos[1:].shape)
        steps = np.diff(pos, axis=0)
        if problem.name == "unicycle":
            heading = np.unwrap(np.arctan2(steps[:, 1], steps[:, 0]))
            theta = np.concatenate([[float(problem.x0[2])], heading])
            states = np.column_stack([pos, theta])
            v = np.clip(np.linalg.norm(steps, axis=1) / STEP_SIZE, 0, 0.95)
            w = np.clip(np.diff(theta), -0.95, 0.95)
            return states, np.column_stack([np.arctanh(v), np.arctanh(w)])
        if self.dynamics == "single_integrator":
            return pos, steps
        return pos, _invert_steps(steps)

    def _solve_one(self, problem, seed: int) -> dict:
        import casadi as ca

        t0 = time.perf_counter()
        info = problem.info
        circles = np.asarray(info["circles"], float)
        target = np.asarray(info["target"], float)
        H, n = problem.horizon, int(problem.x0.shape[0])
        m = problem.action_dim
        x0 = np.asarray(problem.x0, float)
        opti = ca.Opti()
        X = opti.variable(n, H + 1)
        U = opti.variable(m, H)
        opti.subject_to(X[:, 0] == x0)
        eps = 1e-8

        def nrm(v):
            return ca.sqrt(ca.sumsqr(v) + eps)

        relax = self.dynamics == "single_integrator"
        for t in range(H):
            x, u = X[:, t], U[:, t]
            if relax:
                nxt = x + u
                opti.subject_to(ca.sumsqr(u) <= (STEP_SIZE * 0.999) ** 2)
            elif problem.name == "unicycle":
                v = STEP_SIZE * ca.tanh(u[0])
                w = ca.tanh(u[1])
                nxt = ca.vertcat(x[0] + v * ca.cos(x[2]), x[1] + v * ca.sin(x[2]), x[2] + w)
            else:
                un = nrm(u)
                nxt = x + STEP_SIZE / (1 + ca.exp(-0.1 * un)) * u / un
            opti.subject_to(X[:, t + 1] == nxt)
        for j in range(circles.shape[0]):
            cx, cy, r = circles[j]
            d2 = (X[0, 1:] - cx) ** 2 + (X[1, 1:] - cy) ** 2
            opti.subject_to(d2 >= (r + SAFETY) ** 2)
        tgt = ca.DM(target)
        J = 0
        for t in range(1, H):
            J += nrm(X[:2, t] - tgt)
            if not relax:
                J += 0.1 * nrm(U[:, t - 1])
        J += 20 * nrm(X[:2, H] - tgt)
        opti.minimize(J)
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
        controls = uval.T
        actions = _invert_steps(controls) if relax else controls
        return _evaluate(problem, actions, status, iters, time.perf_counter() - t0, seed, xval.T)


def _invert_steps(steps: np.ndarray) -> np.ndarray:
    """Actions u (H, 2) whose sigmoid steps reproduce ``steps`` (H, 2) as closely as the law allows."""
    length = np.linalg.norm(steps, axis=1)
    frac = np.clip(length / STEP_SIZE, 0.5, 0.999)
    norm_u = 10.0 * np.log(frac / (1 - frac))  # sigmoid(0.1‖u‖) = frac
    direction = np.where(length[:, None] > 0, steps / np.where(length > 0, length, 1.0)[:, None], 0.0)
    u = direction * norm_u[:, None]
    u[length < 0.5 * 0.5 * STEP_SIZE] = 0.0
    u[(length >= 0.25 * STEP_SIZE) & (length < 0.5 * STEP_SIZE)] = (
        direction[(length >= 0.25 * STEP_SIZE) & (length < 0.5 * STEP_SIZE)] * 1e-3
    )
    return u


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


__all__ = ["DirectNLP", "solve_direct"]
