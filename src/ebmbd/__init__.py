"""ebmbd: Emerging-Barrier Model-Based Diffusion for safe trajectory optimisation."""

# first: configures JAX's CPU devices before any backend starts
import ebmbd._devices  # noqa: F401, I001

from ebmbd import noise, presets
from ebmbd.barriers import AdaptiveBarrier, Barrier, EmergingBarrier
from ebmbd.methods import CEM, DPCCMBD, EBMBD, MBD, MPPI, REGISTRY, Method, ProjectedMBD, get_method
from ebmbd.methods.nlp import DirectNLP, solve_direct
from ebmbd.methods.shooting import ShootingNLP
from ebmbd.problems import Evaluation, Problem, TrajectoryProblem
from ebmbd.result import History, SolveResult
from ebmbd.solver import clear_cache, solve, solve_batch
from ebmbd.envs.mujoco_problem import MujocoProblem  # noqa: E402, I001
from ebmbd import mpc  # noqa: E402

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
    "ShootingNLP",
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
    "noise",
    "presets",
    "clear_cache",
    "MujocoProblem",
    "mpc",
]
