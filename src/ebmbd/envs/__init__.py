"""Environments: ready-made problems for the paper's tasks.

Each environment module exposes ``problem(**options)`` and ``methods()``
(the configured methods of the paper's table for that task).
"""

from __future__ import annotations

import importlib
from types import ModuleType

ENVIRONMENTS: dict[str, str] = {
    "obstacles2d": "ebmbd.envs.obstacles2d",
    "random_field": "ebmbd.envs.random_field",
    "uvms": "ebmbd.envs.uvms",
    "families": "ebmbd.envs.families",
}


def get_env(name: str) -> ModuleType:
    """The environment module called ``name``, e.g. ``get_env("obstacles2d").problem()``."""
    try:
        path = ENVIRONMENTS[name]
    except KeyError:
        raise ValueError(
            f"unknown environment {name!r}; choose one of: {', '.join(sorted(ENVIRONMENTS))}"
        ) from None
    return importlib.import_module(path)
