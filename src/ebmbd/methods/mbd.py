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

import functools
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd import quantiles
from ebmbd.barriers import AdaptiveBarrier, Barrier, aggregate_margin, barrier_cost
from ebmbd.diffusion import noise_schedule, step_alpha_bar
from ebmbd.methods.base import Method, feasible_mask, masked_softmax, positive_float, positive_int
from ebmbd.noise import Generator, standard_normal
from ebmbd.problems import Evaluation

#: The temperature rules of ``EBMBD(temperature=...)`` besides a number.
TEMPERATURE_RULES = ("spread", "auto", "cost-spread", "ess")


class MBDState(NamedTuple):
    """``x`` the iterate (*shape), or (C, *shape) with C > 1 chains; ``barrier`` the barrier's
    state (one per chain); ``chain`` the index of the chain returned (``()`` with one chain);
    ``fraction`` the share f of smooth-noise samples with ``correlated_fraction="adaptive"``
    (``()`` otherwise)."""

    x: jnp.ndarray
    barrier: Any = ()
    chain: Any = ()
    fraction: Any = ()


def boltzmann_weights(j_hat: jnp.ndarray, temperature) -> jnp.ndarray:
    """softmax(-Ĵ/λ) over the finite entries of ``j_hat`` (N,), exactly 0 elsewhere."""
    alive = jnp.isfinite(j_hat)
    logits = -jnp.where(alive, j_hat, 0.0) / temperature
    # Huge Ĵ/λ overflows to -inf; then shift by the best Ĵ first (same weights, no overflow).
    best = jnp.min(jnp.where(alive, j_hat, jnp.inf))
    shifted = -jnp.where(alive, j_hat - jnp.where(jnp.isfinite(best), best, 0.0), 0.0) / temperature
    logits = jnp.where(jnp.all(jnp.isfinite(logits)), logits, shifted)
    return masked_softmax(logits, alive)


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
    auto_temperature: ClassVar[bool] = False

    def __post_init__(self):
        super().__post_init__()
        if self.auto_temperature and isinstance(self.temperature, str):
            if self.temperature not in TEMPERATURE_RULES:
                raise ValueError(
                    f"temperature must be a positive number or one of {TEMPERATURE_RULES}, "
                    f"got {self.temperature!r}"
                )
        else:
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
    def schedule(self) -> jax.Array:
        return noise_schedule(self.num_steps, self.beta_start, self.beta_end)

    def sampling_std(self, k: jax.Array) -> jax.Array:
        """σ_s for reverse step ``k``."""
        ab = step_alpha_bar(self.schedule, k)
        inv = 1.0 / ab if self.sampling_variance == "posterior" else 1.0 / jnp.sqrt(ab)
        return jnp.sqrt(inv - 1.0)

    # -- hooks -------------------------------------------------------------
    def init(self, shape: tuple[int, ...], key: jax.Array) -> MBDState:
        barrier = self.barrier_schedule
        bstate = () if barrier is None else barrier.init_state(self.num_steps)
        return MBDState(standard_normal(key, shape, self.noise), bstate)

    def sample(self, state: MBDState, k: jax.Array, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        ab = step_alpha_bar(self.schedule, k)
        noise = self.draw_noise(key, (self.num_samples, *shape), state.fraction)
        return state.x / jnp.sqrt(ab) + self.sampling_std(k) * noise

    def draw_noise(self, key: jax.Array, shape: tuple[int, ...], fraction: Any = ()) -> jax.Array:
        """The standard-normal perturbations ε of the samples, ``shape`` (N, *decision_shape);
        ``fraction`` is the state's share of smooth-noise samples (``()``: none in the state)."""
        return standard_normal(key, shape, self.noise)

    def weights(self, state: MBDState, k: jax.Array, evaluation: Evaluation, j_hat: jax.Array) -> jax.Array:
        """Sample weights ∝ exp(-Ĵ/λ) over alive samples, (N,); see the module doc."""
        return boltzmann_weights(j_hat, self.temperature)

    def relaxation(self, state: MBDState, k: jax.Array) -> tuple[jax.Array, jax.Array]:
        barrier = self.barrier_schedule
        if barrier is None:
            return super().relaxation(state, k)
        offset, hardness = barrier.params(state.barrier, k, self.num_steps)
        return jnp.asarray(offset, jnp.float32), jnp.asarray(hardness, jnp.float32)

    def augmented_cost(self, state: MBDState, k: jax.Array, evaluation: Evaluation) -> jax.Array:
        """Ĵ = J + b(x, s), (N,); +inf for dead samples."""
        barrier = self.barrier_schedule
        if barrier is None:
            return jnp.where(feasible_mask(evaluation), evaluation.cost, jnp.inf)
        offset, hardness = self.relaxation(state, k)
        b = barrier_cost(evaluation.constraints, offset, hardness, barrier.aggregation)
        return evaluation.cost + b

    def alive(self, state: MBDState, k: jax.Array, evaluation: Evaluation) -> jax.Array:
        """Samples with finite Ĵ, (N,) bool."""
        return jnp.isfinite(self.augmented_cost(state, k, evaluation))

    def step(
        self, state: MBDState, k: jax.Array, samples: jax.Array, evaluation: Evaluation, problem: Any
    ) -> tuple[MBDState, jax.Array]:
        """The next state and the alive mask (N,), both from one Ĵ = ``augmented_cost``."""
        j_hat = self.augmented_cost(state, k, evaluation)
        alive = jnp.isfinite(j_hat)
        weights = self.weights(state, k, evaluation, j_hat)
        mean = jnp.tensordot(weights, samples, axes=1)
        mean = self.post_mean(state, k, mean, problem)
        mean = self.safeguard_mean(state, k, mean, samples, weights, alive, problem)
        barrier = self.barrier_schedule
        bstate = state.barrier
        if barrier is not None:
            bstate = barrier.update(bstate, k, self.num_steps, evaluation.constraints, jnp.mean(alive))
        ab = step_alpha_bar(self.schedule, k)
        fraction = self.next_fraction(state, weights, alive)
        return MBDState(jnp.sqrt(ab) * mean, bstate, fraction=fraction), alive

    def next_fraction(self, state: MBDState, weights: jax.Array, alive: jax.Array) -> Any:
        """The next step's share of smooth-noise samples; the state's own (``()``) here."""
        return state.fraction

    def post_mean(self, state: MBDState, k: jax.Array, mean: jax.Array, problem: Any) -> jax.Array:
        """Hook on the weighted mean x̄_s before the DDPM update; identity here."""
        return mean

    def safeguard_mean(
        self,
        state: MBDState,
        k: jax.Array,
        mean: jax.Array,
        samples: jax.Array,
        weights: jax.Array,
        alive: jax.Array,
        problem: Any,
    ) -> jax.Array:
        """Hook on x̄_s after ``post_mean``; identity here (see ``EBMBD.safeguard``)."""
        return mean

    def iterate(self, state: MBDState) -> jax.Array:
        return state.x


#: With ``temperature="auto"`` the cost is rescaled so that its median over the alive
#: samples is this value, and λ = ``AUTO_LAMBDA``: the paper's λ = 0.01 on costs of the
#: paper's size (hundreds), whatever the units of the user's cost.
REFERENCE_COST = 100.0
AUTO_LAMBDA = 0.01


def ess_weights(score: jnp.ndarray, extra: jnp.ndarray, valid: jnp.ndarray, fraction) -> jnp.ndarray:
    """Weights ∝ exp(-score/λ + extra) over ``valid`` entries with λ set by bisection.

    λ is chosen so that the effective sample size (Σw)²/Σw² is ``fraction`` of the
    number of valid entries (at least 1): 24 bisection steps on log λ over
    [σ e^-12, σ e^8], σ the spread (std) of ``score`` over the valid entries. Scaling
    ``score`` by any factor scales λ by the same factor, so the weights do not change.
    ``score``, ``extra``, ``valid``: (N,). Returns (N,) weights summing to 1 (uniform
    over all N if nothing is valid).
    """
    n = jnp.sum(valid)
    target = jnp.maximum(1.0, fraction * n)
    s = jnp.where(valid, score, 0.0)
    s = s - jnp.min(jnp.where(valid, s, jnp.inf))
    s = jnp.where(valid & jnp.isfinite(s), s, 0.0)
    e = jnp.where(valid, extra, 0.0)
    mean = jnp.sum(s) / jnp.maximum(n, 1)
    spread = jnp.sqrt(jnp.sum(jnp.where(valid, (s - mean) ** 2, 0.0)) / jnp.maximum(n, 1))
    spread = jnp.where(spread > 0, spread, 1.0)

    def logits(log_lam):
        return jnp.where(valid, -s / jnp.exp(log_lam) + e, -jnp.inf)

    def ess(log_lam):
        lg = logits(log_lam)
        w = jnp.exp(lg - jnp.max(lg))
        w = jnp.where(valid, w, 0.0)
        return jnp.sum(w) ** 2 / jnp.maximum(jnp.sum(w * w), 1e-30)

    def body(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        small = ess(mid) < target
        return jnp.where(small, mid, lo), jnp.where(small, hi, mid)

    lo0 = jnp.log(spread) - 12.0
    _, hi = jax.lax.fori_loop(0, 24, body, (lo0, lo0 + 20.0))
    return masked_softmax(logits(hi), valid)


def rescaled_cost(cost: jnp.ndarray, j_hat: jnp.ndarray, alive: jnp.ndarray) -> jnp.ndarray:
    """J~ + b with J~ = ``REFERENCE_COST`` · J / median |J| (median over the alive samples), (N,).

    ``j_hat`` = J + b is the augmented cost (+inf for dead samples); the barrier b is kept
    as it is, so μ is in units of the rescaled cost.
    """
    typical = quantiles.nanmedian(jnp.where(alive, jnp.abs(cost), jnp.nan))
    typical = jnp.where(jnp.isfinite(typical) & (typical > 0), typical, 1.0)
    return REFERENCE_COST * cost / typical + (j_hat - cost)


def spread_weights(cost: jnp.ndarray, extra: jnp.ndarray, valid: jnp.ndarray, quantile, lam) -> jnp.ndarray:
    """Weights ∝ exp(-(J - J_min) / (λ (Q_q(J) - J_min)) + extra) over ``valid`` entries.

    J_min and the q-quantile Q_q are taken over the valid entries of ``cost``; the
    spread Q_q - J_min (the max - min if it is 0, else 1) makes the cost term invariant
    to J -> aJ + b for every a > 0 and b. ``extra`` is added to the logits as it is
    (the barrier's -b/λ). ``cost``, ``extra``, ``valid``: (N,). Returns (N,) weights
    summing to 1 (uniform over all N if nothing is valid).
    """
    j = jnp.where(valid, cost, jnp.nan)
    j_min = jnp.nanmin(j)
    spread = quantiles.nanquantile(j, quantile) - j_min
    full = jnp.nanmax(j) - j_min
    spread = jnp.where(spread > 0, spread, jnp.where(full > 0, full, 1.0))
    spread = jnp.where(jnp.isfinite(spread), spread, 1.0)
    z = jnp.where(valid, (cost - jnp.where(jnp.isfinite(j_min), j_min, 0.0)) / spread, 0.0)
    logits = -z / lam + jnp.where(valid, extra, 0.0)
    return masked_softmax(logits, valid & jnp.isfinite(logits))


def smoothing_kernel(horizon: int, length: float) -> np.ndarray:
    """K (H, H), float64: K_tj ∝ exp(-(t - j)² / (2 ℓ²)), ℓ = ``length``, each row of unit norm."""
    t = np.arange(horizon, dtype=np.float64)
    k = np.exp(-((t[:, None] - t[None, :]) ** 2) / (2.0 * length**2))
    return k / np.sqrt(np.sum(k * k, axis=1, keepdims=True))


@functools.lru_cache(maxsize=64)
def smoothing_basis(horizon: int, length: float) -> np.ndarray:
    """A (H, r) with A Aᵀ = K Kᵀ to truncation, K = :func:`smoothing_kernel` (``horizon``, ``length``).

    A = U_r Λ_r^½ from the eigendecomposition K Kᵀ = U Λ Uᵀ (float64), keeping the r eigenvalues
    above 1e-6 of the largest (r = 10 at H = 70, ℓ = 10; every entry of A Aᵀ within 3e-6 of
    K Kᵀ's for H <= 300, ℓ <= 30).
    """
    k = smoothing_kernel(horizon, length)
    lam, vec = np.linalg.eigh(k @ k.T)
    lam, vec = lam[::-1], vec[:, ::-1]
    r = int(np.sum(lam > lam[0] * 1e-6))
    return vec[:, :r] * np.sqrt(np.clip(lam[:r], 0.0, None))


def correlated(z: jnp.ndarray, length: float) -> jnp.ndarray:
    """Smooth standard-normal draws z (N, H, ...) along axis 1: ε = A w, N(0, K Kᵀ) per coordinate.

    K is the unit-row-norm Gaussian kernel of ℓ = ``length`` steps, so every ε_t is still
    N(0, 1) but neighbouring steps are correlated. It is drawn in the Karhunen-Loève form of
    :func:`smoothing_basis`: w = z[:, :r], the first r of each sample's normals along the
    horizon, and A (H, r), so a sample costs 2 H r multiply-adds per coordinate rather than the
    2 H² of K z (the same covariance to truncation, other numbers). Decisions with a single
    axis (black-box ``Problem``) are left as they are.
    """
    if length <= 0 or z.ndim < 3:
        return z
    basis = jnp.asarray(smoothing_basis(int(z.shape[1]), float(length)), z.dtype)
    return jnp.einsum("tr,nr...->nt...", basis, z[:, : basis.shape[1]])


def smooth_rows(n: int, fraction) -> jnp.ndarray:
    """(n,) bool, the samples whose noise is smoothed: every 1/f-th, spread evenly over the batch
    (so each chain gets its share); f = ``fraction``, a number or a traced scalar."""
    i = jnp.arange(n)
    return jnp.floor((i + 1) * fraction) > jnp.floor(i * fraction)


#: ``correlated_fraction="adaptive"``: the share f of smooth-noise samples starts at MIX_START and
#: after each step moves by MIX_RATE towards the share of the step's weight those samples carry,
#: clipped to [MIX_MIN, 1 - MIX_MIN] (chosen on the suite's tune seeds, docs/suite.md).
MIX_START, MIX_RATE, MIX_MIN = 0.5, 0.5, 0.1
#: ℓ of the default's smooth noise, in steps (with a temperature rule and one chain).
DEFAULT_CORRELATION = 10.0


@dataclass(frozen=True)
class EBMBD(MBD):
    """Emerging-Barrier MBD (paper Algorithm 1): MBD on Ĵ = J + b(x, s).

    The paper's configuration is explicit: ``EBMBD(temperature=0.01,
    barrier=ebmbd.presets.PAPER_2D_BARRIER)``, whose numeric temperature keeps
    ``fallback_window=0.1`` and ``output_rule="iterate"`` (``ebmbd.envs.obstacles2d.methods()``).
    The defaults need no problem constant: ``temperature="spread"`` (scale-free in the cost,
    λ set by the spread of the samples' costs), the :class:`~ebmbd.barriers.AdaptiveBarrier`
    (offsets measured in the constraint's own units), ``fallback_window=1.0`` (an infeasible
    final iterate is replaced by the cheapest feasible sample of the whole run),
    ``output_rule="iterate"`` (a feasible final iterate is returned as it is) and sampling
    noise that mixes white and smooth draws, the share of smooth ones set by their weights
    (``noise_correlation=10.0``, ``correlated_fraction="adaptive"``; a deviation from eq. (5),
    see below; ``noise_correlation=0.0`` samples white noise only). With
    ``"auto"``, ``"ess"`` or ``"cost-spread"`` the output rule defaults to
    ``"lowest-cost"`` and the window to 1.0. With a numeric temperature
    ``fallback_window`` and ``output_rule`` default to the base method's 0.1 and
    ``"iterate"``, the noise to white draws from JAX's ``"threefry"``, so a configuration that names λ
    and its barrier is exactly the paper's form (see ``docs/suite.md`` for what each
    default measured). With a temperature rule (any string) the noise defaults to
    ``"hash"`` (:mod:`ebmbd.noise`: the same statistics, about 3x cheaper on a CPU);
    ``noise="threefry"`` runs the default on JAX's own stream.

    Attributes:
        barrier: the schedule of (c_s, μ_s); ``EmergingBarrier`` is the paper's,
            any :class:`ebmbd.barriers.Barrier` works.
        temperature: λ, a positive number (weights softmax(-Ĵ/λ), the authors' form), or
            a rule that sets it from the samples of each step (alive samples only):

            - ``"spread"`` (default): Ĵ' = 100 J / median|J| + b (as ``"auto"``), then
              weights ∝ exp(-(Ĵ' - Ĵ'_min) / (λ_q (Q_q(Ĵ') - Ĵ'_min))), Q_q the
              ``spread_quantile`` of Ĵ' and λ_q = ``spread_lambda``: the sample at the
              q-quantile has logit -1/λ_q whatever the units of J, and the barrier keeps
              the weight it has under ``"auto"`` (μ in units of the rescaled cost).
            - ``"auto"``: J̃ = 100 J / median|J| and λ = 0.01, so that multiplying the
              cost by any positive factor leaves the weights, hence the plan, unchanged.
            - ``"cost-spread"``: weights ∝ exp(-(J - J_min) / (λ_q (Q_q(J) - J_min)) - b/0.01),
              invariant to J -> aJ + c, with the barrier not rescaled.
            - ``"ess"``: weights ∝ exp(-J/λ - b) with λ set each step by bisection so
              that the effective sample size is ``target_ess`` times the number of alive samples.
        spread_quantile, spread_lambda: q and λ_q of ``"spread"`` and ``"cost-spread"``.
        target_ess: see ``temperature="ess"``.
        restore: when every sample is dead, weight the samples by their margin
            (softmax of g at the ``target_ess`` effective sample size) instead of
            uniformly, so the iterate moves towards feasibility.
        safeguard: if the weighted mean x̄_s is itself dead (g(x̄_s) + c_s <= 0), replace
            it by the alive sample of largest weight (one extra evaluation per step).
        noise_correlation: ℓ > 0 smooths the sampling noise of trajectory decisions
            along the horizon with a Gaussian kernel of ℓ steps (unit variance per entry;
            :func:`correlated`); 0.0 keeps it white. ``None`` (default): ``DEFAULT_CORRELATION``
            = 10.0 with a temperature rule and one chain, else 0.0.
            Deviation from the paper: smoothed samples come from N(x_s/√ᾱ, σ_s² K Kᵀ), not the
            isotropic Gaussian of eq. (5), so the weighted mean is a Monte-Carlo estimate under
            that (or, with a fraction, the mixed) proposal.
        correlated_fraction: the fraction f of the samples whose noise is smoothed when
            ℓ > 0 (every 1/f-th sample; the others white). Smooth noise bends a whole
            stretch of the trajectory, white noise single steps; the weights choose between
            the two kinds each step (measured in ``docs/suite.md``: it finds side gaps in a
            wall, and loses arrival on other families). ``"adaptive"``: f is part of the
            state and follows what the samples show, f <- clip((1 - r) f + r Σ_{i smooth} w_i,
            f_min, 1 - f_min) after each step (w the step's weights; the cross-entropy update of
            a two-component mixture's proportion, damped by r = ``MIX_RATE`` and clipped by
            f_min = ``MIX_MIN`` so that neither kind disappears; f₀ = ``MIX_START``; a step
            with no alive sample leaves f as it is). Needs ℓ > 0 and ``chains=1``. With ℓ = 10
            it lifts the suite's narrow-gap point mass over white noise alone, leaves the other
            families within seed noise and keeps UVMS where a fixed half loses it
            (``docs/suite.md``). ``None`` (default): ``"adaptive"``
            when ℓ > 0 and ``chains=1``, else 1.0.
        chains: C > 1 runs C independent reverse processes on N / C samples each (restarts
            within the budget: each chain its own weights and barrier schedule); the plan
            returned is the chain whose feasible samples of the last step reach the lowest
            cost (the largest margin if none is feasible). N must be a multiple of C.
        noise: the sampling noise's generator (:mod:`ebmbd.noise`); ``None`` (default):
            ``"hash"`` with a temperature rule, ``"threefry"`` with a numeric temperature.
    """

    temperature: float | str = "spread"
    fallback_window: float | None = None
    output_rule: Literal["iterate", "lowest-cost"] | None = None
    barrier: Barrier = AdaptiveBarrier()
    target_ess: float = 0.05
    spread_quantile: float = 0.5
    spread_lambda: float = 0.1
    restore: bool = False
    safeguard: bool = False
    noise_correlation: float | None = None
    correlated_fraction: float | Literal["adaptive"] | None = None
    chains: int = 1
    noise: Generator | None = None

    name: ClassVar[str] = "eb-mbd"
    auto_temperature: ClassVar[bool] = True

    def __post_init__(self):
        auto = isinstance(self.temperature, str)
        if self.fallback_window is None:  # resolved here, so the dataclass holds the value in force
            object.__setattr__(self, "fallback_window", 1.0 if auto else 0.1)
        if self.output_rule is None:
            rule = "lowest-cost" if auto and self.temperature != "spread" else "iterate"
            object.__setattr__(self, "output_rule", rule)
        if self.noise is None:
            object.__setattr__(self, "noise", "hash" if auto else "threefry")
        one_chain = isinstance(self.chains, int) and self.chains == 1
        if self.noise_correlation is None:
            object.__setattr__(self, "noise_correlation", DEFAULT_CORRELATION if auto and one_chain else 0.0)
        if self.correlated_fraction is None:
            smooth = isinstance(self.noise_correlation, int | float) and self.noise_correlation > 0
            object.__setattr__(self, "correlated_fraction", "adaptive" if smooth and one_chain else 1.0)
        super().__post_init__()
        if not 0 < self.spread_quantile <= 1:
            raise ValueError(f"spread_quantile must be in (0, 1], got {self.spread_quantile}; a quantile")
        positive_float("spread_lambda", self.spread_lambda)
        if not 0 < self.target_ess <= 1:
            raise ValueError(f"target_ess must be in (0, 1], got {self.target_ess}; a fraction")
        for nm in ("restore", "safeguard"):
            if not isinstance(getattr(self, nm), bool):
                raise TypeError(f"{nm} must be True or False, got {getattr(self, nm)!r}")
        adaptive = self.correlated_fraction == "adaptive"
        if not adaptive and not (
            isinstance(self.correlated_fraction, int | float)
            and not isinstance(self.correlated_fraction, bool)
            and 0 <= self.correlated_fraction <= 1
        ):
            raise ValueError(
                f"correlated_fraction must be in [0, 1] or 'adaptive', got {self.correlated_fraction!r}; "
                "a fraction"
            )
        if not (isinstance(self.noise_correlation, int | float) and self.noise_correlation >= 0):
            raise ValueError(f"noise_correlation must be a number >= 0, got {self.noise_correlation!r}")
        if not isinstance(self.barrier, Barrier):
            raise TypeError(
                f"barrier must be an ebmbd Barrier such as ebmbd.EmergingBarrier(...), "
                f"got {type(self.barrier).__name__}"
            )
        positive_int("chains", self.chains)
        if adaptive and not self.noise_correlation > 0:
            raise ValueError(
                "correlated_fraction='adaptive' mixes white and smooth noise, so it needs "
                f"noise_correlation > 0 (got {self.noise_correlation}); e.g. noise_correlation=10.0"
            )
        if adaptive and self.chains > 1:
            raise ValueError(
                f"correlated_fraction='adaptive' runs one reverse process; got chains={self.chains}. "
                "Use chains=1, or a number for correlated_fraction"
            )
        if self.num_samples % self.chains:
            fit = self.chains * max(1, self.num_samples // self.chains)
            raise ValueError(
                f"num_samples ({self.num_samples}) must be a multiple of chains ({self.chains}): each chain "
                f"gets num_samples / chains samples; e.g. num_samples={fit}"
            )

    # -- independent chains: C reverse processes on N / C samples each -------------
    def _per_chain(self) -> int:
        return self.num_samples // self.chains

    def _chain_params(self, state: MBDState, k: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(offset, hardness) of every chain, (C,) each."""
        params = jax.vmap(lambda b: self.barrier.params(b, k, self.num_steps))(state.barrier)
        return tuple(jnp.asarray(v, jnp.float32) for v in params)

    def init(self, shape: tuple[int, ...], key: jax.Array) -> MBDState:
        if self.chains == 1:
            state = super().init(shape, key)
            if self.correlated_fraction == "adaptive":
                state = state._replace(fraction=jnp.float32(self.mixture_constants()[0]))
            return state
        c = self.chains
        bstate = jax.tree.map(
            lambda v: jnp.broadcast_to(v, (c, *jnp.shape(v))), self.barrier.init_state(self.num_steps)
        )
        x = standard_normal(key, (c, *shape), self.noise)
        return MBDState(x, bstate, jnp.int32(0))

    def sample(self, state: MBDState, k: jax.Array, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        if self.chains == 1:
            return super().sample(state, k, key, shape)
        ab = step_alpha_bar(self.schedule, k)
        noise = self.draw_noise(key, (self.num_samples, *shape))
        x = jnp.broadcast_to(state.x, (self.chains, *shape))  # a warm start sets one plan for all chains
        return jnp.repeat(x, self._per_chain(), axis=0) / jnp.sqrt(ab) + self.sampling_std(k) * noise

    def relaxation(self, state: MBDState, k: jax.Array) -> tuple[jax.Array, jax.Array]:
        if self.chains == 1:
            return super().relaxation(state, k)
        offset, hardness = self._chain_params(state, k)
        return offset[state.chain], hardness[state.chain]

    def augmented_cost(self, state: MBDState, k: jax.Array, evaluation: Evaluation) -> jax.Array:
        if self.chains == 1:
            return super().augmented_cost(state, k, evaluation)
        offset, hardness = (jnp.repeat(v, self._per_chain()) for v in self._chain_params(state, k))
        if self.barrier.aggregation == "sum":
            offset = offset[:, None]
        b = barrier_cost(evaluation.constraints, offset, hardness, self.barrier.aggregation)
        return evaluation.cost + b

    def step(
        self, state: MBDState, k: jax.Array, samples: jax.Array, evaluation: Evaluation, problem: Any
    ) -> tuple[MBDState, jax.Array]:
        """With C > 1 chains: each chain's N / C samples update that chain alone (its own
        weights, temperature and barrier schedule); the chain returned is the one whose
        feasible samples reach the lowest cost (or, if none is feasible, the largest margin)."""
        if self.chains == 1:
            return super().step(state, k, samples, evaluation, problem)
        c, m = self.chains, self._per_chain()
        j_hat = self.augmented_cost(state, k, evaluation)
        alive = jnp.isfinite(j_hat)

        def split(a):
            return a.reshape(c, m, *a.shape[1:])

        xs, costs, cons, jh, al = (
            split(a) for a in (samples, evaluation.cost, evaluation.constraints, j_hat, alive)
        )
        weights = jax.vmap(lambda co, g, j: self.weights(state, k, Evaluation(co, g), j))(costs, cons, jh)
        mean = jnp.einsum("cm,cm...->c...", weights, xs)
        if self.safeguard:
            mean = jax.vmap(lambda mu, x, w, a: self.safeguard_mean(state, k, mu, x, w, a, problem))(
                mean, xs, weights, al
            )
        bstate = jax.vmap(lambda b, g, a: self.barrier.update(b, k, self.num_steps, g, jnp.mean(a)))(
            state.barrier, cons, al
        )
        feasible = split(feasible_mask(evaluation))
        best = jnp.min(jnp.where(feasible, costs, jnp.inf), axis=1)
        margin = jnp.max(
            jnp.where(jnp.isnan(aggregate_margin(cons)), -jnp.inf, aggregate_margin(cons)), axis=1
        )
        chain = jnp.where(jnp.any(jnp.isfinite(best)), jnp.argmin(best), jnp.argmax(margin)).astype(jnp.int32)
        ab = step_alpha_bar(self.schedule, k)
        return MBDState(jnp.sqrt(ab) * mean, bstate, chain), alive

    def iterate(self, state: MBDState) -> jax.Array:
        return state.x if self.chains == 1 else state.x[state.chain]

    @property
    def barrier_schedule(self) -> Barrier:
        return self.barrier

    def draw_noise(self, key: jax.Array, shape: tuple[int, ...], fraction: Any = ()) -> jax.Array:
        z = super().draw_noise(key, shape)
        smooth = correlated(z, float(self.noise_correlation))
        f = self._fraction(fraction)
        if smooth is z or (isinstance(f, float) and f >= 1.0):
            return smooth
        pick = smooth_rows(shape[0], f)
        return jnp.where(pick.reshape(-1, *([1] * (z.ndim - 1))), smooth, z)

    def _fraction(self, fraction: Any):
        """The share of smooth samples in force: the state's with ``"adaptive"``, else the field."""
        if self.correlated_fraction != "adaptive":
            return float(self.correlated_fraction)
        return self.mixture_constants()[0] if isinstance(fraction, tuple) else fraction

    def mixture_constants(self) -> tuple[float, float, float]:
        """(f₀, r, f_min) of ``correlated_fraction="adaptive"``: ``MIX_START, MIX_RATE, MIX_MIN``."""
        return MIX_START, MIX_RATE, MIX_MIN

    def next_fraction(self, state: MBDState, weights: jax.Array, alive: jax.Array) -> Any:
        if self.correlated_fraction != "adaptive":
            return state.fraction
        _, rate, low = self.mixture_constants()
        share = jnp.sum(jnp.where(smooth_rows(weights.shape[0], state.fraction), weights, 0.0))
        share = jnp.where(jnp.any(alive), share, state.fraction)  # no alive sample: no evidence
        f = (1.0 - rate) * state.fraction + rate * share
        return jnp.clip(f, low, 1.0 - low).astype(jnp.float32)

    def dead_threshold(self, state: MBDState, k: jax.Array) -> jax.Array | None:
        """-c_s when the barrier's schedule does not read the samples (``Barrier.update`` not
        overridden, as for ``EmergingBarrier``) and ``restore`` is off: a sample with g <= -c_s
        at some state has b = +inf, weight 0, and nothing else reads it. None otherwise (the
        ``AdaptiveBarrier`` measures quantiles of every sample's margin; with ``chains`` > 1
        each chain has its own offset)."""
        if self.restore or self.chains > 1 or type(self.barrier).update is not Barrier.update:
            return None
        offset, _ = self.relaxation(state, k)
        return -offset

    def weights(self, state: MBDState, k: jax.Array, evaluation: Evaluation, j_hat: jax.Array) -> jax.Array:
        alive = jnp.isfinite(j_hat)
        if self.temperature == "auto":
            w = boltzmann_weights(rescaled_cost(evaluation.cost, j_hat, alive), AUTO_LAMBDA)
        elif self.temperature == "spread":
            # J~ + b in units of its own spread over the alive samples
            q, lam = self.spread_quantile, self.spread_lambda
            j_auto = rescaled_cost(evaluation.cost, j_hat, alive)
            w = spread_weights(j_auto, jnp.zeros_like(j_auto), alive, q, lam)
        elif self.temperature == "cost-spread":
            # (J - J_min) / (λ_q (Q_q(J) - J_min)): invariant to the cost's scale and shift
            b = j_hat - evaluation.cost
            q, lam = self.spread_quantile, self.spread_lambda
            w = spread_weights(evaluation.cost, -b / AUTO_LAMBDA, alive, q, lam)
        elif self.temperature == "ess":
            # exp(-J/λ - b) with μ dimensionless and λ set for a target effective sample size
            b = j_hat - evaluation.cost
            w = ess_weights(evaluation.cost, -b, alive, self.target_ess)
        else:
            w = super().weights(state, k, evaluation, j_hat)
        if not self.restore:
            return w
        g = aggregate_margin(evaluation.constraints)
        finite = jnp.isfinite(g) & jnp.isfinite(evaluation.cost)
        towards_feasible = ess_weights(-g, jnp.zeros_like(g), finite, self.target_ess)
        return jnp.where(jnp.any(alive), w, towards_feasible)

    def safeguard_mean(
        self,
        state: MBDState,
        k: jax.Array,
        mean: jax.Array,
        samples: jax.Array,
        weights: jax.Array,
        alive: jax.Array,
        problem: Any,
    ) -> jax.Array:
        if not self.safeguard:
            return mean
        offset, _ = self.relaxation(state, k)
        ev = problem.evaluate(mean[None].astype(samples.dtype))
        g = aggregate_margin(ev.constraints)[0]
        ok = (g + offset > 0) & jnp.isfinite(ev.cost[0])
        best = samples[jnp.argmax(jnp.where(alive, weights, -1.0))]
        return jnp.where(ok | ~jnp.any(alive), mean, best.astype(mean.dtype))


__all__ = ["MBD", "EBMBD", "MBDState", "masked_softmax", "aggregate_margin", "ess_weights", "correlated"]
