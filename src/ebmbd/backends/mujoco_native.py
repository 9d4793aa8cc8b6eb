"""Native MuJoCo backend: ``mujoco.rollout`` on a persistent thread pool, hooked into JAX.

The solver calls ``rollout`` inside its jitted loop; the call leaves XLA
through ``jax.pure_callback`` with ``vmap_method="expand_dims"``, so any
leading batch axes (samples, and seeds under ``solve_batch``) are flattened
into one large rollout batch. One ``mujoco.rollout.Rollout`` (a thread pool
with ``nthread`` threads, one per core by default) and its per-thread
``MjData`` are created once and reused for every call; output buffers are
reused for repeated batch sizes. There is no per-sample or per-step Python.
"""

from __future__ import annotations

import contextlib
import os
import threading
import weakref

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout


def _close_pool(pool) -> None:
    with contextlib.suppress(Exception):  # interpreter shutdown
        pool.close()


class NativeBackend:
    """Batch rollouts with the native MuJoCo library.

    Args:
        model: the ``mujoco.MjModel``.
        qpos0: initial configuration x_0, shape (nq,).
        qvel0: initial velocities, shape (nv,); None for zero.
        nthread: rollout threads; default ``os.cpu_count()``.
        chunk_size: rollouts per thread-pool task; default ``max(1, nbatch // (4 nthread))``.
    """

    name = "mujoco"

    def __init__(
        self,
        model: mujoco.MjModel,
        qpos0,
        nthread: int | None = None,
        chunk_size: int | None = None,
        qvel0=None,
    ):
        if not isinstance(model, mujoco.MjModel):
            raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        qpos0 = np.asarray(qpos0, dtype=np.float64)
        if qpos0.shape != (model.nq,):
            raise ValueError(f"qpos0 must have shape ({model.nq},), got {qpos0.shape}")
        if nthread is None:
            nthread = os.cpu_count() or 1
        if isinstance(nthread, bool) or not isinstance(nthread, int) or nthread < 1:
            raise ValueError(f"nthread must be a positive integer, got {nthread!r}")
        self.model = model
        self.nthread = nthread
        self.chunk_size = chunk_size
        data = mujoco.MjData(model)
        data.qpos[:] = qpos0
        if qvel0 is not None:
            qvel0 = np.asarray(qvel0, dtype=np.float64)
            if qvel0.shape != (model.nv,):
                raise ValueError(f"qvel0 must have shape ({model.nv},), got {qvel0.shape}")
            data.qvel[:] = qvel0
        mujoco.mj_forward(model, data)
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.initial_state = np.zeros((1, mujoco.mj_stateSize(model, self._spec)))
        mujoco.mj_getState(model, data, self.initial_state[0], self._spec)
        self.qpos0 = qpos0
        self._datas = [mujoco.MjData(model) for _ in range(nthread)]
        self._pool = mj_rollout.Rollout(nthread=nthread)
        weakref.finalize(self, _close_pool, self._pool)
        self._lock = threading.Lock()
        self._buffers: dict = {}

    # -- host side ---------------------------------------------------------
    def rollout_numpy(
        self, controls: np.ndarray, with_qpos: bool = True, dtype=np.float64, active=None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Host rollout. ``controls`` (B, H, nu) -> sensordata (B, H+1, ns), qpos (B, H+1, nq).

        Runs H+1 steps (the last with zero control): MuJoCo records the sensors
        of the state *before* each step, so the H+1 readings are those of x_0..x_H.
        The results are fresh arrays of ``dtype``; qpos is None unless ``with_qpos``.
        ``active`` (B,) bool, optional: only those rows are simulated (the same values as in
        a full call); the others are zeros.
        """
        controls = np.asarray(controls, dtype=np.float64)
        m = self.model
        if controls.ndim != 3 or controls.shape[-1] != m.nu:
            raise ValueError(f"controls must have shape (batch, horizon, {m.nu}), got {controls.shape}")
        b, h, _ = controls.shape
        if active is not None and not np.all(active):
            rows = np.flatnonzero(np.asarray(active, bool))
            out = [np.zeros((b, h + 1, m.nsensordata), dtype), np.zeros((b, h + 1, m.nq), dtype)]
            if rows.size:
                part = self.rollout_numpy(controls[rows], with_qpos, dtype)
                out[0][rows] = part[0]
                if with_qpos:
                    out[1][rows] = part[1]
            return out[0], out[1] if with_qpos else None
        ctrl = np.zeros((b, h + 1, m.nu))
        ctrl[:, :h] = controls
        key = (b, h, with_qpos)
        with self._lock:
            bufs = self._buffers.get(key)
            if bufs is None:
                # The full state is recorded only when qpos is wanted (about 6 % of a rollout's time).
                bufs = (
                    np.empty((b, h + 1, self.initial_state.shape[1])) if with_qpos else None,
                    np.empty((b, h + 1, m.nsensordata)),
                )
                self._buffers = {key: bufs}  # keep only the latest size
            state, sens = bufs
            chunk = self.chunk_size or max(1, b // (4 * self.nthread))
            self._pool.rollout(
                m, self._datas, self.initial_state, ctrl, state=state, sensordata=sens, chunk_size=chunk
            )
            sens_out = sens.astype(dtype)  # a copy: the buffer is reused by the next call
            if not with_qpos:
                return sens_out, None
            qpos = np.empty((b, h + 1, m.nq), dtype)
            qpos[:, 0] = self.qpos0
            qpos[:, 1:] = state[:, :h, 1 : 1 + m.nq]
            return sens_out, qpos

    def segment_numpy(
        self,
        controls: np.ndarray,
        states: np.ndarray,
        active: np.ndarray,
        dtype=np.float32,
        steps: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Continue rollouts from full physics states, simulating only the ``active`` rows.

        ``controls`` (B, L, nu), ``states`` (B, nstate) (``initial_state`` rows, or the last
        state a previous segment returned), ``active`` (B,) bool. Returns the sensordata of the
        L states the segment starts from, (B, L, ns), and the full physics state after its L
        steps, (B, nstate). Inactive rows are not simulated: their outputs are zeros and their
        state is returned unchanged. ``steps`` < L simulates only the first ``steps`` (the rest
        of the outputs are zeros; the state is the one after ``steps``). Continuing a rollout
        this way reproduces one long rollout bit for bit (``tests/test_uvms_backends.py``).
        """
        controls = np.asarray(controls, dtype=np.float64)
        states = np.asarray(states, dtype=np.float64)
        active = np.asarray(active, bool)
        b, length, _ = controls.shape
        steps = length if steps is None else int(steps)
        sens = np.zeros((b, length, self.model.nsensordata), dtype)
        out = states.copy()
        rows = np.flatnonzero(active)
        if rows.size and steps > 0:
            with self._lock:
                chunk = self.chunk_size or max(1, rows.size // (4 * self.nthread))
                st, sd = self._pool.rollout(
                    self.model, self._datas, states[rows], controls[rows, :steps], chunk_size=chunk
                )
            sens[rows, :steps] = sd
            out[rows] = st[:, -1]
        return sens, out

    # -- JAX side ----------------------------------------------------------
    def rollout(self, controls: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        """JAX-traceable rollout: (..., H, nu) -> (sensordata (..., H+1, ns), qpos (..., H+1, nq))."""
        return self._callback(controls, with_qpos=True)

    def sensordata(self, controls: jnp.ndarray, active: jnp.ndarray | None = None) -> jnp.ndarray:
        """Like :meth:`rollout` but only the sensordata (..., H+1, ns): no qpos is copied out.

        ``active`` (...,) bool, optional: rows that are False are not simulated (zeros).
        """
        return self._callback(controls, with_qpos=False, active=active)[0]

    @property
    def initial_state_bits(self) -> np.ndarray:
        """x_0's full physics state as uint32 words, (2 nstate,): a float64 state JAX carries exactly."""
        return np.ascontiguousarray(self.initial_state[0]).view(np.uint32)

    def segment(
        self, controls: jnp.ndarray, state_bits: jnp.ndarray, active: jnp.ndarray, steps: jnp.ndarray
    ) -> tuple:
        """JAX-traceable :meth:`segment_numpy` on states carried as bits.

        ``controls`` (..., L, nu), ``state_bits`` (..., 2 nstate) uint32 (the float64 full
        physics states viewed as 32-bit words, starting from :attr:`initial_state_bits`, so
        that no rounding to JAX's float32 breaks the continuation), ``active`` (...,) bool,
        ``steps`` a scalar int32: the steps of the segment to simulate (<= L).
        Returns (sensordata (..., L, ns) in the controls' dtype, the states after the
        segment as bits (..., 2 nstate)).
        """
        m = self.model
        lead, length = controls.shape[:-2], controls.shape[-2]
        words = self.initial_state_bits.shape[0]
        shapes = (
            jax.ShapeDtypeStruct((*lead, length, m.nsensordata), controls.dtype),
            jax.ShapeDtypeStruct((*lead, words), jnp.uint32),
        )

        def host(u, bits, on, n):
            u, on = np.asarray(u), np.asarray(on)
            states = np.ascontiguousarray(np.asarray(bits, np.uint32)).reshape(-1, words).view(np.float64)
            n = int(np.asarray(n).reshape(-1)[0])  # the same for every row (unbatched)
            sens, out = self.segment_numpy(
                u.reshape(-1, length, m.nu), states, on.reshape(-1), dtype=u.dtype, steps=n
            )
            out_bits = np.ascontiguousarray(out).view(np.uint32).reshape(*u.shape[:-2], words)
            return sens.reshape(*u.shape[:-2], length, m.nsensordata), out_bits

        return jax.pure_callback(
            host,
            shapes,
            controls,
            state_bits,
            active,
            jnp.asarray(steps, jnp.int32),
            vmap_method="expand_dims",
        )

    def _callback(self, controls: jnp.ndarray, with_qpos: bool, active: jnp.ndarray | None = None) -> tuple:
        """``rollout_numpy`` behind ``jax.pure_callback``; leading axes flattened into one batch."""
        m = self.model
        if controls.ndim < 2 or controls.shape[-1] != m.nu:
            raise ValueError(f"controls must have shape (..., horizon, {m.nu}), got {controls.shape}")
        lead, h = controls.shape[:-2], controls.shape[-2]
        dtype = controls.dtype
        widths = (m.nsensordata, m.nq) if with_qpos else (m.nsensordata,)
        shapes = tuple(jax.ShapeDtypeStruct((*lead, h + 1, w), dtype) for w in widths)

        def host(u, *on):
            u = np.asarray(u)
            rows = np.broadcast_to(np.asarray(on[0], bool), u.shape[:-2]).reshape(-1) if on else None
            out = self.rollout_numpy(u.reshape(-1, h, m.nu), with_qpos=with_qpos, dtype=dtype, active=rows)
            return tuple(a.reshape(*u.shape[:-2], h + 1, w) for a, w in zip(out, widths, strict=False))

        extra = () if active is None else (jnp.asarray(active, bool),)
        return jax.pure_callback(host, shapes, controls, *extra, vmap_method="expand_dims")
