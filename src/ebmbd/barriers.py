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
from typing import Any, Literal, NamedTuple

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
        p = progress(k, num_steps)
        return jnp.where(p >= 1.0, 0.0, self.c_max * (1.0 - p**self.kappa))

    def hardness(self, k, num_steps: int) -> jnp.ndarray:
        """μ_s for reverse step ``k``."""
        if self.mu_final is None:
            return jnp.asarray(self.mu, jnp.float32)
        p = progress(k, num_steps)
        return self.mu + (self.mu_final - self.mu) * p

    def params(self, state, k, num_steps):
        return self.offset(k, num_steps), self.hardness(k, num_steps)


# ---------------------------------------------------------------------------
# Adaptive emerging barrier (issue 5): c_s and μ_s driven by measured liveliness.
# ---------------------------------------------------------------------------

#: Offset used on the very first step, before anything has been measured: large
#: enough that every finite sample is alive (the step is a plain MBD step).
CALIBRATION_OFFSET = 1.0e6


class AdaptiveState(NamedTuple):
    """Carried through the solver's scan. All scalars (float32).

    Attributes:
        offset: c for the next step.
        hardness: μ for the next step.
        c_max: the calibrated initial offset (set after step 0).
    """

    offset: jnp.ndarray
    hardness: jnp.ndarray
    c_max: jnp.ndarray


def _finite_quantile(g: jnp.ndarray, q: float) -> jnp.ndarray:
    """q-quantile of ``g`` (N,), with NaN treated as -inf (a dead sample)."""
    g = jnp.where(jnp.isnan(g), -jnp.inf, g)
    return jnp.quantile(g, q, method="lower")


