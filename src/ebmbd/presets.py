"""Named method configurations: the one home of the paper's settings.

Barrier schedules:

* :data:`PAPER_2D_BARRIER`: the paper's Table I schedule, c_max = 0.8, κ = 0.31, μ = 1.
* :data:`FIGURE_2D_BARRIER`: the schedule of the authors' figure code, c_max = 0.8, κ = 0.4, μ = 10.
* :data:`UVMS_BARRIER`: the Table II schedule of this library, c_max = 0.1 m, κ = 0.3, μ = 5.

Budgets (keyword arguments of the sampling methods):

* :data:`TABLE1_BUDGET`: 350 samples, 100 steps, λ = 0.01 (the paper's Table I).
* :data:`UVMS_BUDGET`: 128 samples, 60 steps, λ = 2, ``output_rule="lowest-cost"``,
  ``noise="hash"`` (a tenth of the paper's Table II simulated steps).

:func:`method` builds any name of :data:`PRESETS` at a given budget (``"eb-mbd"`` is the
paper's Table I schedule; ``"eb-mbd-default"`` is ``EBMBD(num_samples=N, num_steps=S)`` with
every other argument at its default, which reads only the budget's size)::

    ebmbd.presets.method("mppi-penalty", **ebmbd.presets.TABLE1_BUDGET)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ebmbd.barriers import AdaptiveBarrier, EmergingBarrier
from ebmbd.methods import CEM, DPCCMBD, EBMBD, MBD, MPPI, ProjectedMBD
from ebmbd.methods.base import Method
from ebmbd.methods.nlp import DirectNLP

PAPER_2D_BARRIER = EmergingBarrier(c_max=0.8, kappa=0.31, mu=1.0)
FIGURE_2D_BARRIER = EmergingBarrier(c_max=0.8, kappa=0.4, mu=10.0)
UVMS_BARRIER = EmergingBarrier(c_max=0.1, kappa=0.3, mu=5.0)

TABLE1_BUDGET: dict[str, Any] = {"num_samples": 350, "num_steps": 100, "temperature": 0.01}
UVMS_BUDGET: dict[str, Any] = {
    "num_samples": 128,
    "num_steps": 60,
    "temperature": 2.0,
    "output_rule": "lowest-cost",
    "noise": "hash",
}


def eb_mbd_warm_start(problem: Any, seed: int):
    """``DirectNLP`` initial guess: the decision of EB-MBD with the adaptive barrier for ``seed``."""
    from ebmbd.solver import solve

    return solve(problem, EBMBD(**TABLE1_BUDGET, barrier=AdaptiveBarrier()), seed).decision


def _no_temperature(kw: dict) -> dict:
    return {k: v for k, v in kw.items() if k != "temperature"}


def default_eb_mbd(**budget) -> EBMBD:
    """``EBMBD(num_samples=N, num_steps=S)``: the library's default EB-MBD at the budget's size.

    Only ``num_samples`` and ``num_steps`` are read from ``budget``; its temperature, output
    rule and noise are the paper's or a task's settings, which the default replaces by its own
    (the spread temperature, ``AdaptiveBarrier``, the whole-run fallback, hash noise with white and
    smooth draws mixed).
    """
    return EBMBD(**{k: budget[k] for k in ("num_samples", "num_steps") if k in budget})


#: name -> builder from the sampling budget (``num_samples``, ``num_steps``,
#: ``temperature`` and any other ``Method`` field); direct solvers ignore the budget.
PRESETS: dict[str, Callable[..., Any]] = {
    "mbd": lambda **kw: MBD(**kw),
    "eb-mbd": lambda **kw: EBMBD(**kw, barrier=PAPER_2D_BARRIER),
    "eb-mbd-default": default_eb_mbd,
    "eb-mbd-adaptive": lambda **kw: EBMBD(**kw, barrier=AdaptiveBarrier()),
    "eb-mbd-adaptive-sum": lambda **kw: EBMBD(**kw, barrier=AdaptiveBarrier(aggregation="sum")),
    "projected-mbd": lambda **kw: ProjectedMBD(**kw),
    "dpcc-mbd": lambda **kw: DPCCMBD(**kw),
    "mppi": lambda **kw: MPPI(**kw),
    "mppi-penalty": lambda **kw: MPPI(**kw, constraint_mode="penalty"),
    "cem": lambda **kw: CEM(**_no_temperature(kw)),
    "direct-nlp": lambda **kw: DirectNLP(dynamics="exact", init="straight"),
    "direct-nlp-warm": lambda **kw: DirectNLP(dynamics="exact", init=eb_mbd_warm_start),
    "direct-nlp-si": lambda **kw: DirectNLP(dynamics="single_integrator", init="straight"),
}


def method(name: str, **budget) -> Method | DirectNLP:
    """The preset ``name`` (a key of :data:`PRESETS`) at ``budget`` (default :data:`TABLE1_BUDGET`).

    ``budget`` holds keyword arguments of the sampling methods, e.g.
    ``num_samples=128, num_steps=60, temperature=2.0``; fields a method lacks
    (``temperature`` for CEM) are left out for it.
    """
    try:
        build = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; choose one of: {', '.join(PRESETS)}") from None
    return build(**(budget or TABLE1_BUDGET))


def budget_of(method: Method) -> dict[str, Any]:
    """The sampling budget of a configured method (samples, steps, λ if any, output rule, noise)."""
    out = {
        "num_samples": method.num_samples,
        "num_steps": method.num_steps,
        "output_rule": method.output_rule,
        "noise": method.noise,
    }
    if hasattr(method, "temperature"):
        out["temperature"] = method.temperature
    return out


__all__ = [
    "PAPER_2D_BARRIER",
    "FIGURE_2D_BARRIER",
    "UVMS_BARRIER",
    "TABLE1_BUDGET",
    "UVMS_BUDGET",
    "PRESETS",
    "method",
    "budget_of",
    "eb_mbd_warm_start",
    "default_eb_mbd",
]
