"""MPPI as a trajectory optimiser, with the constraint as an infinite or a penalty cost.

Model Predictive Path Integral control (Williams et al., 2017), used offline: each
of the ``num_steps`` iterations samples N perturbations of the current mean
decision U (shape ``decision_shape``), weights them by exp(-(S - min S)/λ) and
moves U to the weighted mean. The sampling std decays geometrically from
``noise_std`` to ``noise_std_final`` over the iterations.

Constraint handling (``constraint_mode``):

* ``"infinite"``: S = J where g >= 0, +inf otherwise; infeasible samples get zero
  weight. If no sample is feasible the weights are uniform (U follows the sample
  mean), as in MBD.
* ``"penalty"``: S = J + ``penalty`` · Σ_k max(0, -g_k); every finite sample has weight.

It runs in the same solver loop and output rule as MBD/EB-MBD (``ebmbd.solve``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal, NamedTuple

import jax
import jax.numpy as jnp

from ebmbd.methods.base import Method, feasible_mask, masked_softmax, positive_float
from ebmbd.noise import standard_normal
from ebmbd.problems import Evaluation


class MPPIState(NamedTuple):
    mean: jnp.ndarray


@dataclass(frozen=True)
class MPPI(Method):
    """MPPI with a constraint cost.

    Attributes:
        temperature: λ of the path-integral weights exp(-(S - min S)/λ).
        noise_std: sampling std of the perturbations at the first iteration (decision units).
        noise_std_final: sampling std at the last iteration (geometric decay).
        constraint_mode: ``"infinite"`` or ``"penalty"``.
        penalty: weight of the summed violation in ``"penalty"`` mode.
    """

    temperature: float = 0.01
    noise_std: float = 1.0
    noise_std_final: float = 0.05
    constraint_mode: Literal["infinite", "penalty"] = "infinite"
    penalty: float = 1000.0

    name: ClassVar[str] = "mppi"

    def __post_init__(self):
        super().__post_init__()
        positive_float("temperature", self.temperature)
        positive_float("noise_std", self.noise_std)
        positive_float("noise_std_final", self.noise_std_final)
        positive_float("penalty", self.penalty)
        if self.constraint_mode not in ("infinite", "penalty"):
            raise ValueError(f"constraint_mode must be 'infinite' or 'penalty', got {self.constraint_mode!r}")

    def std(self, k: jax.Array) -> jax.Array:
        """Sampling std at iteration k: noise_std · (noise_std_final/noise_std)^(k/(S-1))."""
        p = jnp.asarray(k, jnp.float32) / max(self.num_steps - 1, 1)
        return self.noise_std * (self.noise_std_final / self.noise_std) ** p

    def score(self, evaluation: Evaluation) -> jax.Array:
        """S per sample, (N,); +inf for samples with zero weight."""
        if self.constraint_mode == "infinite":
            return jnp.where(feasible_mask(evaluation), evaluation.cost, jnp.inf)
        cons = evaluation.constraints
        violation = jnp.sum(jnp.maximum(0.0, -cons), axis=-1) if cons.shape[-1] else 0.0
        return evaluation.cost + self.penalty * violation

    def init(self, shape: tuple[int, ...], key: jax.Array) -> MPPIState:
        return MPPIState(jnp.zeros(shape, jnp.result_type(float)))

    def sample(self, state: MPPIState, k: jax.Array, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        noise = standard_normal(key, (self.num_samples, *shape), self.noise).astype(state.mean.dtype)
        return state.mean + self.std(k) * noise

    def alive(self, state: MPPIState, k: jax.Array, evaluation: Evaluation) -> jax.Array:
        """Samples with finite S, (N,) bool."""
        return jnp.isfinite(self.score(evaluation))

    def step(
        self, state: MPPIState, k: jax.Array, samples: jax.Array, evaluation: Evaluation, problem: Any
    ) -> tuple[MPPIState, jax.Array]:
        """The next mean and the alive mask (N,), both from one S = ``score``."""
        s = self.score(evaluation)
        alive = jnp.isfinite(s)
        best = jnp.min(jnp.where(alive, s, jnp.inf))
        logits = -jnp.where(alive, s - jnp.where(jnp.isfinite(best), best, 0.0), 0.0) / self.temperature
        w = masked_softmax(logits, alive)
        return MPPIState(jnp.tensordot(w, samples, axes=1).astype(state.mean.dtype)), alive

    def iterate(self, state: MPPIState) -> jax.Array:
        return state.mean


__all__ = ["MPPI", "MPPIState"]
