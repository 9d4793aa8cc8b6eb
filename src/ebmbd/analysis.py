"""Barrier analysis (paper §IV-D): sample liveliness and the bounds of Lemma 1 and Theorem 1.

Notation (paper → code). Reverse step s = S..1 is ``k = S - s`` (0 = first, noisiest
step; see :mod:`ebmbd.diffusion`). At step ``k`` the sampler draws

    X_s ~ N(x_s / √ᾱ_{s-1}, σ_s² I),   σ_s² = 1/ᾱ_{s-1} - 1    ("posterior", the default),

with ᾱ_{s-1} = ``alpha_bars[S-1-k]`` — exactly what :meth:`ebmbd.MBD.sample` does. The
paper's Algorithm 1 writes σ_s² = 1/√ᾱ_{s-1} - 1, which this library treats as a typo
(selectable with ``sampling_variance="algorithm"``); every function here takes σ_s from
the same rule as the sampler it is compared with. A sample is *alive* at step ``k`` when
g(X) + c_s > 0 (b finite), c_s = offset at step ``k``.

**Lemma 1, derived for this sampler.** Under Assumption 1, g(x) = wᵀx + b with ‖w‖ = 1,
g(X_s) is Gaussian with mean g(x_s/√ᾱ) and standard deviation σ_s, so exactly

    P(alive) = Φ((g(x_s/√ᾱ_{s-1}) + c_s) / σ_s)                      (:func:`alive_probability_linear`)

and g(x_s/√ᾱ) = g(x_s) + (1/√ᾱ - 1) wᵀx_s ≥ g(x_s) - (1 - √ᾱ)/√ᾱ · ‖x_s‖ (Cauchy-Schwarz;
the same holds for any 1-Lipschitz g, as the appendix's proof uses). Hence the Lemma,

    P(alive) ≥ Φ((g(x_s) + c_s - (1 - √ᾱ_{s-1})/√ᾱ_{s-1} · ‖x_s‖) / σ_s)   (:func:`lemma1_bound`).

Where it is tight and where loose: the only inequality is wᵀx_s ≥ -‖x_s‖, so the bound
is *exact* when x_s = -t·w, t ≥ 0 (x_s anti-parallel to w, any b), and loose by
Φ-argument (1/√ᾱ - 1)(wᵀx_s + ‖x_s‖)/σ_s otherwise — e.g. for x_s ⟂ w the slack is
(1/√ᾱ - 1)‖x_s‖/σ_s. The Φ form itself needs g linear: for a nonlinear 1-Lipschitz g
(such as the 2-D task's minimum over a rollout) it is a first-order approximation. It
remains a bound for convex g with ‖∇g(m)‖ = 1 at the centre m (e.g. the distance outside
one convex obstacle), since then g(m + ε) ≥ g(m) + ∇g(m)ᵀε; not in general. The
Lipschitz step g(m) ≥ g(x_s) - ‖m - x_s‖ holds for every 1-Lipschitz g.

**Theorem 1.** With ∇J M_J-Lipschitz, every local minimiser x* of Ĵ(·, s) = J + b(·, s)
in ‖x*‖ ≤ R and L_J = ‖∇J(0)‖ + M_J R (:func:`lipschitz_bound`), stationarity
∇J(x*) = μ w / (g(x*) + c) gives g(x*_{s+1}) ≥ μ_{s+1}/L_J - c_{s+1}. (In this library the
barrier is added to J before dividing by λ, see :class:`ebmbd.EmergingBarrier`, so μ enters
without λ.) Assumption 3 puts the sampling point at x*_{s+1}, the minimiser of the
previous step's Ĵ; here "previous" is step ``k - 1``, so the bound is undefined at ``k = 0``:

    P(alive at k) ≥ Φ((μ_{k-1}/L_J - δ_k R + c_k - c_{k-1}) / σ_k).   (:func:`theorem1_bound`)

``assumption="iterate"`` (the paper): the iterate x_s itself is x*, δ_k = 1/√ᾱ_{s-1} - 1.
``assumption="weighted_mean"``: in this library x_s = √ᾱ_s · x̄ where x̄ is the previous
step's weighted sample mean, so if x̄ = x* the sampling centre is √α_s x* and
δ_k = 1 - √α_s (much smaller early in the process). The proof is tight — the bound is
attained — when ‖∇J(x*)‖ = L_J, ‖x*‖ = R and x* = -R w (for the paper's form); e.g.
J = L_J wᵀx, b = R + μ/L_J - c_{s+1} (see the tests).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import ndtr

Assumption3 = Literal["iterate", "weighted_mean"]
SamplingVariance = Literal["posterior", "algorithm"]


class StepSchedule(NamedTuple):
    """Per-reverse-step quantities of a method; every field has shape (S,), indexed by ``k``.

    Attributes:
        alpha_bar: ᾱ_{s-1}, the cumulative product used by the sampler at step ``k``.
        alpha: α_s = ᾱ_s/ᾱ_{s-1}, the shrink from the previous step's weighted mean to this
            step's sampling centre (NaN at ``k = 0``, where there is no previous step).
        sigma: σ_s, the sampling standard deviation (same rule as the sampler).
        offset: c_s (0 for MBD).
        hardness: μ_s (0 for MBD).
    """

    alpha_bar: np.ndarray
    alpha: np.ndarray
    sigma: np.ndarray
    offset: np.ndarray
    hardness: np.ndarray


def sampling_std(alpha_bar, sampling_variance: SamplingVariance = "posterior") -> np.ndarray:
    """σ_s from ᾱ_{s-1}: √(1/ᾱ - 1) ("posterior", the default) or √(1/√ᾱ - 1) ("algorithm")."""
    ab = np.asarray(alpha_bar, dtype=np.float64)
    if np.any(~(ab > 0) | ~(ab <= 1)):
        raise ValueError("alpha_bar must lie in (0, 1]; pass ᾱ_{s-1} from the noise schedule")
    if sampling_variance == "posterior":
        return np.sqrt(1.0 / ab - 1.0)
    if sampling_variance == "algorithm":
        return np.sqrt(1.0 / np.sqrt(ab) - 1.0)
    raise ValueError(f"sampling_variance must be 'posterior' or 'algorithm', got {sampling_variance!r}")


def step_schedule(method) -> StepSchedule:
    """The :class:`StepSchedule` of an ``MBD``/``EBMBD`` method (a fixed barrier schedule).

    For adaptive barriers, whose offsets depend on the run, use the recorded
    ``history.offset`` and ``history.hardness`` instead of ``offset``/``hardness`` here.
    """
    if not hasattr(method, "schedule") or not hasattr(method, "sampling_variance"):
        raise TypeError(
            f"method must be an ebmbd.MBD or ebmbd.EBMBD (it needs a noise schedule), "
            f"got {type(method).__name__}"
        )
    S = method.num_steps
    ab_all = np.asarray(method.schedule.alpha_bars, dtype=np.float64)
    ks = np.arange(S)
    alpha_bar = ab_all[S - 1 - ks]
    alpha = np.full(S, np.nan)
    alpha[1:] = ab_all[S - ks[1:]] / ab_all[S - 1 - ks[1:]]
    sigma = sampling_std(alpha_bar, method.sampling_variance)
    barrier = method.barrier_schedule
    if barrier is None:
        offset = np.zeros(S)
        hardness = np.zeros(S)
    else:
        state = barrier.init_state(S)
        pairs = [barrier.params(state, int(k), S) for k in ks]
        offset = np.array([float(c) for c, _ in pairs])
        hardness = np.array([float(m) for _, m in pairs])
    return StepSchedule(alpha_bar, alpha, sigma, offset, hardness)


def _norms(iterate, batch_dims: int) -> np.ndarray:
    x = np.asarray(iterate, dtype=np.float64)
    if batch_dims < 0 or batch_dims > x.ndim:
        raise ValueError(f"batch_dims must be in [0, {x.ndim}] for an iterate of shape {x.shape}")
    axes = tuple(range(batch_dims, x.ndim))
    return np.sqrt(np.sum(x * x, axis=axes)) if axes else np.abs(x)


def lemma1_bound(
    iterate,
    margin,
    offset,
    alpha_bar,
    *,
    sampling_variance: SamplingVariance = "posterior",
    batch_dims: int = 0,
) -> np.ndarray:
    """Lemma 1: P(X_s alive | x_s) ≥ Φ((g(x_s) + c_s - (1-√ᾱ_{s-1})/√ᾱ_{s-1}·‖x_s‖)/σ_s).

    Args:
        iterate: x_s, the iterate the samples are drawn around, shape
            ``(*batch, *decision_shape)``; ‖x_s‖ is the norm over all non-batch axes.
        margin: g(x_s), shape ``batch`` (broadcastable).
        offset: c_s at this step, broadcastable to ``batch``.
        alpha_bar: ᾱ_{s-1} at this step (:attr:`StepSchedule.alpha_bar`), broadcastable.
        sampling_variance: the sampler's σ_s rule (``method.sampling_variance``).
        batch_dims: number of leading batch axes of ``iterate``.

    Returns:
        The lower bound on the alive probability, shape ``batch``.
    """
    ab = np.asarray(alpha_bar, dtype=np.float64)
    sigma = sampling_std(ab, sampling_variance)
    shift = (1.0 - np.sqrt(ab)) / np.sqrt(ab) * _norms(iterate, batch_dims)
    arg = (np.asarray(margin, dtype=np.float64) + np.asarray(offset, dtype=np.float64) - shift) / sigma
    return ndtr(arg)


def lemma1_for_problem(problem, method, iterate, k: int) -> float:
    """Lemma 1's bound at reverse step ``k`` for one iterate x_s, with g from ``problem``.

    g(x_s) is the problem's aggregated margin (min over constraint entries); the schedule
    (ᾱ_{s-1}, σ_s, c_s) is ``method``'s fixed schedule.
    """
    from ebmbd.barriers import aggregate_margin

    S = method.num_steps
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 0 <= k < S:
        raise ValueError(f"k must be an integer reverse step in [0, {S}), got {k!r}")
    x = jnp.asarray(iterate)
    if tuple(x.shape) != tuple(problem.decision_shape):
        raise ValueError(
            f"iterate has shape {x.shape}, the problem's decision shape is {problem.decision_shape}"
        )
    g = float(aggregate_margin(problem.evaluate(x[None]).constraints)[0])
    sched = step_schedule(method)
    return float(
        lemma1_bound(
            np.asarray(x), g, sched.offset[k], sched.alpha_bar[k], sampling_variance=method.sampling_variance
        )
    )


def alive_probability_linear(
    iterate,
    w,
    b: float,
    offset,
    alpha_bar,
    *,
    sampling_variance: SamplingVariance = "posterior",
) -> np.ndarray:
    """Exact P(wᵀX + b + c_s > 0) for X ~ N(x_s/√ᾱ_{s-1}, σ_s² I): Φ((g(x_s/√ᾱ) + c_s)/(σ_s‖w‖)).

    Args:
        iterate: x_s, shape ``(*batch, d)``.
        w: (d,) constraint normal (any norm; Assumption 1 has ‖w‖ = 1).
        b: scalar offset.
        offset: c_s, broadcastable to ``batch``.
        alpha_bar: ᾱ_{s-1}, broadcastable to ``batch``.
    """
    w = np.asarray(w, dtype=np.float64)
    x = np.asarray(iterate, dtype=np.float64)
    if w.ndim != 1 or x.shape[-1:] != w.shape:
        raise ValueError(
            f"w must be (d,) matching the iterate's last axis; got w {w.shape}, iterate {x.shape}"
        )
    nw = np.linalg.norm(w)
    if not nw > 0:
        raise ValueError("w must be non-zero")
    ab = np.asarray(alpha_bar, dtype=np.float64)
    sigma = sampling_std(ab, sampling_variance)
    centre_margin = x @ w / np.sqrt(ab) + b
    return ndtr((centre_margin + np.asarray(offset, dtype=np.float64)) / (sigma * nw))


def lipschitz_bound(grad_at_zero_norm: float, smoothness: float, radius: float) -> float:
    """Corollary 1: L_J = ‖∇J(0)‖ + M_J R bounds ‖∇J‖ on {‖x‖ ≤ R}."""
    for name, v in (("grad_at_zero_norm", grad_at_zero_norm), ("smoothness", smoothness), ("radius", radius)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    return float(grad_at_zero_norm) + float(smoothness) * float(radius)


def theorem1_bound(
    hardness_prev,
    lipschitz: float,
    radius: float,
    offset,
    offset_prev,
    alpha_bar,
    alpha=None,
    *,
    sampling_variance: SamplingVariance = "posterior",
    assumption: Assumption3 = "iterate",
) -> np.ndarray:
    """Theorem 1: P(alive) ≥ Φ((μ_{s+1}/L_J - δ R + c_s - c_{s+1}) / σ_s).

    Args:
        hardness_prev: μ_{s+1}, the hardness of the previous reverse step (``k - 1``).
        lipschitz: L_J > 0 (:func:`lipschitz_bound`). radius: R ≥ ‖x*‖.
        offset: c_s (step ``k``). offset_prev: c_{s+1} (step ``k - 1``).
        alpha_bar: ᾱ_{s-1} at step ``k``.
        alpha: α_s at step ``k`` (:attr:`StepSchedule.alpha`); needed for
            ``assumption="weighted_mean"`` only.
        assumption: ``"iterate"`` (paper: x_s = x*, δ = 1/√ᾱ_{s-1} - 1) or
            ``"weighted_mean"`` (x̄ = x*, sampling centre √α_s x*, δ = 1 - √α_s).

    All array arguments broadcast; returns the bound with their broadcast shape.
    """
    if not (np.isfinite(lipschitz) and lipschitz > 0):
        raise ValueError(f"lipschitz (L_J) must be a positive finite number, got {lipschitz!r}")
    if not (np.isfinite(radius) and radius >= 0):
        raise ValueError(f"radius (R) must be a finite number >= 0, got {radius!r}")
    ab = np.asarray(alpha_bar, dtype=np.float64)
    sigma = sampling_std(ab, sampling_variance)
    if assumption == "iterate":
        delta = 1.0 / np.sqrt(ab) - 1.0
    elif assumption == "weighted_mean":
        if alpha is None:
            raise ValueError("assumption='weighted_mean' needs alpha (α_s, StepSchedule.alpha)")
        delta = 1.0 - np.sqrt(np.asarray(alpha, dtype=np.float64))
    else:
        raise ValueError(f"assumption must be 'iterate' or 'weighted_mean', got {assumption!r}")
    mu = np.asarray(hardness_prev, dtype=np.float64)
    emergence = np.asarray(offset, np.float64) - np.asarray(offset_prev, np.float64)  # c_s - c_{s+1}
    arg = mu / lipschitz - delta * radius + emergence
    return ndtr(arg / sigma)


def theorem1_schedule(
    method, lipschitz: float, radius: float, *, assumption: Assumption3 = "iterate"
) -> np.ndarray:
    """Theorem 1's bound at every reverse step of ``method``, shape (S,); NaN at ``k = 0``."""
    s = step_schedule(method)
    out = np.full(method.num_steps, np.nan)
    out[1:] = theorem1_bound(
        s.hardness[:-1],
        lipschitz,
        radius,
        s.offset[1:],
        s.offset[:-1],
        s.alpha_bar[1:],
        s.alpha[1:],
        sampling_variance=method.sampling_variance,
        assumption=assumption,
    )
    return out


