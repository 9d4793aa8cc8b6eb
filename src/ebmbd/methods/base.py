"""The contract every method implements, hydrax-style.

The solver (``ebmbd.solver``) owns the loop: it draws keys, calls the
problem's batch evaluator, sanitises NaNs, records the history, tracks the
best feasible sample and applies the output rule. A method only implements
four small, pure hooks over its own immutable state pytree:

* ``init(shape, key) -> state``
* ``sample(state, k, key, shape) -> samples``  (N, *shape)
* ``update(state, k, samples, evaluation, problem) -> state``
* ``iterate(state) -> decision``  (*shape), the method's current answer

plus optional ones: ``relaxation(state, k) -> (offset c_s, hardness μ_s)``,
``alive(state, k, evaluation) -> (N,) bool``, and ``step(state, k, samples,
evaluation, problem) -> (state, alive)``, which is what the solver calls once per
step (by default ``update`` and ``alive``). A method whose update and alive mask
come from one quantity (MBD's Ĵ, MPPI's S, CEM's sort) computes it once in
``step`` and defines no ``update``: the base's ``update`` is then ``step``'s state.
A subclass of such a method that changes the update overrides ``step``.
``k = 0..num_steps-1`` counts reverse steps from the first.

A solver that does not run the sampling loop (the direct NLP) implements
:class:`DirectSolver` instead; ``ebmbd.solve`` hands the call to it.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.barriers import aggregate_margin
from ebmbd.noise import Generator, check_generator
from ebmbd.problems import Evaluation

if TYPE_CHECKING:
    from ebmbd.result import SolveResult


def positive_int(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def _float_limits() -> tuple[float, float]:
    """(smallest positive, largest finite) of the default float dtype (float32, float64 under x64)."""
    info = np.finfo(jnp.result_type(float))
    return float(info.tiny), float(info.max)


def real_number(name: str, value) -> float:
    """``value`` as a float: a real number (not a bool, string or array) whose magnitude, if finite,
    does not overflow the float dtype (1e39 would become inf in float32). NaN and ±inf are left to
    each field's own range check, which names the valid range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(
            f"{name} must be a real number, got {type(value).__name__} {value!r}; pass e.g. {name}=float(...)"
        )
    v = float(value)
    if math.isfinite(v) and abs(v) > _float_limits()[1]:
        raise ValueError(
            f"{name} = {value!r} overflows {jnp.result_type(float).name} (largest {_float_limits()[1]:.3g})"
        )
    return v


