"""ebmbd: Emerging-Barrier Model-Based Diffusion for safe trajectory optimisation."""

from ebmbd.barriers import AdaptiveBarrier, Barrier, EmergingBarrier
from ebmbd.methods import CEM, DPCCMBD, EBMBD, MBD, MPPI, REGISTRY, Method, ProjectedMBD, get_method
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
