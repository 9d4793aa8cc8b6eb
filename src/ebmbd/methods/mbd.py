"""Model-Based Diffusion and Emerging-Barrier MBD: one implementation.

EB-MBD is MBD with a barrier schedule; MBD is the case ``barrier=None``.

Paper (Algorithm 1) to code, for reverse step s = S..1 (``k = S - s``):

* x_s: ``MBDState.x``, the diffusion iterate, shape ``decision_shape``.
  x_S ~ N(0, I) (the authors' code does the same).
* 𝒳_s ~ N(x_s / √ᾱ_{s-1}, σ_s² I): ``sample``. σ_s² is set by
  ``sampling_variance``:

  - ``"posterior"`` (default): σ² = 1/ᾱ_{s-1} - 1, the variance of
    p(x_0 | x_s) under the DDPM forward process, which is what the Monte Carlo
    score of eq. (5) needs; the authors' code uses it too.
  - ``"algorithm"``: σ² = 1/√ᾱ_{s-1} - 1, Algorithm 1 and eq. (5) taken
    literally. We read the square root as a typo (it does not follow from
    the forward process) but keep it selectable.

* weights ∝ exp(-Ĵ/λ), Ĵ = J + b(x, s): softmax over alive samples; dead
  samples (b = ∞, NaN, or infeasible when there is no barrier) get exactly
  zero weight. Deviation: the paper writes exp(-J/λ - b); like the authors'
  code we divide the barrier by λ as well, so their μ values carry over.
  If every sample is dead the weights fall back to uniform (the authors'
  choice), i.e. the iterate follows the plain sample mean.
* γ (eq. 5) and the DDPM update x_{s-1} = (x_s + (1 - ᾱ_s) γ)/√α_s: the
  x_s terms cancel exactly, leaving x_{s-1} = √ᾱ_{s-1} · x̄_s with x̄_s the
  weighted sample mean. We implement this closed form (the same numbers,
  without the ᾱ_s index that does not exist at s = S).
* ς_s = 0: the reverse process adds no noise, as in MBD.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal, NamedTuple

import jax.numpy as jnp

from ebmbd.barriers import Barrier, EmergingBarrier, aggregate_margin, barrier_cost
from ebmbd.diffusion import noise_schedule, step_alpha_bar
from ebmbd.methods.base import Method, feasible_mask, masked_softmax, positive_float
from ebmbd.noise import standard_normal
from ebmbd.problems import Evaluation


class MBDState(NamedTuple):
    x: jnp.ndarray
    barrier: Any = ()


@dataclass(frozen=True)
class MBD(Method):
    """Model-Based Diffusion (Pan et al., 2024) with ς_s = 0.

    Attributes:
        temperature: λ in p ∝ exp(-J/λ).
        beta_start, beta_end: the linear β schedule.
        sampling_variance: ``"posterior"`` or ``"algorithm"`` (see module doc).
    """

    temperature: float = 0.01
    beta_start: float = 1e-4
    beta_end: float = 1e-2
    sampling_variance: Literal["posterior", "algorithm"] = "posterior"

    name: ClassVar[str] = "mbd"

    def __post_init__(self):
        super().__post_init__()
        positive_float("temperature", self.temperature)
        if not 0 < self.beta_start <= self.beta_end < 1:
            raise ValueError(
                "need 0 < beta_start <= beta_end < 1, got "
                f"beta_start={self.beta_start}, beta_end={self.beta_end}"
            )
        if self.sampling_variance not in ("posterior", "algorithm"):
            raise ValueError(
                f"sampling_variance must be 'posterior' or 'algorithm', got {self.sampling_variance!r}"
            )

    @property
    def barrier_schedule(self) -> Barrier | None:
        return None

    @property
    def schedule(self):
        return noise_schedule(self.num_steps, self.beta_start, self.beta_end)

    def sampling_std(self, k) -> jnp.ndarray:
        """σ_s for reverse step ``k``."""
        ab = step_alpha_bar(self.schedule, k)
        inv = 1.0 / ab if self.sampling_variance == "posterior" else 1.0 / jnp.sqrt(ab)
        return jnp.sqrt(inv - 1.0)

    # -- hooks -------------------------------------------------------------
    def init(self, shape, key):
        barrier = self.barrier_schedule
        bstate = () if barrier is None else barrier.init_state(self.num_steps)
        return MBDState(standard_normal(key, shape, self.noise), bstate)

    def sample(self, state, k, key, shape):
        ab = step_alpha_bar(self.schedule, k)
        noise = standard_normal(key, (self.num_samples, *shape), self.noise)
        return state.x / jnp.sqrt(ab) + self.sampling_std(k) * noise

    def relaxation(self, state, k):
        barrier = self.barrier_schedule
        if barrier is None:
            return super().relaxation(state, k)
        offset, hardness = barrier.params(state.barrier, k, self.num_steps)
        return jnp.asarray(offset, jnp.float32), jnp.asarray(hardness, jnp.float32)

    def augmented_cost(self, state, k, evaluation: Evaluation) -> jnp.ndarray:
        """Ĵ = J + b(x, s); +inf for dead samples."""
        barrier = self.barrier_schedule
        if barrier is None:
            return jnp.where(feasible_mask(evaluation), evaluation.cost, jnp.inf)
        offset, hardness = self.relaxation(state, k)
        b = barrier_cost(evaluation.constraints, offset, hardness, barrier.aggregation)
        return evaluation.cost + b

    def alive(self, state, k, evaluation):
        return jnp.isfinite(self.augmented_cost(state, k, evaluation))

    def update(self, state, k, samples, evaluation, problem):
        j_hat = self.augmented_cost(state, k, evaluation)
        alive = jnp.isfinite(j_hat)
        logits = -jnp.where(alive, j_hat, 0.0) / self.temperature
        # Huge Ĵ/λ overflows to -inf; then shift by the best Ĵ first (same weights, no overflow).
        best = jnp.min(jnp.where(alive, j_hat, jnp.inf))
        shifted = -jnp.where(alive, j_hat - jnp.where(jnp.isfinite(best), best, 0.0), 0.0) / self.temperature
        logits = jnp.where(jnp.all(jnp.isfinite(logits)), logits, shifted)
        weights = masked_softmax(logits, alive)
        mean = jnp.tensordot(weights, samples, axes=1)
        mean = self.post_mean(state, k, mean, problem)
        barrier = self.barrier_schedule
        bstate = state.barrier
        if barrier is not None:
            bstate = barrier.update(bstate, k, self.num_steps, evaluation.constraints, jnp.mean(alive))
        ab = step_alpha_bar(self.schedule, k)
        return MBDState(jnp.sqrt(ab) * mean, bstate)

    def post_mean(self, state, k, mean, problem):
        """Hook on the weighted mean x̄_s before the DDPM update; identity here."""
        return mean

    def iterate(self, state):
        return state.x


@dataclass(frozen=True)
class EBMBD(MBD):
    """Emerging-Barrier MBD (paper Algorithm 1): MBD on Ĵ = J + b(x, s).

    Attributes:
        barrier: the schedule of (c_s, μ_s); ``EmergingBarrier`` is the paper's,
            any :class:`ebmbd.barriers.Barrier` works.
    """

    barrier: Barrier = EmergingBarrier()

    name: ClassVar[str] = "eb-mbd"

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.barrier, Barrier):
            raise TypeError(
                f"barrier must be an ebmbd Barrier such as ebmbd.EmergingBarrier(...), "
                f"got {type(self.barrier).__name__}"
            )

    @property
    def barrier_schedule(self) -> Barrier:
        return self.barrier


__all__ = ["MBD", "EBMBD", "MBDState", "masked_softmax", "aggregate_margin"]
