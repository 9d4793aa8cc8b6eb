"""Problem types: what the solver optimises.

Every problem exposes the same small protocol, which is all the solver uses:

* ``decision_shape``: shape of one decision variable (the diffused x), e.g.
  ``(horizon, action_dim)`` for trajectories or ``(dim,)`` for vectors.
* ``evaluate(decisions)``: JAX-traceable batch evaluator. ``decisions`` has
  shape ``(N, *decision_shape)``; it returns an :class:`Evaluation` with the
  true cost J, shape (N,), and the per-entry constraint minima g_k over the
  trajectory, shape (N, K). A sample is feasible where every g_k >= 0.
* ``outputs(decision)``: JAX-traceable map from one decision to the arrays a
  result reports (``states``, ``actions`` or ``x``).
* optionally ``compiler_options``: a dict of XLA options the solver's loop is
  compiled with on a CPU, added to ``ebmbd._devices.compiler_options``'s
  defaults (the closed-form 2D evaluator uses it; measure first).
* optionally ``evaluate_live(decisions, dead_below)``: ``evaluate`` with one level per
  row, ``dead_below`` (N,). A row whose g falls to <= its level is dead for good (the
  solver reads nothing of it), so the problem may stop simulating it; a row at +inf need
  not be simulated at all. The other rows get ``evaluate``'s values. The solver uses it
  where the method has a ``dead_threshold`` (the UVMS task implements it).

The solver calls ``evaluate`` at one place in its loop: the final iterate and the best
late sample are evaluated in a last pass through the loop, in the sample batch, so a
problem's evaluation is compiled once per solve (``ebmbd.solver.step_fn``).

Backends (pure JAX, native MuJoCo, MJX) are alternative implementations of
``evaluate``/``outputs``; the algorithm never changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Evaluation(NamedTuple):
    """Batch evaluation. ``cost``: (N,) true J. ``constraints``: (N, K) min over time of g_k."""

    cost: jnp.ndarray
    constraints: jnp.ndarray


def _as_entries(value, dtype=None) -> jnp.ndarray:
    """Constraint output as a 1-D float vector of entries (integer margins converted exactly)."""
    v = jnp.atleast_1d(jnp.asarray(value))
    return v.astype(dtype or jnp.result_type(float)) if not jnp.issubdtype(v.dtype, jnp.floating) else v


def _float_dtype():
    """The default float dtype: float32, or float64 under ``jax_enable_x64``."""
    return jnp.result_type(float)


def _check_output_dtype(name: str, out, what: str, integer_ok: bool) -> None:
    """Reject outputs of ``name`` that are not real floats: bool always, complex always, int unless ok."""
    dt = getattr(out, "dtype", None)
    if dt is None:
        return
    if jnp.issubdtype(dt, jnp.bool_):
        hint = (
            " (a comparison such as x[0] > 5.0 gives no margin: return 5.0 - x[0] or x[0] - 5.0, "
            ">= 0 where feasible)"
            if name == "constraint"
            else ""
        )
        raise TypeError(f"{name} must return {what}, got bool{hint}")
    if jnp.issubdtype(dt, jnp.complexfloating):
        raise TypeError(f"{name} must return {what}, got {dt} (complex); return the real part explicitly")
    if jnp.issubdtype(dt, jnp.integer) and not integer_ok:
        raise TypeError(f"{name} must return {what}, got {dt}; return floats, e.g. jnp.asarray(..., float)")
    if not (jnp.issubdtype(dt, jnp.floating) or jnp.issubdtype(dt, jnp.integer)):
        raise TypeError(f"{name} must return {what}, got {dt}")


def _state_vector(x0) -> np.ndarray:
    """``x0`` as a finite float64 vector, checked to be real and to fit the default float dtype."""
    try:
        a = np.asarray(x0)
    except Exception as e:  # noqa: BLE001 - ragged lists, odd objects: say what x0 must be
        raise TypeError(f"x0 must be a 1-D vector of real numbers, got {type(x0).__name__}: {e}") from None
    if a.dtype.kind == "c":
        raise TypeError(
            "x0 must be real, got complex values (the imaginary part would be lost); pass x0.real"
        )
    if a.dtype.kind not in "iuf":
        raise TypeError(f"x0 must be a 1-D vector of real numbers, got dtype {a.dtype}: {str(x0)[:60]}")
    a = a.astype(np.float64)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"x0 must be a non-empty 1-D state vector, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("x0 contains NaN or inf")
    dt = np.dtype(_float_dtype())
    with np.errstate(over="ignore"):
        fits = np.all(np.isfinite(a.astype(dt)))
    if not fits:
        raise ValueError(
            f"x0 overflows {dt.name} (largest {np.finfo(dt).max:.3g}): {a.tolist()}; rescale the state, "
            "or enable jax_enable_x64"
        )
    return a


def _action_scale(value, action_dim: int):
    """``action_scale`` as a float or an (action_dim,) array, positive and invertible in the float dtype."""
    bad_type = isinstance(value, bool | str | bytes)
    try:
        a = None if bad_type else np.asarray(value)
    except Exception:  # noqa: BLE001
        a = None
    if a is None or a.dtype.kind not in "iuf":
        raise TypeError(
            f"action_scale must be a positive number or a vector of {action_dim} positive numbers, "
            f"got {type(value).__name__} {value!r}"
        )
    if a.ndim not in (0, 1) or (a.ndim == 1 and a.shape != (action_dim,)):
        raise ValueError(
            f"action_scale must be a scalar or have shape ({action_dim},) (one per action), "
            f"got shape {a.shape}"
        )
    dt = np.dtype(_float_dtype())
    with np.errstate(all="ignore"):
        f = a.astype(dt)
        inv = np.asarray(1.0, dt) / f
    if not (
        np.all(np.isfinite(a))
        and np.all(a > 0)
        and np.all(f > 0)
        and np.all(np.isfinite(f))
        and np.all(np.isfinite(inv))
    ):
        raise ValueError(
            f"action_scale must be a positive number, finite and invertible in {dt.name} "
            f"(u = y / action_scale), got {value!r}"
        )
    return float(a) if a.ndim == 0 else jnp.asarray(f)


def _trace(name: str, fn, *args):
    """``jax.eval_shape(fn, *args)``, with a failure reported as a TypeError naming ``fn``."""
    try:
        return jax.eval_shape(fn, *args)
    except Exception as e:
        shapes = ", ".join(str(a.shape) for a in args)
        raise TypeError(f"{name} failed when called on inputs of shape {shapes}: {e}") from e


def _callable(name: str, fn) -> None:
    if fn is not None and not callable(fn):
        raise TypeError(f"{name} must be callable, got {type(fn).__name__}")


@dataclass(frozen=True, eq=False)
class TrajectoryProblem:
    """A constrained trajectory optimisation problem, parametrised by its actions.

    J(τ) = Σ_{t=0}^{H-1} stage_cost(x_t, u_t) + terminal_cost(x_H), unless
    ``trajectory_cost(states, actions)`` is given, which then replaces the sum.
    g(τ) is the minimum of ``constraint(x_t)`` over all states x_0..x_H and all
    entries. The decision variable y, shape ``(horizon, action_dim)``, maps to
    physical actions u = y / ``action_scale``.

    Args:
        dynamics: ``(x (n,), u (m,)) -> x_next (n,)``.
        stage_cost: ``(x, u) -> scalar``.
        terminal_cost: ``x -> scalar``.
        constraint: ``x -> scalar or (K,)``, feasible where every entry >= 0;
            None for an unconstrained problem.
        x0: initial state, shape (n,).
        horizon: H, number of actions.
        action_dim: m.
        action_scale: y / action_scale gives u (the paper's 2D task uses 5).
        trajectory_cost: optional ``(states (H+1, n), actions (H, m)) -> scalar``.
        name: label used in reports.
    """

    dynamics: Callable
    stage_cost: Callable
    terminal_cost: Callable
    constraint: Callable | None
    x0: jnp.ndarray
    horizon: int
    action_dim: int
    action_scale: float = 1.0
    trajectory_cost: Callable | None = None
    name: str = "trajectory"
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        for nm in ("dynamics", "stage_cost", "terminal_cost"):
            if not callable(getattr(self, nm)):
                raise TypeError(f"{nm} must be callable, got {type(getattr(self, nm)).__name__}")
        _callable("constraint", self.constraint)
        _callable("trajectory_cost", self.trajectory_cost)
        x0 = _state_vector(self.x0)
        # default float dtype: float32, or float64 under jax_enable_x64 (no rounding of x0 then)
        object.__setattr__(self, "x0", jnp.asarray(x0, jnp.result_type(float)))
        for nm in ("horizon", "action_dim"):
            v = getattr(self, nm)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v <= 0:
                raise ValueError(f"{nm} must be a positive integer, got {v!r}")
        object.__setattr__(self, "action_scale", _action_scale(self.action_scale, self.action_dim))
        self._check_signatures()

    def _check_signatures(self) -> None:
        """Trace every callable once on abstract values (in the default float dtype, float64 under
        x64): shape and dtype errors surface, naming the function, before any solve compiles."""
        n, m = self.x0.shape[0], self.action_dim
        dt = _float_dtype()
        x = jax.ShapeDtypeStruct((n,), dt)
        u = jax.ShapeDtypeStruct((m,), dt)
        try:
            nxt = jax.eval_shape(self.dynamics, x, u)
        except Exception as e:
            raise TypeError(f"dynamics(x, u) failed on x {x.shape}, u {u.shape}: {e}") from e
        if getattr(nxt, "shape", None) != (n,):
            raise ValueError(
                f"dynamics must return the next state with the shape of x0 ({n},), "
                f"got {getattr(nxt, 'shape', type(nxt).__name__)}"
            )
        _check_output_dtype("dynamics", nxt, "floating-point states", integer_ok=False)
        for nm, fn, args in (
            ("stage_cost", self.stage_cost, (x, u)),
            ("terminal_cost", self.terminal_cost, (x,)),
        ):
            out = _trace(nm, fn, *args)
            if getattr(out, "shape", None) not in ((), (1,)):
                raise ValueError(f"{nm} must return a scalar, got shape {getattr(out, 'shape', out)}")
            _check_output_dtype(nm, out, "a real scalar", integer_ok=True)
        if self.constraint is not None:
            out = _trace("constraint", self.constraint, x)
            if len(out.shape) > 1:
                raise ValueError(f"constraint must return a scalar or a vector, got {out.shape}")
            _check_output_dtype("constraint", out, "real margins g (feasible where >= 0)", integer_ok=True)
        if self.trajectory_cost is not None:
            xs = jax.ShapeDtypeStruct((self.horizon + 1, n), dt)
            us = jax.ShapeDtypeStruct((self.horizon, m), dt)
            out = _trace("trajectory_cost", self.trajectory_cost, xs, us)
            if getattr(out, "shape", None) not in ((), (1,)):
                raise ValueError(f"trajectory_cost must return a scalar, got shape {out.shape}")
            _check_output_dtype("trajectory_cost", out, "a real scalar", integer_ok=True)

    @property
    def decision_shape(self) -> tuple[int, int]:
        return (self.horizon, self.action_dim)

    @property
    def num_constraints(self) -> int:
        if self.constraint is None:
            return 0
        x = jax.ShapeDtypeStruct(self.x0.shape, _float_dtype())
        return int(np.prod(jax.eval_shape(self.constraint, x).shape, dtype=int))

    def actions(self, decision: jnp.ndarray) -> jnp.ndarray:
        """Physical actions u = y / action_scale; works on any leading batch shape."""
        return decision / self.action_scale

    def rollout(self, actions: jnp.ndarray) -> jnp.ndarray:
        """States x_0..x_H, shape (H+1, n), from physical actions (H, m)."""

        def step(x, u):
            nxt = jnp.asarray(self.dynamics(x, u)).astype(x.dtype)  # e.g. float16 dynamics: one carry dtype
            return nxt, nxt

        _, xs = jax.lax.scan(step, self.x0.astype(actions.dtype), actions)
        return jnp.concatenate([self.x0[None].astype(actions.dtype), xs], axis=0)

    def cost_of(self, states: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
        """True J for one trajectory."""
        dt = states.dtype
        if self.trajectory_cost is not None:
            return jnp.reshape(self.trajectory_cost(states, actions), ()).astype(dt)
        stage = jax.vmap(self.stage_cost)(states[:-1], actions).astype(dt)
        return jnp.sum(stage) + jnp.reshape(self.terminal_cost(states[-1]), ()).astype(dt)

    def constraints_of(self, states: jnp.ndarray) -> jnp.ndarray:
        """Per-state constraint entries, shape (H+1, K)."""
        if self.constraint is None:
            return jnp.zeros((states.shape[0], 0), states.dtype)
        return jax.vmap(lambda x: _as_entries(self.constraint(x), states.dtype))(states)

    def evaluate(self, decisions: jnp.ndarray) -> Evaluation:
        """Batch evaluation of ``decisions`` (N, H, m)."""
        actions = self.actions(decisions)
        states = jax.vmap(self.rollout)(actions)
        cost = jax.vmap(self.cost_of)(states, actions)
        per_state = jax.vmap(self.constraints_of)(states)
        return Evaluation(cost, jnp.min(per_state, axis=1, initial=jnp.inf))

    def constraint_vector(self, decision: jnp.ndarray) -> jnp.ndarray:
        """Every constraint entry of x_1..x_H as one vector, for projection methods."""
        states = self.rollout(self.actions(decision))
        return self.constraints_of(states)[1:].reshape(-1)

    def outputs(self, decision: jnp.ndarray) -> dict[str, jnp.ndarray]:
        actions = self.actions(decision)
        return {"actions": actions, "states": self.rollout(actions)}


@dataclass(frozen=True, eq=False)
class Problem:
    """Black-box constrained minimisation: min_x cost(x) s.t. constraint(x) >= 0 (paper §IV-A).

    Args:
        cost: ``x (dim,) -> scalar``.
        constraint: ``x -> scalar or (K,)``; None for unconstrained.
        dim: length of x.
    """

    cost: Callable
    constraint: Callable | None
    dim: int
    name: str = "problem"

    def __post_init__(self):
        if not callable(self.cost):
            raise TypeError(f"cost must be callable, got {type(self.cost).__name__}")
        _callable("constraint", self.constraint)
        if isinstance(self.dim, bool) or not isinstance(self.dim, int | np.integer) or self.dim <= 0:
            raise ValueError(f"dim must be a positive integer, got {self.dim!r}")
        x = jax.ShapeDtypeStruct((self.dim,), _float_dtype())
        out = _trace("cost", self.cost, x)
        if getattr(out, "shape", None) not in ((), (1,)):
            raise ValueError(f"cost must return a scalar, got shape {getattr(out, 'shape', out)}")
        _check_output_dtype("cost", out, "a real scalar", integer_ok=True)
        if self.constraint is not None:
            out = _trace("constraint", self.constraint, x)
            if len(out.shape) > 1:
                raise ValueError(f"constraint must return a scalar or a vector, got {out.shape}")
            _check_output_dtype("constraint", out, "real margins g (feasible where >= 0)", integer_ok=True)

    @property
    def decision_shape(self) -> tuple[int]:
        return (self.dim,)

    def evaluate(self, decisions: jnp.ndarray) -> Evaluation:
        dt = decisions.dtype
        cost = jax.vmap(lambda x: jnp.reshape(self.cost(x), ()).astype(dt))(decisions)
        if self.constraint is None:
            cons = jnp.zeros((decisions.shape[0], 0), decisions.dtype)
        else:
            cons = jax.vmap(lambda x: _as_entries(self.constraint(x), dt))(decisions)
        return Evaluation(cost, cons)

    def constraint_vector(self, decision: jnp.ndarray) -> jnp.ndarray:
        if self.constraint is None:
            return jnp.zeros((0,), decision.dtype)
        return _as_entries(self.constraint(decision), decision.dtype)

    def outputs(self, decision: jnp.ndarray) -> dict[str, jnp.ndarray]:
        return {"x": decision}
