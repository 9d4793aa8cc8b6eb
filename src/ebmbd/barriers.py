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

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import jax.numpy as jnp
import numpy as np

from ebmbd import quantiles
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

    A constraint that never binds adds nothing: where g (an entry, for ``"sum"``) is +inf
    the barrier (that entry's term) is 0, not -μ log(∞) = -∞; an empty constraint (K = 0)
    gives b = 0 for every sample, so EB-MBD on an unconstrained problem is MBD.
    """
    if aggregation == "min":
        relaxed = aggregate_margin(constraints) + offset
        safe = jnp.where(relaxed > 0, relaxed, 1.0)
        b = jnp.where(relaxed > 0, -hardness * jnp.log(safe), jnp.inf)
        return jnp.where(jnp.isposinf(relaxed), 0.0, b)
    if aggregation == "sum":
        relaxed = constraints + offset
        unbound = jnp.isposinf(relaxed)
        safe = jnp.where((relaxed > 0) & ~unbound, relaxed, 1.0)
        alive = jnp.all(relaxed > 0, axis=-1)
        return jnp.where(alive, -hardness * jnp.sum(jnp.log(safe), axis=-1), jnp.inf)
    raise ValueError(f"unknown aggregation {aggregation!r}; use 'min' or 'sum'")


class Barrier:
    """Base class for barrier schedules. Subclasses are frozen dataclasses that define ``params``."""

    aggregation: Aggregation = "min"

    def __new__(cls, *args, **kwargs):
        if cls.params is Barrier.params:
            raise TypeError(
                f"{cls.__name__} defines no schedule: ebmbd.Barrier is the abstract base; use "
                "ebmbd.EmergingBarrier(...) or ebmbd.AdaptiveBarrier(...), or subclass it and define "
                "params(state, k, num_steps) -> (offset, hardness)"
            )
        return super().__new__(cls)

    def init_state(self, num_steps: int) -> Any:
        return ()

    def params(self, state: Any, k, num_steps: int) -> tuple[jnp.ndarray, jnp.ndarray]:
        """(offset c_s, hardness μ_s) for reverse step ``k``."""
        raise NotImplementedError(f"{type(self).__name__} must define params(state, k, num_steps)")

    def update(self, state: Any, k, num_steps: int, constraints, alive_fraction) -> Any:
        return state


def _check_real(owner, name: str, value, none_ok: bool = False) -> None:
    """``value`` is a real number (not a bool, string or array) that stays finite in float32."""
    if value is None and none_ok:
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(
            f"{owner}: {name} must be a real number, got {type(value).__name__} {value!r}; "
            f"pass e.g. {name}=float(...)"
        )
    v = float(value)  # NaN is left to each field's range check, which names the range
    if math.isinf(v) or abs(v) > float(np.finfo(np.float32).max):
        raise ValueError(f"{owner}: {name} must be finite (at most 3.4e38, float32's limit), got {value!r}")


def _check_numbers(obj) -> None:
    """Every numeric field of a barrier dataclass is a finite real number (or None where allowed)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.name == "aggregation":
            continue
        if isinstance(f.default, bool):
            continue
        if isinstance(f.default, int | float) or "float" in str(f.type):
            _check_real(type(obj).__name__, f.name, value, none_ok=f.default is None)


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
        _check_numbers(self)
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
# Adaptive emerging barrier: c_s and μ_s driven by measured liveliness.
# ---------------------------------------------------------------------------

#: Offset used on the very first step, before anything has been measured: large
#: enough that every finite sample is alive (the step is a plain MBD step).
CALIBRATION_OFFSET = 1.0e6


class AdaptiveState(NamedTuple):
    """Carried through the solver's scan. All scalars (float32).

    Attributes:
        offset: c for the next step.
        hardness: μ for the next step.
        c_max: the calibrated initial offset (set after the calibration step); negative
            while ``calibrate="binding"`` waits for the constraint to bind.
        start: p_cal, the progress of the calibration step (0 unless ``calibrate="binding"``).
        floored: 1.0 where c_max came from ``spread_floor`` (every first sample clear), else 0.0.
        law_scale: ĉ of the offset law floor (``law_floor``), set after the calibration step; 0 when off.
    """

    offset: jnp.ndarray
    hardness: jnp.ndarray
    c_max: jnp.ndarray
    start: jnp.ndarray = np.float32(0.0)
    floored: jnp.ndarray = np.float32(0.0)
    law_scale: jnp.ndarray = np.float32(0.0)


def _finite_quantile(g: jnp.ndarray, q: float) -> jnp.ndarray:
    """q-quantile of ``g`` (N,), with NaN treated as -inf (a dead sample)."""
    g = jnp.where(jnp.isnan(g), -jnp.inf, g)
    return quantiles.quantile(g, q, method="lower")


def margin_spread(g: jnp.ndarray) -> jnp.ndarray:
    """σ_g: standard deviation of the finite entries of ``g`` (N,); 0 when none is finite."""
    finite = jnp.isfinite(g)
    n = jnp.maximum(jnp.sum(finite), 1)
    gf = jnp.where(finite, g, 0.0)
    mean = jnp.sum(gf) / n
    return jnp.sqrt(jnp.sum(jnp.where(finite, (gf - mean) ** 2, 0.0)) / n)


def alive_offset(g: jnp.ndarray, fraction: float) -> jnp.ndarray:
    """max(0, -Q_{1-ρ}(g)), ρ = ``fraction``: the smallest offset c >= 0 at which a fraction ρ of
    the samples (margins ``g`` (N,), NaN counted dead) has g + c >= 0. +inf where too few are finite.

    The barrier is finite only where g + c > 0, so the sample at the quantile itself (and every
    sample tied with it, as readings saturated at a sensor's cutoff are) is dead. Moving c one
    float up to keep such ties alive was measured and is worse: on the finger task of
    ``docs/mujoco.md`` the deep crossings of the post then pull the iterate onto the blocked
    direct route (2 of 20 test seeds reached, against 18 of 20)."""
    return jnp.maximum(0.0, -_finite_quantile(g, 1.0 - fraction))


def calibrated_c_max(
    g: jnp.ndarray, sigma_g: jnp.ndarray, initial_alive: float, spread_floor: float
) -> jnp.ndarray:
    """Step 1: c_max = -Q_{1-ρ₀}(g) from the first step's margins ``g`` (N,), ρ₀ = ``initial_alive``.

    Where that quantile offset is <= 0 (at least ρ₀ of the samples already feasible) c_max is
    β σ_g, β = ``spread_floor``; where it is not finite (too many NaN samples) c_max is 0.
    """
    c_q = -_finite_quantile(g, 1.0 - initial_alive)
    return jnp.where(jnp.isfinite(c_q), jnp.where(c_q > 0, c_q, spread_floor * sigma_g), 0.0)


def next_offset(c_now, c_req, c_floor, envelope, rate, back_off: bool = True) -> jnp.ndarray:
    """Step 2: c_{k+1} = max(c_floor, min(e_{k+1}, max(c_req, c_k - Δ_max))), all scalars.

    ``c_now`` c_k, ``c_req`` the offset that keeps ρ alive, ``c_floor`` the one that keeps ρ_min
    alive (ignored unless ``back_off``, and where not finite), ``envelope`` e_{k+1}, ``rate``
    Δ_max. A non-finite result (every sample NaN) gives 0.
    """
    c_next = jnp.minimum(envelope, jnp.maximum(c_req, c_now - rate))
    c_floor = jnp.where(jnp.isfinite(c_floor), c_floor, 0.0)  # every sample NaN: no back-off
    c_next = jnp.where(back_off, jnp.maximum(c_next, c_floor), c_next)
    return jnp.where(jnp.isfinite(c_next), c_next, 0.0)


def lagging(c_req, c_next, alive_fraction, target_alive: float) -> jnp.ndarray:
    """The samples lag: fewer than ρ = ``target_alive`` would survive the next offset
    (``c_req`` > ``c_next``), or the measured alive fraction a_k is below ρ/2."""
    return (c_req > c_next) | (alive_fraction < 0.5 * target_alive)


def next_hardness(
    hardness, lag, closed, mu: float, mu_range: float, gain: float, decay_closed: float, hold=False
) -> jnp.ndarray:
    """Step 3: log μ_{k+1} = log μ_k + ``gain`` when ``lag``, else - ``gain`` (- ``decay_closed``
    when ``closed``: c = 0 from the next step on), + 0 where ``hold`` (the calibration step),
    clipped to μ ∈ [μ₀, μ₀ · ``mu_range``], μ₀ = ``mu``. All scalars."""
    step = jnp.where(hold, 0.0, jnp.where(lag, gain, -jnp.where(closed, decay_closed, gain)))
    log_mu = jnp.log(hardness) + step
    return jnp.exp(jnp.clip(log_mu, jnp.log(mu), jnp.log(mu * mu_range)))


@dataclass(frozen=True)
class AdaptiveBarrier(Barrier):
    """An emerging barrier whose schedule (c_s, μ_s) is driven by measured liveliness.

    Same barrier b(x, s) = -μ_s log(g(x) + c_s) as :class:`EmergingBarrier`, in the
    same solver; only the schedule differs. Offsets need no problem constant: they
    are measured in units of the problem's own constraint values g. Reverse step
    k = 0..S-1, progress p = k / (S - 1), g_i the margins of step k's N samples,
    Q_q the q-quantile over them, a_k the measured alive fraction.

    1. **Calibration (k = 0).** Nothing is measured yet, so c = ``CALIBRATION_OFFSET``
       (every finite sample alive: a plain MBD step). Then c_max = -Q_{1-ρ₀}(g), the
       smallest offset at which a fraction ρ₀ = ``initial_alive`` of the samples is
       alive. This replaces the tuned c_max. Where at least ρ₀ of the first samples
       are already feasible (most seeds of the UVMS task, whose first samples clear the box) the
       quantile gives c_max = 0, which is no emergence at all: a barrier hard from the
       first step. Then, and only then, c_max = β σ_g, β = ``spread_floor`` standard
       deviations σ_g of the first margins (off by default, β = 0): the scale on which
       the samples' margins differ, so that samples that graze the constraint stay
       alive long enough to inform the weights (its measured effect is in the
       documentation's adaptive-barrier page).
       With ``calibrate="binding"`` the calibration waits instead: while at least ρ₀ of a
       step's samples are feasible the step stays a plain MBD step (c = ``CALIBRATION_OFFSET``,
       μ held), and the first step k_cal whose quantile offset is positive sets c_max
       as above; the emergence then runs from p_cal = p_{k_cal} rather than from 0 (the
       envelope below with p_k - p_cal for p_k and p_close - p_cal for p_close). On a task
       whose first samples already bind (k_cal = 0) both modes are the same schedule.
       This follows the paper's intent (c_max large enough that every sample starts
       alive) on tasks whose constraint binds only once the iterate has moved, such as
       reaching into a box from outside it.
    2. **Offset.** c_req = max(0, -Q_{1-ρ}(g)) is the offset that keeps a fraction
       ρ = ``target_alive`` alive, c_floor the same for ρ_min = ``min_alive``. Then

           c_{k+1} = max(c_floor, min(e_{k+1}, max(c_req, c_k - Δ_max))),

       with Δ_max = min(``max_rate`` · σ_g, c_max / (p_close S)) (σ_g the std of g over
       the samples; the second term, with ``linear_close``, keeps c from closing faster
       than a linear schedule would; off by default) and the closing envelope
       e_k = c_max · max(0, 1 - p_k / p_close)^2 (p_close = ``close_at``). So c tightens
       down to c_req while more than ρ are alive (at most Δ_max per step, so with
       every sample alive c follows the envelope), is pushed on by the envelope when the samples lag,
       and backs off (rises) when fewer than ρ_min would survive. For p >= p_close
       ``params`` returns c_s = 0 exactly: the last steps run on the true constraint.
    3. **Hardness.** log μ_{k+1} = log μ_k + ``mu_gain`` when the samples lag
       (c_req > c_{k+1}, i.e. fewer than ρ would survive the next offset, or
       a_k < ρ/2), otherwise log μ_k - ``mu_gain`` (- ``mu_decay_closed`` once c = 0:
       then alive means truly feasible, so a healthy a_k lets the boundary layer
       shrink quickly toward the cheaper boundary); μ ∈ [μ₀, μ₀ · ``mu_range``], μ₀ = ``mu``.

    4. **Offset law floor** (``law_floor`` = β_law > 0; off by default). After the calibration
       ĉ = max(c_max, β_law σ_g) (σ_g of the first margins), and while at least a fraction
       ``law_gate`` of step k's samples is feasible, c_{k+1} = max(c_{k+1}, ĉ (1 - p_{k+1}^κ)),
       κ = ``law_kappa``: the paper's front-loaded law (§IV, c_s = c_max (1 - p^κ)) in the samples'
       own units, as a lower bound on the offset of steps 2-3. It keeps the offset loose for
       most of the process where the samples would let it close at once (on the UVMS task at
       least ρ₀ of the first samples clear the box, so c_max = 0), which lets the samples reach
       through an obstacle towards the target and be squeezed out as the law closes; the gate
       releases it at steps where fewer than ``law_gate`` of the samples are feasible (such as
       an iterate cut through a thin wall, which the law alone would hold there until it
       closes). μ (step 3) reads the offset before the floor. ``docs/suite.md`` has its
       measurements.

    Derivation from Theorem 1. In the local regime the iterate sits in the boundary
    layer g(x*) >= μ_{s+1}/L_J - c_{s+1}, and a sample is alive with probability at
    least Φ((μ_{s+1}/L_J - d_s + c_s - c_{s+1}) / σ_s), d_s the drift term. Keeping it
    >= ρ bounds the emergence rate: c_{s+1} - c_s <= μ_{s+1}/L_J - d_s - σ_s Φ⁻¹(ρ).
    L_J, d_s and the linearisation are unknown for a black-box problem, but the
    samples measure the probability on the left directly, so c_req is the empirical
    largest emergence step that keeps P(alive) >= ρ, and Δ_max caps a single step at
    the σ_s‖∇g‖ ≈ σ_g scale of the Φ argument. Where the bound cannot be met (the
    samples lag the envelope) the theorem's other lever is μ: raising μ_{s+1} raises
    the boundary layer μ/L_J, which step 3 does instead of a hand-chosen larger μ.
    The envelope follows the same bound: with the DDPM schedule σ_s shrinks about
    linearly in the steps left, so an emergence rate proportional to σ_s gives an
    offset quadratic in (1 - p/p_close), front-loaded like the paper's κ < 1 laws.

    Deviations and limits: c_{k+1} uses the samples of step k (one-step lag); the
    state is updated from the min-aggregated margin whatever ``aggregation`` is
    (both aggregations have the same alive set). μ is in the units of J, like the
    paper's μ (μ₀ = 1 assumes costs of the paper's scale, J >> 1). The output is
    feasible only if some sample has g >= 0 in the solver's fallback window;
    ``close_at`` <= 1 - fallback_window keeps that window on the true constraint.
    Like every log barrier it needs a strictly feasible interior: where no trajectory
    has g > 0 (the 2D task at r = 1.0, whose start x_0 touches two circles, so
    g <= g(x_0) = 0 for every sample), b = +inf for every sample once c = 0.

    Attributes:
        target_alive: ρ, the alive fraction the offset tracks.
        initial_alive: ρ₀, the alive fraction that sets c_max after step 0.
        close_at: p_close, progress from which c = 0.
        max_rate: largest tightening per step, in units of σ_g.
        spread_floor: β, c_max = β σ_g of the first step's margins where the quantile gives 0 (0: off).
        linear_close: also cap the tightening per step at c_max / (close_at S); ``"floor"``: only
            where c_max came from ``spread_floor`` (the first samples were clear, so their alive
            fraction says nothing about how fast the offset may close).
        mu: μ₀, the initial (and smallest) hardness.
        mu_gain: step of the log-μ controller per reverse step.
        mu_range: μ stays within [μ₀, μ₀ · mu_range].
        envelope_power: exponent of the closing envelope (2: see the derivation).
        min_alive: ρ_min of the back-off; 0 disables it.
        mu_decay_closed: log-μ decrease per step in the closed phase (c = 0) when healthy.
        aggregation: ``"min"`` (paper) or ``"sum"`` (per-entry log barriers).
        calibrate: ``"first"`` (c_max from step 0's samples) or ``"binding"`` (from the first
            step where fewer than ρ₀ of the samples are feasible; see step 1).
        law_floor: β_law of the offset law floor (step 4); 0 turns it off.
        law_kappa: κ of the law floor.
        law_gate: the feasible fraction of a step's samples below which the law floor is released.
    """

    target_alive: float = 0.5
    initial_alive: float = 0.9
    close_at: float = 0.85
    max_rate: float = 1.0
    spread_floor: float = 0.0
    linear_close: bool | Literal["floor"] = False
    mu: float = 1.0
    mu_gain: float = 0.05
    mu_range: float = 100.0
    envelope_power: float = 2.0
    min_alive: float = 0.1
    mu_decay_closed: float = 0.3
    aggregation: Aggregation = "min"
    calibrate: Literal["first", "binding"] = "first"
    law_floor: float = 0.0
    law_kappa: float = 0.3
    law_gate: float = 0.2

    def __post_init__(self):
        _check_numbers(self)
        if self.calibrate not in ("first", "binding"):
            raise ValueError(
                f"calibrate must be 'first' or 'binding', got {self.calibrate!r}; 'binding' waits for the "
                "first step where the constraint binds"
            )
        if self.calibrate == "binding" and self.spread_floor > 0:
            raise ValueError(
                "spread_floor applies only to calibrate='first' (it replaces a c_max of 0 there); "
                "set spread_floor=0 with calibrate='binding'"
            )
        for nm in ("target_alive", "initial_alive"):
            v = getattr(self, nm)
            if not 0 < v < 1:
                raise ValueError(f"{nm} must be in (0, 1), got {v}; it is a fraction of alive samples")
        if not 0 < self.close_at <= 1:
            raise ValueError(f"close_at must be in (0, 1], got {self.close_at}; the progress where c = 0")
        if not self.max_rate > 0:
            raise ValueError(f"max_rate must be > 0, got {self.max_rate}")
        if not self.spread_floor >= 0:
            raise ValueError(f"spread_floor must be >= 0, got {self.spread_floor}; 0 turns the floor off")
        if not (isinstance(self.linear_close, bool) or self.linear_close == "floor"):
            raise TypeError(f"linear_close must be True, False or 'floor', got {self.linear_close!r}")
        if not self.mu > 0:
            raise ValueError(f"mu must be > 0, got {self.mu}; it is the initial barrier hardness")
        if not self.mu_gain >= 0:
            raise ValueError(f"mu_gain must be >= 0, got {self.mu_gain}; 0 keeps mu fixed")
        if not self.mu_range >= 1:
            raise ValueError(f"mu_range must be >= 1, got {self.mu_range}")
        if not self.envelope_power > 0:
            raise ValueError(f"envelope_power must be > 0, got {self.envelope_power}")
        if not self.mu_decay_closed >= 0:
            raise ValueError(f"mu_decay_closed must be >= 0, got {self.mu_decay_closed}")
        if not 0 <= self.min_alive < 1:
            raise ValueError(f"min_alive must be in [0, 1), got {self.min_alive}; 0 disables the back-off")
        if not self.law_floor >= 0:
            raise ValueError(f"law_floor must be >= 0, got {self.law_floor}; 0 turns the law floor off")
        if not self.law_kappa > 0:
            raise ValueError(f"law_kappa must be > 0, got {self.law_kappa}; it is the law's exponent κ")
        if not 0 <= self.law_gate <= 1:
            raise ValueError(f"law_gate must be in [0, 1], got {self.law_gate}; it is a feasible fraction")
        if self.law_floor > 0 and self.calibrate == "binding":
            raise ValueError(
                "law_floor applies only to calibrate='first' (its scale is set by the first samples); "
                "set law_floor=0 with calibrate='binding'"
            )
        _check_aggregation(self.aggregation)

    def init_state(self, num_steps: int) -> AdaptiveState:
        f = jnp.float32
        return AdaptiveState(f(CALIBRATION_OFFSET), f(self.mu), f(0.0), f(0.0), f(0.0), f(0.0))

    def params(self, state: AdaptiveState, k, num_steps: int):
        closed = progress(k, num_steps) >= self.close_at
        return jnp.where(closed, 0.0, state.offset).astype(jnp.float32), state.hardness

    def envelope(self, c_max, k, num_steps: int, start=0.0) -> jnp.ndarray:
        """e_k = c_max · max(0, 1 - (p_k - p_cal) / (p_close - p_cal))^power, p_cal = ``start``:
        the largest offset the envelope allows at step k."""
        span = jnp.maximum(self.close_at - start, 1e-6)
        frac = 1.0 - (progress(k, num_steps) - start) / span
        return c_max * jnp.clip(frac, 0.0, 1.0) ** self.envelope_power

    def max_step(self, sigma_g, c_max, num_steps: int, floored=False) -> jnp.ndarray:
        """Δ_max = ``max_rate`` · σ_g, capped at c_max / (p_close S) with ``linear_close``
        (with ``"floor"``, only where ``floored``: c_max came from the spread floor)."""
        rate = self.max_rate * sigma_g
        if self.linear_close is True:
            rate = jnp.minimum(rate, c_max / (self.close_at * num_steps))
        elif self.linear_close == "floor":
            rate = jnp.where(floored, jnp.minimum(rate, c_max / (self.close_at * num_steps)), rate)
        return rate

    def update(self, state: AdaptiveState, k, num_steps: int, constraints, alive_fraction) -> AdaptiveState:
        """Next (c, μ, c_max) from step ``k``'s ``constraints`` (N, K): the class docstring's steps 1-3."""
        g = aggregate_margin(constraints)
        g = jnp.where(jnp.isnan(g), -jnp.inf, g)
        sigma_g = margin_spread(g)
        calibrated = calibrated_c_max(g, sigma_g, self.initial_alive, self.spread_floor)
        c_q = -_finite_quantile(g, 1.0 - self.initial_alive)  # the quantile offset of step 1
        if self.calibrate == "first":
            first = jnp.asarray(k) == 0
            waiting = jnp.asarray(False)
            start = state.start
        else:  # "binding": calibrate at the first step whose quantile offset is > 0 (or not finite)
            pending = (jnp.asarray(k) == 0) | (state.c_max < 0)
            binds = ~(c_q <= 0)
            first = pending & binds
            waiting = pending & ~binds
            start = jnp.where(first, progress(k, num_steps), state.start)
        c_max = jnp.where(first, calibrated, state.c_max)
        clear = ~(c_q > 0) & (self.spread_floor > 0)
        floored = jnp.where(first, clear, state.floored > 0)
        c_now = jnp.where(first, c_max, state.offset)
        c_req = alive_offset(g, self.target_alive)
        c_next = next_offset(
            c_now,
            c_req,
            alive_offset(g, self.min_alive),
            self.envelope(c_max, k + 1, num_steps, start),
            self.max_step(sigma_g, c_max, num_steps, floored),
            back_off=self.min_alive > 0,
        )
        a = jnp.where(first, self.target_alive, alive_fraction)
        lag = lagging(c_req, c_next, a, self.target_alive)
        closed = progress(k + 1, num_steps) >= self.close_at
        mu_next = next_hardness(
            state.hardness,
            lag,
            closed,
            self.mu,
            self.mu_range,
            self.mu_gain,
            self.mu_decay_closed,
            hold=first | waiting,
        )
        law_scale = state.law_scale
        if self.law_floor > 0:  # step 4, after μ: the controller reads the offset of steps 2-3
            law_scale = jnp.where(first, jnp.maximum(c_max, self.law_floor * sigma_g), state.law_scale)
            law = law_scale * jnp.maximum(1.0 - progress(k + 1, num_steps) ** self.law_kappa, 0.0)
            gate_open = jnp.mean(g >= 0) >= self.law_gate
            c_next = jnp.where(gate_open, jnp.maximum(c_next, law), c_next)
        c_next = jnp.where(waiting, CALIBRATION_OFFSET, c_next)
        c_max = jnp.where(waiting, -1.0, c_max)
        f = jnp.float32
        return AdaptiveState(f(c_next), f(mu_next), f(c_max), f(start), f(floored), f(law_scale))
