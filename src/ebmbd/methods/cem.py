"""Constrained cross-entropy method with feasible-first elites (Wen and Topcu, 2018).

Each iteration samples N decisions from N(m, diag(s²)), ranks them feasible-first
(every feasible sample, by cost J, before every infeasible one, by violation
-min_k g_k), and refits m and s to the ``elite_fraction`` best, smoothed by
``smoothing``: m ← α m_elite + (1 - α) m, s ← α s_elite + (1 - α) s, with
s floored at ``min_std``. The iterate is m. Runs in the same solver loop and
output rule as MBD/EB-MBD.

Deviation: Wen and Topcu rank infeasible samples by the total violation of
several constraint functions; here the violation is the aggregated margin
-min_k g_k (the same order for a single constraint).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from ebmbd.barriers import aggregate_margin
from ebmbd.methods.base import Method, feasible_mask, positive_float
from ebmbd.noise import standard_normal
from ebmbd.problems import Evaluation


class CEMState(NamedTuple):
    mean: jnp.ndarray
    std: jnp.ndarray


@dataclass(frozen=True)
class CEM(Method):
    """Constrained CEM.

    Attributes:
        elite_fraction: fraction of the N samples refitted each iteration.
        init_std: initial sampling std (decision units).
        min_std: floor on the sampling std, to keep exploring.
        smoothing: α of the mean/std update.
    """

    elite_fraction: float = 0.1
    init_std: float = 1.0
    min_std: float = 0.01
    smoothing: float = 0.7

    name: ClassVar[str] = "cem"

    def __post_init__(self):
        super().__post_init__()
        if not 0 < self.elite_fraction <= 1:
            raise ValueError(f"elite_fraction must be in (0, 1], got {self.elite_fraction}")
        positive_float("init_std", self.init_std)
        positive_float("min_std", self.min_std)
        if not 0 < self.smoothing <= 1:
            raise ValueError(f"smoothing must be in (0, 1], got {self.smoothing}")

    @property
    def num_elites(self) -> int:
        return max(1, int(round(self.elite_fraction * self.num_samples)))

    def init(self, shape: tuple[int, ...], key: jax.Array) -> CEMState:
        dt = jnp.result_type(float)
        return CEMState(jnp.zeros(shape, dt), jnp.full(shape, self.init_std, dt))

    def sample(self, state: CEMState, k: jax.Array, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        noise = standard_normal(key, (self.num_samples, *shape), self.noise).astype(state.mean.dtype)
        return state.mean + state.std * noise

    def rank_key(self, evaluation: Evaluation) -> jax.Array:
        """Sort key, (N,), lower is better: feasible by J, then infeasible by violation."""
        feasible = feasible_mask(evaluation)
        margin = aggregate_margin(evaluation.constraints)
        violation = jnp.where(jnp.isfinite(margin), -margin, jnp.inf)
        cost = jnp.where(jnp.isfinite(evaluation.cost), evaluation.cost, jnp.inf)
        # Two-level key through lexicographic sort: (infeasible?, cost or violation).
        return jnp.stack([jnp.where(feasible, 0.0, 1.0), jnp.where(feasible, cost, violation)])

    def elite_indices(self, evaluation: Evaluation) -> jax.Array:
        """Indices of the ``num_elites`` best samples in feasible-first order, (num_elites,)."""
        return jnp.lexsort(self.rank_key(evaluation)[::-1])[: self.num_elites]

    def alive(self, state: CEMState, k: jax.Array, evaluation: Evaluation) -> jax.Array:
        return self._elite_mask(self.elite_indices(evaluation), evaluation.cost.shape[0])

    def step(
        self, state: CEMState, k: jax.Array, samples: jax.Array, evaluation: Evaluation, problem: Any
    ) -> tuple[CEMState, jax.Array]:
        """The refit and the elite mask from one sort."""
        idx = self.elite_indices(evaluation)
        return self._refit(state, samples, idx), self._elite_mask(idx, evaluation.cost.shape[0])

    @staticmethod
    def _elite_mask(idx: jax.Array, n: int) -> jax.Array:
        return jnp.zeros(n, bool).at[idx].set(True)

    def _refit(self, state: CEMState, samples: jax.Array, idx: jax.Array) -> CEMState:
        elites = samples[idx]
        m = jnp.mean(elites, axis=0)
        s = jnp.std(elites, axis=0)
        a = self.smoothing
        mean = a * m + (1 - a) * state.mean
        std = jnp.maximum(a * s + (1 - a) * state.std, self.min_std)
        return CEMState(mean.astype(state.mean.dtype), std.astype(state.std.dtype))

    def iterate(self, state: CEMState) -> jax.Array:
        return state.mean


__all__ = ["CEM", "CEMState"]
