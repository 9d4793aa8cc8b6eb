"""ebmbd: Emerging-Barrier Model-Based Diffusion for safe trajectory optimisation."""

import os as _os


def _configure_cpu_devices() -> None:
    """Ask JAX for one CPU device per core, so ``solve_batch`` can use every core.

    XLA runs each CPU computation on a single thread; with several host devices
    a batch of seeds is sharded across them (see ``ebmbd.solver.batch_devices``).
    Set ``EBMBD_CPU_DEVICES=1`` to opt out, or any count to override. Nothing is
    changed if JAX's backend is already initialised or the device count was set
    through ``XLA_FLAGS``.
    """
    import jax

    wanted = _os.environ.get("EBMBD_CPU_DEVICES")
    if "xla_force_host_platform_device_count" in _os.environ.get("XLA_FLAGS", ""):
        return
    try:
        count = int(wanted) if wanted else (_os.cpu_count() or 1)
    except ValueError:
        raise ValueError(f"EBMBD_CPU_DEVICES must be an integer, got {wanted!r}") from None
    if count < 1:
        raise ValueError(f"EBMBD_CPU_DEVICES must be >= 1, got {count}")
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except (RuntimeError, AttributeError):  # backend already initialised, or an older JAX
        pass


_configure_cpu_devices()

from ebmbd.barriers import AdaptiveBarrier, Barrier, EmergingBarrier
from ebmbd.methods import CEM, DPCCMBD, EBMBD, MBD, MPPI, REGISTRY, Method, ProjectedMBD, get_method
from ebmbd.methods.nlp import DirectNLP, solve_direct
from ebmbd.problems import Evaluation, Problem, TrajectoryProblem
from ebmbd.result import History, SolveResult
from ebmbd.solver import solve, solve_batch

__version__ = "0.1.0"

__all__ = [
    "Barrier",
    "EmergingBarrier",
    "AdaptiveBarrier",
    "MBD",
    "EBMBD",
    "ProjectedMBD",
    "DPCCMBD",
    "MPPI",
    "CEM",
    "DirectNLP",
    "solve_direct",
    "Method",
    "REGISTRY",
    "get_method",
    "Evaluation",
    "Problem",
    "TrajectoryProblem",
    "History",
    "SolveResult",
    "solve",
    "solve_batch",
]
