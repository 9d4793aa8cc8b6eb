"""The contract every method implements, hydrax-style.

The solver (``ebmbd.solver``) owns the loop: it draws keys, calls the
problem's batch evaluator, sanitises NaNs, records the history, tracks the
best feasible sample and applies the output rule. A method only implements
four small, pure hooks over its own immutable state pytree:

* ``init(shape, key) -> state``
* ``sample(state, k, key, shape) -> samples``  (N, *shape)
* ``update(state, k, samples, evaluation, problem) -> state``
* ``iterate(state) -> decision``  (*shape), the method's current answer

plus two optional ones, ``relaxation(state, k) -> (offset c_s, hardness μ_s)``
and ``alive(state, k, evaluation) -> (N,) bool``. ``k = 0..num_steps-1`` counts
reverse steps from the first.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import jax.numpy as jnp
import numpy as np

from ebmbd.barriers import aggregate_margin
from ebmbd.noise import Generator, check_generator
from ebmbd.problems import Evaluation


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
        if is_float and not (value is None and f.default is None):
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
            (JAX's default) or ``"hash"`` (about 3x cheaper on a CPU; see
            :mod:`ebmbd.noise`).
    """

    num_samples: int = 350
    num_steps: int = 100
    fallback_window: float = 0.1
    output_rule: Literal["iterate", "lowest-cost"] = "iterate"
    noise: Generator = "threefry"

    name: ClassVar[str] = "method"

    def __post_init__(self):
        missing = [h for h in _HOOKS if getattr(type(self), h) is getattr(Method, h)]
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

    def init(self, shape: tuple[int, ...], key) -> Any:
        raise NotImplementedError

    def sample(self, state: Any, k, key, shape: tuple[int, ...]) -> jnp.ndarray:
        raise NotImplementedError

    def update(self, state: Any, k, samples, evaluation: Evaluation, problem) -> Any:
        raise NotImplementedError

    def iterate(self, state: Any) -> jnp.ndarray:
        raise NotImplementedError

    def relaxation(self, state: Any, k) -> tuple[jnp.ndarray, jnp.ndarray]:
        """(offset c_s, hardness μ_s) in force at step ``k``; none by default."""
        return jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32)

    def alive(self, state: Any, k, evaluation: Evaluation) -> jnp.ndarray:
        """Samples with non-zero weight in the update; feasible ones by default."""
        return feasible_mask(evaluation)
