"""Result types, in the style of SciPy's ``OptimizeResult``."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

STATUS_ITERATE = 0
STATUS_FALLBACK_SAMPLE = 1
STATUS_INFEASIBLE = 2
STATUS_LOWER_COST_SAMPLE = 3

STATUS_TEXT = {
    STATUS_ITERATE: "feasible: returned the final diffusion iterate",
    STATUS_FALLBACK_SAMPLE: (
        "feasible: the final iterate violated the constraint, so the best feasible "
        "sample of the last steps was returned"
    ),
    STATUS_INFEASIBLE: "infeasible: no feasible sample was evaluated in the last steps",
    STATUS_LOWER_COST_SAMPLE: (
        "feasible: a feasible sample of the last steps cost less than the feasible final "
        "iterate and was returned (output_rule='lowest-cost')"
    ),
}


@dataclass
class History:
    """Per-step diagnostics, each of shape (num_steps,) (plus a leading seed axis in batches).

    Attributes:
        alive_fraction: fraction of samples with non-zero weight (g + c_s > 0 and finite).
        feasible_fraction: fraction of samples with g >= 0 (the true constraint).
        nan_fraction: fraction of samples whose cost or constraint was NaN (counted dead).
        best_cost, mean_cost: min and mean true J over alive samples (inf / nan if none).
        offset: c_s. hardness: μ_s.
        iterate_margin, iterate_cost: g and J of the iterate x_{s-1} after each step
            (only with ``diagnostics=True``, else None).
        iterates: x_{s-1} after each step, (num_steps, *decision_shape) (diagnostics only).
    """

    alive_fraction: np.ndarray
    feasible_fraction: np.ndarray
    nan_fraction: np.ndarray
    best_cost: np.ndarray
    mean_cost: np.ndarray
    offset: np.ndarray
    hardness: np.ndarray
    iterate_margin: np.ndarray | None = None
    iterate_cost: np.ndarray | None = None
    iterates: np.ndarray | None = None

    def __getitem__(self, i) -> History:
        return History(**{f.name: _index(getattr(self, f.name), i) for f in fields(self)})


def _index(v, i):
    return None if v is None else v[i]


@dataclass
class SolveResult:
    """Outcome of ``ebmbd.solve`` (scalars) or ``ebmbd.solve_batch`` (leading seed axis).

    Attributes:
        decision: the returned decision variable y, shape ``decision_shape``.
        actions: physical controls u = y / action_scale, (H, m) (trajectory problems).
        states: x_0..x_H, (H+1, n) (trajectory problems).
        x: the decision vector (``Problem``).
        cost: true J of the returned decision, without the barrier.
        margin: min of g over the trajectory and all entries (+inf if unconstrained).
        feasible: margin >= 0 and the cost is finite, recomputed on the returned decision.
        status, message: see ``ebmbd.result.STATUS_TEXT``.
        iterate_feasible: whether the final diffusion iterate itself was feasible.
        runtime_s: wall time of the solve excluding compilation (per seed in batches).
        compile_s: compilation time of this call (0 when cached).
        seed: the seed(s).
        history: per-step diagnostics.
        extras: problem-specific outputs, e.g. ``success`` for the UVMS task.
    """

    decision: np.ndarray
    cost: np.ndarray
    margin: np.ndarray
    feasible: np.ndarray
    status: np.ndarray
    message: Any
    iterate_feasible: np.ndarray
    runtime_s: Any
    compile_s: float
    seed: Any
    history: History
    nan_count: np.ndarray
    dead_steps: np.ndarray
    actions: np.ndarray | None = None
    states: np.ndarray | None = None
    x: np.ndarray | None = None
    extras: dict = field(default_factory=dict)

    @property
    def success(self):
        """Task success where the problem defines it, else feasibility."""
        return self.extras.get("success", self.feasible)

    def __len__(self) -> int:
        return int(np.shape(self.cost)[0]) if np.ndim(self.cost) else 1

    def __getitem__(self, i: int) -> SolveResult:
        """The i-th seed of a batch result."""
        if not np.ndim(self.cost):
            raise TypeError("indexing is only defined for batch results from solve_batch")
        vals = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "compile_s":
                vals[f.name] = v
            elif f.name == "history":
                vals[f.name] = v[i]
            elif f.name == "extras":
                vals[f.name] = {k: x[i] for k, x in v.items()}
            else:
                vals[f.name] = _index(v, i)
        return SolveResult(**vals)

    def __repr__(self) -> str:
        def fmt(v):
            a = np.asarray(v)
            if a.ndim == 0:
                return f"{a.item():.6g}" if a.dtype.kind == "f" else repr(a.item())
            return f"array(shape={a.shape}, mean={np.mean(a):.6g})"

        keys = ["cost", "margin", "feasible", "status", "runtime_s"]
        body = ", ".join(f"{k}={fmt(getattr(self, k))}" for k in keys)
        return f"SolveResult({body})"
