"""Projection baselines: Projected MBD and DPCC-MBD.

Both run plain MBD and, after each reverse step, replace the weighted mean
x̄_s by its Euclidean projection onto a constraint set before the DDPM update:

    Π(x̄) = argmin_y ‖y - x̄‖²  s.t.  g_t(y) + c_s >= 0  for every state t = 1..H.

* ``ProjectedMBD`` (Christopher et al.): c_s = 0 at every step.
* ``DPCCMBD`` (Römer et al., as the paper adapts it): c_s follows the same
  offset law as the emerging barrier, c_s = c_max (1 - p^κ), which *tightens*
  from c_max to exactly 0 over the reverse process. ``project_from`` (a
  fraction of the steps, 0 by default) lets it project only late, as the
  published DPCC does in the second half (``project_from=0.5``).

Projections use SciPy's SLSQP with the exact constraint Jacobian from JAX
autodiff (``jax.jacrev``), on the decision variable y that the rollout
itself maps to actions (u = y / action_scale). They run on the host through
``jax.pure_callback``, inside the same jitted loop as every other method.

The baselines in the authors' code had three bugs that these avoid: they projected the scaled variable onto
the constraint set of the *unscaled* one; their "DPCC" relaxation
g + 0.8·p >= 0 loosened over the process instead of tightening; and they
passed no Jacobian, so SLSQP used finite differences.

When SLSQP fails to reach feasibility, the point it stopped at is kept only
if it violates the constraint less than x̄ did; the solve's output rule and
``feasible`` flag still judge the final answer independently.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize

from ebmbd.barriers import EmergingBarrier
from ebmbd.methods.base import positive_int
from ebmbd.methods.mbd import MBD, MBDState

_PROJECTORS: dict = {}


def _projector(problem):
    """Jitted constraint vector and Jacobian of ``problem``, cached per problem."""
    hit = _PROJECTORS.get(id(problem))
    if hit is not None and hit[0] is problem:
        return hit[1]
    fun = jax.jit(problem.constraint_vector)
    jac = jax.jit(jax.jacrev(problem.constraint_vector))
    _PROJECTORS[id(problem)] = (problem, (fun, jac))
    return fun, jac


def project(problem, target: np.ndarray, offset: float, max_iter: int = 100) -> np.ndarray:
    """Euclidean projection of ``target`` onto {g_t + offset >= 0} with SLSQP."""
    fun, jac = _projector(problem)
    shape = target.shape
    y0 = np.asarray(target, np.float64).reshape(-1)

    def cons(y):
        return np.asarray(fun(jnp.asarray(y.reshape(shape), jnp.float32)), np.float64) + offset

    def cons_jac(y):
        j = np.asarray(jac(jnp.asarray(y.reshape(shape), jnp.float32)), np.float64)
        return j.reshape(j.shape[0], -1)

    c0 = cons(y0)
    if c0.size == 0 or c0.min() >= 0:
        return target
    res = minimize(
        lambda y: (0.5 * np.sum((y - y0) ** 2), y - y0),
        y0,
        jac=True,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
        options={"maxiter": max_iter, "ftol": 1e-9},
    )
    if np.all(np.isfinite(res.x)) and cons(res.x).min() > c0.min():
        return res.x.reshape(shape).astype(target.dtype)
    return target


@dataclass(frozen=True)
class ProjectedMBD(MBD):
    """MBD whose weighted mean is projected onto {g >= 0} after every step.

    Attributes:
        max_iter: SLSQP iteration limit per projection.
    """

    max_iter: int = 100

    name: ClassVar[str] = "projected-mbd"

    def __post_init__(self):
        super().__post_init__()
        positive_int("max_iter", self.max_iter)

    def check_problem(self, problem: Any) -> None:
        if not hasattr(problem, "constraint_vector"):
            raise TypeError(
                f"{type(self).__name__} needs a differentiable JAX problem with "
                f"constraint_vector(); {type(problem).__name__} has none (host backends "
                "such as native MuJoCo cannot be projected)"
            )

    def projection_offset(self, k: jax.Array) -> jax.Array:
        """The offset c of the projection's set {g + c >= 0} at step ``k``; 0 here."""
        return jnp.zeros((), jnp.float32)

    def projection_active(self, k: jax.Array) -> jax.Array:
        """Whether step ``k`` projects; every step here."""
        return jnp.asarray(True)

    def post_mean(self, state: MBDState, k: jax.Array, mean: jax.Array, problem: Any) -> jax.Array:
        offset = self.projection_offset(k)
        active = self.projection_active(k)

        def host(y, c, on):
            y = np.asarray(y)
            if not bool(on):
                return y
            return project(problem, y, float(c), self.max_iter)

        out = jax.ShapeDtypeStruct(mean.shape, mean.dtype)
        return jax.pure_callback(host, out, mean, offset, active, vmap_method="sequential")


@dataclass(frozen=True)
class DPCCMBD(ProjectedMBD):
    """MBD with projections onto the relaxed set {g + c_s >= 0}, c_s tightening to 0.

    Attributes:
        relaxation_schedule: supplies c_s = c_max (1 - p^κ) (only its offset is used).
        project_from: fraction of the reverse process after which projections start.
    """

    relaxation_schedule: EmergingBarrier = EmergingBarrier(c_max=0.8, kappa=0.31)
    project_from: float = 0.0

    name: ClassVar[str] = "dpcc-mbd"

    def __post_init__(self):
        super().__post_init__()
        if not 0 <= self.project_from < 1:
            raise ValueError(f"project_from must be in [0, 1), got {self.project_from}")

    def projection_offset(self, k: jax.Array) -> jax.Array:
        return jnp.asarray(self.relaxation_schedule.offset(k, self.num_steps), jnp.float32)

    def projection_active(self, k: jax.Array) -> jax.Array:
        return k >= int(self.project_from * self.num_steps)

    def relaxation(self, state: MBDState, k: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.projection_offset(k), jnp.zeros((), jnp.float32)
