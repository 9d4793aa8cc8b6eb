"""MJX backend: the same MuJoCo model in ``mujoco.mjx``, fully jitted (for GPUs).

``rollout`` is a ``jax.vmap`` over the batch of a ``jax.lax.scan`` of
``mjx.step``; it traces into the solver's single jitted loop. On a CPU it is
about 90 times slower than the native backend: use it there only for tests at
tiny sizes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np


class MJXBackend:
    """Batch rollouts with ``mujoco.mjx``.

    Args:
        model: the ``mujoco.MjModel`` (put on the device with ``mjx.put_model``).
        qpos0: initial configuration x_0, shape (nq,).
        qvel0: initial velocities, shape (nv,); None for zero.
    """

    name = "mjx"

    def __init__(self, model: mujoco.MjModel, qpos0, qvel0=None):
        from mujoco import mjx

        if not isinstance(model, mujoco.MjModel):
            raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        qpos0 = np.asarray(qpos0, dtype=np.float64)
        if qpos0.shape != (model.nq,):
            raise ValueError(f"qpos0 must have shape ({model.nq},), got {qpos0.shape}")
        self.model = model
        self.qpos0 = qpos0
        self._mjx = mjx
        self.mx = mjx.put_model(model)
        self.d0 = mjx.make_data(self.mx).replace(qpos=jnp.asarray(qpos0, jnp.float32))
        if qvel0 is not None:
            qvel0 = np.asarray(qvel0, dtype=np.float64)
            if qvel0.shape != (model.nv,):
                raise ValueError(f"qvel0 must have shape ({model.nv},), got {qvel0.shape}")
            self.d0 = self.d0.replace(qvel=jnp.asarray(qvel0, jnp.float32))

    def _rollout_one(self, controls: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        mjx, mx = self._mjx, self.mx
        h = controls.shape[0]
        ctrl = jnp.concatenate([controls, jnp.zeros((1, controls.shape[1]), controls.dtype)], axis=0)

        def step(d, u):
            d = mjx.step(mx, d.replace(ctrl=u))
            return d, (d.sensordata, d.qpos)

        _, (sens, qpos) = jax.lax.scan(step, self.d0, ctrl)
        qpos = jnp.concatenate([self.d0.qpos[None], qpos[:h]], axis=0)
        return sens, qpos

    def rollout(self, controls: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        """JAX-traceable rollout: (..., H, nu) -> (sensordata (..., H+1, ns), qpos (..., H+1, nq)).

        Like the native backend, it runs H+1 steps; ``mjx.step`` computes the
        sensors of the state before integrating, so the readings are x_0..x_H.
        """
        m = self.model
        if controls.ndim < 2 or controls.shape[-1] != m.nu:
            raise ValueError(f"controls must have shape (..., horizon, {m.nu}), got {controls.shape}")
        lead, h = controls.shape[:-2], controls.shape[-2]
        flat = controls.reshape(-1, h, m.nu).astype(jnp.float32)
        sens, qpos = jax.vmap(self._rollout_one)(flat)
        return (
            sens.reshape(*lead, h + 1, m.nsensordata).astype(controls.dtype),
            qpos.reshape(*lead, h + 1, m.nq).astype(controls.dtype),
        )

    def sensordata(self, controls: jnp.ndarray) -> jnp.ndarray:
        """The sensordata part of :meth:`rollout`, (..., H+1, ns)."""
        return self.rollout(controls)[0]