def positive_float(name: str, value) -> None:
    """A finite real number > 0 that does not round to 0 in the float dtype."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(
            f"{name} must be a positive finite number, got {type(value).__name__} {value!r}; "
            f"pass e.g. {name}=float(...)"
        )
    v = float(value)
    tiny, big = _float_limits()
    if not (math.isfinite(v) and tiny <= v <= big):
        raise ValueError(
            f"{name} must be a positive finite number, got {value!r} (between {tiny:.3g} and {big:.3g} "
            f"in {jnp.result_type(float).name})"
        )


_HOOKS = ("init", "sample", "update", "iterate")


def _check_fields(method) -> None:
    """Every numeric field is a plain real number: a string fails later, an array is unhashable."""
    for f in dataclasses.fields(method):
        value = getattr(method, f.name)
        is_float = isinstance(f.default, float) or "float" in str(f.type)
        # e.g. temperature="auto", correlated_fraction="adaptive"
        named_option = isinstance(value, str) and ("str" in str(f.type) or "Literal" in str(f.type))
        if is_float and not named_option and not (value is None and f.default is None):
            real_number(f.name, value)
    try:
        hash(method)
    except TypeError:
        bad = [f.name for f in dataclasses.fields(method) if not _hashable(getattr(method, f.name))]
        raise TypeError(
            f"{type(method).__name__}: {', '.join(bad) or 'a field'} must be a plain value (number, string, "
            "tuple), not an array or list; pass e.g. float(x) or tuple(x)"
        ) from None


def _hashable(v) -> bool:
    try:
        hash(v)
    except TypeError:
        return False
    return True


def masked_softmax(logits: jnp.ndarray, alive: jnp.ndarray) -> jnp.ndarray:
    """Softmax over ``alive`` entries, exactly 0 elsewhere; uniform if none alive.

    ``logits`` and ``alive`` have shape (N,). Stable for logits of any magnitude:
    the maximum alive logit is subtracted first, so costs spanning 1e-6..1e9
    neither overflow nor underflow the best.
    """
    alive = alive & ~jnp.isnan(logits)
    any_alive = jnp.any(alive)
    top = jnp.max(jnp.where(alive, logits, -jnp.inf))
    ok = jnp.isfinite(top)
    shift = jnp.where(ok, top, 0.0)
    w = jnp.where(alive & ok, jnp.exp(jnp.where(alive & ok, logits - shift, -jnp.inf)), 0.0)
    total = jnp.sum(w)
    # Logits of +-inf (overflowed costs): equal weight over the best alive entries, never NaN.
    tied = alive & (logits == top)
    ties = jnp.where(tied, 1.0, 0.0).astype(w.dtype)
    best = ties / jnp.maximum(jnp.sum(ties), 1.0)
    uniform = jnp.full_like(w, 1.0 / w.shape[0])
    fallback = jnp.where(any_alive, best, uniform)
    return jnp.where(total > 0, w / jnp.where(total > 0, total, 1.0), fallback)


@runtime_checkable
class DirectSolver(Protocol):
    """A solver with its own entry points, called by ``ebmbd.solve``/``solve_batch``.

    ``solve`` returns a scalar :class:`~ebmbd.result.SolveResult`; ``solve_batch``
    one with a leading seed axis.
    """

    def solve(self, problem: Any, seed: int = 0) -> SolveResult: ...

    def solve_batch(self, problem: Any, seeds: list[int]) -> SolveResult: ...


def feasible_mask(evaluation: Evaluation) -> jnp.ndarray:
    """(N,) True where every constraint entry is >= 0 and the cost is finite."""
    return (aggregate_margin(evaluation.constraints) >= 0) & jnp.isfinite(evaluation.cost)


@dataclass(frozen=True)
class Method:
    """Base class: sample counts shared by every sampling method.

    Attributes:
        num_samples: N, samples per step.
        num_steps: S, number of iterations (reverse diffusion steps).
        fallback_window: fraction of the last steps whose best feasible sample is
            returned when the final iterate is infeasible (see ``ebmbd.solve``).
        output_rule: ``"iterate"`` (default): return the final iterate whenever it is
            feasible; ``"lowest-cost"``: return the lowest-cost feasible candidate among
            the final iterate and the best feasible sample of the fallback window (see
            ``ebmbd.solve``).
        noise: the random-number generator of the sampling noise, ``"threefry"``
            (JAX's own; the default here) or ``"hash"`` (about 3x cheaper on a CPU; see
            :mod:`ebmbd.noise`; ``EBMBD``'s default with a temperature rule).
    """

    num_samples: int = 350
    num_steps: int = 100
    fallback_window: float = 0.1
    output_rule: Literal["iterate", "lowest-cost"] = "iterate"
    noise: Generator = "threefry"

    name: ClassVar[str] = "method"

    def __post_init__(self):
        missing = [h for h in _HOOKS if getattr(type(self), h) is getattr(Method, h)]
        if type(self).step is not Method.step and "update" in missing:
            missing.remove("update")  # the update is step's
        if missing:
            raise TypeError(
                f"{type(self).__name__} is not a usable method: ebmbd.Method is the abstract base and "
                f"{', '.join(missing)} are not defined; use ebmbd.EBMBD(...), ebmbd.MBD(...) or another "
                "method of ebmbd.REGISTRY, or subclass Method and define init, sample, update and iterate"
            )
        positive_int("num_samples", self.num_samples)
        positive_int("num_steps", self.num_steps)
        if isinstance(self.fallback_window, bool) or not isinstance(self.fallback_window, numbers.Real):
            raise TypeError(f"fallback_window must be a number in (0, 1], got {self.fallback_window!r}")
        if not 0 < self.fallback_window <= 1:
            raise ValueError(f"fallback_window must be in (0, 1], got {self.fallback_window}")
        if self.output_rule not in ("iterate", "lowest-cost"):
            raise ValueError(f"output_rule must be 'iterate' or 'lowest-cost', got {self.output_rule!r}")
        check_generator(self.noise)
        _check_fields(self)

    def init(self, shape: tuple[int, ...], key: jax.Array) -> Any:
        """The initial state for decisions of ``shape``."""
        raise NotImplementedError

    def sample(self, state: Any, k: jax.Array, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        """N samples at reverse step ``k``, shape (N, *shape)."""
        raise NotImplementedError

    def update(
        self, state: Any, k: jax.Array, samples: jax.Array, evaluation: Evaluation, problem: Any
    ) -> Any:
        """The next state from the samples (N, *shape) and their evaluation (``step``'s, where a
        method defines ``step`` and no ``update``)."""
        if type(self).step is Method.step:
            raise NotImplementedError
        return self.step(state, k, samples, evaluation, problem)[0]

    def iterate(self, state: Any) -> jax.Array:
        """The method's current answer, shape ``decision_shape``."""
        raise NotImplementedError

    def relaxation(self, state: Any, k: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(offset c_s, hardness μ_s) in force at step ``k``; none by default."""
        return jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32)

    def dead_threshold(self, state: Any, k: jax.Array) -> jax.Array | None:
        """A level d such that a sample with g <= d at any state is dead for good at step ``k``.

        Dead for good: whatever the rest of its evaluation, the sample has weight exactly 0
        and no part of the method reads its cost or constraints. Problems with an
        ``evaluate_live(decisions, dead_below)`` may then stop simulating it. None (the
        default): no such level, every sample is evaluated in full.
        """
        return None

    def alive(self, state: Any, k: jax.Array, evaluation: Evaluation) -> jax.Array:
        """Samples with non-zero weight in the update, (N,) bool; feasible ones by default."""
        return feasible_mask(evaluation)

    def step(
        self, state: Any, k: jax.Array, samples: jax.Array, evaluation: Evaluation, problem: Any
    ) -> tuple[Any, jax.Array]:
        """``(update(...), alive(...))`` of the state before the update, in one call."""
        return self.update(state, k, samples, evaluation, problem), self.alive(state, k, evaluation)