def initial_iterate(problem, method, seed: int) -> np.ndarray:
    """x_S, the iterate the first step samples around, as ``ebmbd.solve`` draws it for ``seed``.

    ``history.iterates[k]`` holds x after step ``k``, so the iterate step ``k`` samples
    around is ``iterates[k - 1]`` for k ≥ 1 and this for k = 0.
    """
    key = jax.random.PRNGKey(int(seed))
    _, init_key = jax.random.split(key)
    return np.asarray(method.iterate(method.init(tuple(problem.decision_shape), init_key)))


def sampling_iterates(problem, method, result) -> np.ndarray:
    """The iterate each step samples around, (seeds, S, *decision_shape), from a batch result.

    ``result`` must come from ``solve_batch(..., diagnostics=True)``.
    """
    hist = result.history
    if hist.iterates is None:
        raise ValueError("result has no iterates; solve with diagnostics=True")
    its = np.asarray(hist.iterates)
    seeds = np.atleast_1d(result.seed)
    if its.ndim == len(problem.decision_shape) + 1:  # a single solve
        its = its[None]
    first = np.stack([initial_iterate(problem, method, int(s)) for s in seeds])
    return np.concatenate([first[:, None], its[:, :-1]], axis=1)


def liveliness_table(history, steps: Sequence[int]) -> dict[str, list[float]]:
    """Percentages at the given steps, averaged over the seed axis of a batch ``history``.

    Returns ``{"step", "dead_pct", "violating_pct", "alive_pct"}``: dead = relaxed constraint
    violated (g + c_s ≤ 0, zero weight), violating = true constraint violated (g < 0).
    """
    alive = np.atleast_2d(np.asarray(history.alive_fraction, dtype=np.float64))
    feas = np.atleast_2d(np.asarray(history.feasible_fraction, dtype=np.float64))
    S = alive.shape[-1]
    bad = [k for k in steps if not 0 <= k < S]
    if bad:
        raise ValueError(f"steps {bad} are outside [0, {S})")
    a = alive.mean(axis=0)
    f = feas.mean(axis=0)
    idx = list(steps)
    return {
        "step": idx,
        "alive_pct": [100.0 * float(a[k]) for k in idx],
        "dead_pct": [100.0 * float(1 - a[k]) for k in idx],
        "violating_pct": [100.0 * float(1 - f[k]) for k in idx],
    }


__all__ = [
    "StepSchedule",
    "sampling_std",
    "step_schedule",
    "lemma1_bound",
    "lemma1_for_problem",
    "alive_probability_linear",
    "lipschitz_bound",
    "theorem1_bound",
    "theorem1_schedule",
    "initial_iterate",
    "sampling_iterates",
    "liveliness_table",
]
