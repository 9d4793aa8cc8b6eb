"""Rollout backends: one batch simulator interface, several implementations.

A backend wraps one MuJoCo model and an initial configuration and exposes a
two JAX-traceable methods::

    backend.rollout(controls) -> (sensordata, qpos)
    backend.sensordata(controls) -> sensordata   # the same readings, without qpos

``controls`` has shape (..., H, nu) (any leading batch axes, e.g.
(num_samples, horizon, 11)); it returns the sensor readings at the states
x_0..x_H, shape (..., H+1, nsensordata), and the configurations x_0..x_H,
shape (..., H+1, nq). Costs and constraints are computed from these by shared
JAX code, so the algorithm and the task definition never depend on the
backend.

* ``"mujoco"`` (:class:`~ebmbd.backends.mujoco_native.NativeBackend`): native
  ``mujoco.rollout`` on a persistent thread pool, called through
  ``jax.pure_callback``; the default on CPUs.
* ``"mjx"`` (:class:`~ebmbd.backends.mjx.MJXBackend`): the same model in
  ``mujoco.mjx``, fully jitted; for GPUs.
"""

from __future__ import annotations

import importlib

BACKENDS: dict[str, str] = {
    "mujoco": "ebmbd.backends.mujoco_native:NativeBackend",
    "mjx": "ebmbd.backends.mjx:MJXBackend",
}


def backend_class(name: str) -> type:
    """The backend class registered as ``name`` ("mujoco" or "mjx")."""
    if not isinstance(name, str):
        raise TypeError(f"backend must be a string such as 'mujoco' or 'mjx', got {type(name).__name__}")
    try:
        path = BACKENDS[name]
    except KeyError:
        raise ValueError(
            f"unknown backend {name!r}; choose one of: {', '.join(BACKENDS)} "
            "('mujoco' for CPUs, 'mjx' for GPUs)"
        ) from None
    module, cls = path.split(":")
    return getattr(importlib.import_module(module), cls)


def make_backend(name: str, model, qpos0, **options):
    """Instantiate backend ``name`` for ``model`` (an ``mujoco.MjModel``) started at ``qpos0`` (nq,)."""
    return backend_class(name)(model, qpos0, **options)


__all__ = ["BACKENDS", "backend_class", "make_backend"]
