"""Offscreen rendering of the UVMS model with MuJoCo on the CPU (EGL with Mesa's software driver).

``MUJOCO_GL`` must be chosen before ``mujoco`` is imported; ``ebmbd.envs.uvms``
sets it to ``egl`` when no display is available and it is unset. If EGL is
missing, ``scripts/setup-render.sh`` installs Mesa's EGL (or use
``MUJOCO_GL=osmesa`` with ``libosmesa6``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np


def _camera(lookat=(0.55, 0.1, -0.3), distance=1.8, azimuth=150.0, elevation=-20.0) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance = distance
    cam.azimuth = azimuth
    cam.elevation = elevation
    return cam


def render_frames(
    model: mujoco.MjModel,
    qpos: np.ndarray,
    width: int = 640,
    height: int = 480,
    camera: mujoco.MjvCamera | None = None,
) -> list[np.ndarray]:
    """RGB frames (height, width, 3) of the configurations ``qpos`` (T, nq)."""
    qpos = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
    if qpos.shape[-1] != model.nq:
        raise ValueError(f"qpos must have shape (T, {model.nq}), got {qpos.shape}")
    data = mujoco.MjData(model)
    cam = camera or _camera()
    option = mujoco.MjvOption()
    renderer = mujoco.Renderer(model, height, width)
    frames = []
    try:
        for q in qpos:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam, scene_option=option)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames


def save_image(model: mujoco.MjModel, qpos: np.ndarray, path: str | Path, **kwargs) -> Path:
    """Render one configuration (nq,) to a PNG at ``path``."""
    import imageio.v3 as iio

    frame = render_frames(model, np.asarray(qpos)[None], **kwargs)[0]
    path = Path(path)
    iio.imwrite(path, frame)
    return path


def save_animation(
    model: mujoco.MjModel, qpos: np.ndarray, path: str | Path, fps: float, stride: int = 1, **kwargs
) -> Path:
    """Render a trajectory qpos (T, nq) to a GIF (Pillow) or, for a ``.mp4`` path, an MP4 (needs ffmpeg)."""
    import imageio.v3 as iio

    frames = render_frames(model, np.asarray(qpos)[::stride], **kwargs)
    path = Path(path)
    if path.suffix == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000.0 * stride / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=fps / stride)
    return path


def model_image(path: str | Path, qpos: Sequence[float] | None = None, **kwargs) -> Path:
    """The README picture: the model at ``qpos`` (default: the start configuration x_0)."""
    from ebmbd.envs import uvms

    model = uvms.load_model()
    q = uvms.initial_qpos(model) if qpos is None else np.asarray(qpos, float)
    return save_image(model, q, path, **kwargs)
