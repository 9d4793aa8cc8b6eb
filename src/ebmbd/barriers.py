"""Barrier schedules: the emerging log barrier b(x, s) = -μ_s log(g(x) + c_s).

Paper symbols and code names:

==============  =====================================================
paper           code
==============  =====================================================
c_s             ``offset`` (constraint relaxation, shrinks to 0)
c_max           ``EmergingBarrier.c_max``
κ               ``EmergingBarrier.kappa``
μ_s             ``hardness`` (``EmergingBarrier.mu``, optionally decaying to ``mu_final``)
g(x)            ``constraints``, per-entry minima over the trajectory, shape (N, K)
==============  =====================================================

A barrier is a small immutable schedule object. The solver calls
``init_state``, then every step ``params`` (offset, hardness) and, after
evaluating the samples, ``update`` with the measured liveliness. The fixed
schedules ignore the measurements; adaptive ones use them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import jax.numpy as jnp

from ebmbd.diffusion import progress

Aggregation = Literal["min", "sum"]


def aggregate_margin(constraints: jnp.ndarray) -> jnp.ndarray:
    """g = min over entries; ``constraints`` (N, K) -> (N,). Empty K gives +inf."""
    if constraints.shape[-1] == 0:
        return jnp.full(constraints.shape[:-1], jnp.inf, constraints.dtype)
    return jnp.min(constraints, axis=-1)


def barrier_cost(constraints: jnp.ndarray, offset, hardness, aggregation: Aggregation = "min") -> jnp.ndarray:
    """Barrier value per sample, shape (N,); +inf where any g_k + c_s <= 0.

    ``aggregation="min"`` is the paper's b = -μ log(min_k g_k + c);
    ``"sum"`` is the interior-point form b = -μ Σ_k log(g_k + c), which keeps
    a gradient signal from every constraint, not only the closest one.
    """
    if aggregation == "min":
        relaxed = aggregate_margin(constraints) + offset
        safe = jnp.where(relaxed > 0, relaxed, 1.0)
        return jnp.where(relaxed > 0, -hardness * jnp.log(safe), jnp.inf)
    if aggregation == "sum":
        relaxed = constraints + offset
        safe = jnp.where(relaxed > 0, relaxed, 1.0)
        alive = jnp.all(relaxed > 0, axis=-1)
        return jnp.where(alive, -hardness * jnp.sum(jnp.log(safe), axis=-1), jnp.inf)
    raise ValueError(f"unknown aggregation {aggregation!r}; use 'min' or 'sum'")


class Barrier:
    """Base class for barrier schedules. Subclasses are frozen dataclasses."""

    aggregation: Aggregation = "min"

    def init_state(self, num_steps: int) -> Any:
        return ()

    def params(self, state: Any, k, num_steps: int) -> tuple[jnp.ndarray, jnp.ndarray]:
        """(offset c_s, hardness μ_s) for reverse step ``k``."""
        raise NotImplementedError

    def update(self, state: Any, k, num_steps: int, constraints, alive_fraction) -> Any:
        return state


def _check_aggregation(aggregation: str) -> None:
    if aggregation not in ("min", "sum"):
        raise ValueError(f"aggregation must be 'min' or 'sum', got {aggregation!r}")


@dataclass(frozen=True)
class EmergingBarrier(Barrier):
    """The paper's fixed emerging barrier.

    Offset c = c_max (1 - p^κ), where p is the progress of the reverse process,
    0 at its first step and exactly 1 at its last (see ``ebmbd.diffusion.progress``).
    This is the paper's c_s = c_max - c_max (s/S)^κ read with s/S as the
    fraction of the reverse process completed, so c runs from c_max to 0 as §IV
    requires (the formula read literally would grow from 0 to c_max).

    Hardness μ_s is ``mu`` when ``mu_final`` is None, otherwise it decays
    linearly in p from ``mu`` to ``mu_final``.

    Deviation from the paper's density exp(-J/λ - b): as in the authors' code,
    the barrier is added to J *before* dividing by the temperature, so the
    weights are softmax(-(J + b)/λ). μ here equals λ·μ in the paper's formula.
    """

    c_max: float = 0.8
    kappa: float = 0.31
    mu: float = 1.0
    mu_final: float | None = None
    aggregation: Aggregation = "min"

    def __post_init__(self):
        if not self.c_max >= 0:
            raise ValueError(f"c_max must be >= 0, got {self.c_max}; it is the initial offset c_S")
        if not self.kappa > 0:
            raise ValueError(f"kappa must be > 0, got {self.kappa}; it shapes c = c_max (1 - p^kappa)")
        if not self.mu >= 0:
            raise ValueError(f"mu must be >= 0, got {self.mu}; it is the barrier hardness")
        if self.mu_final is not None and not self.mu_final >= 0:
            raise ValueError(f"mu_final must be >= 0 or None, got {self.mu_final}")
        _check_aggregation(self.aggregation)

    def offset(self, k, num_steps: int) -> jnp.ndarray:
        """c_s for reverse step ``k``; exactly 0 on the last step."""
        return self.c_max * (1.0 - progress(k, num_steps) ** self.kappa)

    def hardness(self, k, num_steps: int) -> jnp.ndarray:
        """μ_s for reverse step ``k``."""
        if self.mu_final is None:
            return jnp.asarray(self.mu, jnp.float32)
        p = progress(k, num_steps)
        return self.mu + (self.mu_final - self.mu) * p

    def params(self, state, k, num_steps):
        return self.offset(k, num_steps), self.hardness(k, num_steps)