@dataclass(frozen=True)
class AdaptiveBarrier(Barrier):
    """An emerging barrier whose schedule (c_s, μ_s) is driven by measured liveliness.

    Same barrier b(x, s) = -μ_s log(g(x) + c_s) as :class:`EmergingBarrier`, used by the
    same solver; only the schedule differs. It needs no problem-specific constant:
    every offset is measured in units of the problem's own constraint values g.

    Schedule, for reverse step k = 0..S-1 with progress p = k / (S - 1):

    1. **Calibration (k = 0).** Nothing is measured yet, so c_0 is
       ``CALIBRATION_OFFSET`` (every finite sample alive, a plain MBD step). From the
       first step's samples, c_max = max(0, -Q_{1-ρ₀}(g)): the smallest offset at
       which a fraction ``initial_alive`` = ρ₀ of them is alive. This replaces the
       hand-tuned c_max.
    2. **Liveliness tracking.** After step k, with g_i the sample margins just
       measured, the offset that would keep a fraction ρ = ``target_alive`` alive is
       c_req = max(0, -Q_{1-ρ}(g)). The next offset is

           c_{k+1} = min(e_{k+1}, max(c_req, c_k - Δ_max)),   Δ_max = ``max_rate`` · σ_g,

       so c shrinks as fast as the samples allow (tightens faster while many are
       alive), backs off up to c_req when too few are alive, and never exceeds the
       closing envelope e_k = c_max · max(0, 1 - p / p_close) (``close_at`` = p_close).
       For p >= p_close, c_s = 0 exactly: the last steps run on the true constraint.
    3. **Hardness.** log μ_{k+1} = log μ_k + ``mu_gain`` · (ρ - a_k), clipped to
       [μ₀ / ``mu_range``, μ₀ · ``mu_range``], with a_k the measured alive fraction.
       With c tracked, a_k ≈ ρ and μ barely moves; when the envelope forces c down
       faster than the samples follow (and in the final c = 0 phase) a_k < ρ and μ
       grows, which widens the boundary layer and pushes the iterate off the boundary.

    Derivation from Theorem 1. In the local regime the iterate sits in the boundary
    layer g(x*) >= μ/L_J - c_{s+1}, and a sample is alive with probability at least
    Φ((μ_{s+1}/L_J - d_s + c_s - c_{s+1}) / σ_s), d_s the drift term. Keeping it >= ρ
    needs the emergence rate c_{s+1} - c_s <= μ_{s+1}/L_J - d_s - σ_s Φ⁻¹(ρ). L_J, d_s
    and the linearisation are unknown for a black-box problem, but the left side of
    the bound is exactly the alive probability at the next offset, which the samples
    measure: c_req is the empirical version of the largest emergence step that keeps
    P(alive) >= ρ. Δ_max = ``max_rate`` · σ_g (σ_g the spread of g over the samples,
    σ_s‖∇g‖ under Assumption 1) caps a single step at a fraction of the sampling
    spread, the Φ-argument scale of the bound. When the bound cannot be met (too few
    alive) the theorem's other lever is μ: raising μ_{s+1} raises μ/L_J, which is
    what step 3 does, instead of a hand-chosen larger μ for every run.

    Deviations and limits: c_req uses the samples of step k to set c_{k+1} (one-step
    lag); the barrier state is updated from the min-aggregated margin whatever the
    ``aggregation`` (both aggregations have the same alive set). Only the envelope
    guarantees c = 0 at the end; feasibility of the output still needs some sample
    with g >= 0 in the solver's fallback window (``close_at`` <= 1 - fallback_window
    keeps that window on the true constraint).

    Attributes:
        target_alive: ρ, the alive fraction the offset tracks.
        initial_alive: ρ₀, the alive fraction that sets c_max after step 0.
        close_at: p_close, progress at which c reaches 0 and stays there.
        max_rate: largest tightening per step, in units of σ_g (std of g over samples).
        mu: μ₀, the initial hardness.
        mu_gain: gain of the log-μ controller.
        mu_range: μ stays within [μ₀ / mu_range, μ₀ · mu_range].
        aggregation: ``"min"`` (paper) or ``"sum"`` (per-entry log barriers).
    """

    target_alive: float = 0.5
    initial_alive: float = 0.9
    close_at: float = 0.85
    max_rate: float = 1.0
    mu: float = 1.0
    mu_gain: float = 1.0
    mu_range: float = 100.0
    aggregation: Aggregation = "min"

    def __post_init__(self):
        for nm in ("target_alive", "initial_alive"):
            v = getattr(self, nm)
            if not 0 < v < 1:
                raise ValueError(f"{nm} must be in (0, 1), got {v}; it is a fraction of alive samples")
        if not 0 < self.close_at <= 1:
            raise ValueError(f"close_at must be in (0, 1], got {self.close_at}; the progress where c = 0")
        if not self.max_rate > 0:
            raise ValueError(f"max_rate must be > 0, got {self.max_rate}")
        if not self.mu > 0:
            raise ValueError(f"mu must be > 0, got {self.mu}; it is the initial barrier hardness")
        if not self.mu_gain >= 0:
            raise ValueError(f"mu_gain must be >= 0, got {self.mu_gain}; 0 keeps mu fixed")
        if not self.mu_range >= 1:
            raise ValueError(f"mu_range must be >= 1, got {self.mu_range}")
        _check_aggregation(self.aggregation)

    def init_state(self, num_steps: int) -> AdaptiveState:
        f = jnp.float32
        return AdaptiveState(f(CALIBRATION_OFFSET), f(self.mu), f(0.0))

    def params(self, state: AdaptiveState, k, num_steps: int):
        closed = progress(k, num_steps) >= self.close_at
        return jnp.where(closed, 0.0, state.offset).astype(jnp.float32), state.hardness

    def envelope(self, c_max, k, num_steps: int) -> jnp.ndarray:
        """e_k = c_max · max(0, 1 - p_k / p_close): the largest offset allowed at step k."""
        return c_max * jnp.clip(1.0 - progress(k, num_steps) / self.close_at, 0.0, 1.0)

    def update(self, state: AdaptiveState, k, num_steps: int, constraints, alive_fraction) -> AdaptiveState:
        g = aggregate_margin(constraints)
        g = jnp.where(jnp.isnan(g), -jnp.inf, g)
        first = jnp.asarray(k) == 0
        c_cal = jnp.maximum(0.0, -_finite_quantile(g, 1.0 - self.initial_alive))
        c_cal = jnp.where(jnp.isfinite(c_cal), c_cal, 0.0)
        c_max = jnp.where(first, c_cal, state.c_max)
        c_now = jnp.where(first, c_max, state.offset)
        c_req = jnp.maximum(0.0, -_finite_quantile(g, 1.0 - self.target_alive))
        finite = jnp.isfinite(g)
        n = jnp.maximum(jnp.sum(finite), 1)
        gf = jnp.where(finite, g, 0.0)
        mean = jnp.sum(gf) / n
        sigma_g = jnp.sqrt(jnp.sum(jnp.where(finite, (gf - mean) ** 2, 0.0)) / n)
        tightened = c_now - self.max_rate * sigma_g
        c_next = jnp.minimum(self.envelope(c_max, k + 1, num_steps), jnp.maximum(c_req, tightened))
        c_next = jnp.where(jnp.isfinite(c_next), c_next, 0.0)
        a = jnp.where(first, self.target_alive, alive_fraction)
        log_mu = jnp.log(state.hardness) + self.mu_gain * (self.target_alive - a)
        lo, hi = jnp.log(self.mu / self.mu_range), jnp.log(self.mu * self.mu_range)
        mu_next = jnp.exp(jnp.clip(log_mu, lo, hi))
        f = jnp.float32
        return AdaptiveState(f(c_next), f(mu_next), f(c_max))
