"""Command-line arguments shared by the ``ebmbd reproduce`` commands and ``ebmbd sweep``.

The one home of the argument adders; each command's own ``add_arguments`` calls them. The
values are checked where they are used: :func:`ebmbd.experiments.common.open_run` (run
directory flags) and :func:`ebmbd.experiments.executor.from_args` (executor flags).
"""

from __future__ import annotations

import argparse

#: Where chunks of seeds run: in this process, or as Ray tasks.
EXECUTORS = ("local", "ray")

_RESUME_HELP = "continue an interrupted run in --out; refuses records made otherwise"


def add_run_arguments(
    p: argparse.ArgumentParser,
    resume_help: str = _RESUME_HELP,
    resume: bool = True,
    recompute_stale: bool = True,
) -> None:
    """``--out``; ``--resume`` (unless ``resume`` is False) and ``--force``, exclusive; and
    ``--recompute-stale`` (unless ``recompute_stale`` is False)."""
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    g = p.add_mutually_exclusive_group()
    if resume:
        g.add_argument("--resume", action="store_true", help=resume_help)
    g.add_argument("--force", action="store_true", help="discard previous records in --out")
    if recompute_stale:
        p.add_argument(
            "--recompute-stale",
            action="store_true",
            help="with --resume: recompute (instead of refusing) records made by another command, "
            "other settings or another ebmbd version; the old files go to records/stale/",
        )


def add_executor_arguments(p: argparse.ArgumentParser) -> None:
    """``--executor``, ``--address``, ``--num-cpus``, ``--task-cpus``, ``--task-gpus``, ``--max-retries``."""
    g = p.add_argument_group("executor")
    g.add_argument(
        "--executor",
        default="local",
        choices=EXECUTORS,
        help="where chunks run: in this process (local, default) or as Ray tasks (ray)",
    )
    g.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (default: $RAY_ADDRESS, else start a local Ray instance)",
    )
    g.add_argument(
        "--num-cpus", type=int, default=None, help="CPUs of a local Ray instance (default: all cores)"
    )
    g.add_argument("--task-cpus", type=float, default=1.0, help="CPUs each Ray task reserves (default 1)")
    g.add_argument("--task-gpus", type=float, default=0.0, help="GPUs each Ray task reserves (default 0)")
    g.add_argument(
        "--max-retries",
        type=int,
        default=3,
        help="retries of a Ray task whose worker died (killed, out of memory; default 3)",
    )
