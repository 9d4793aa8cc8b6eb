#!/usr/bin/env sh
# Offscreen MuJoCo rendering on a headless CPU machine (used by `ebmbd reproduce table2`
# for its video and by docs/uvms.png). MuJoCo renders through EGL with Mesa's software
# driver (llvmpipe); ebmbd sets MUJOCO_GL=egl when no display is present.
# Alternative: MUJOCO_GL=osmesa with libosmesa6.
set -eu
if ldconfig -p | grep -q 'libEGL_mesa.so'; then
    echo "Mesa EGL is installed; offscreen rendering works with MUJOCO_GL=egl"
    exit 0
fi
if command -v apt-get >/dev/null 2>&1; then
    apt-get update
    apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri
else
    echo "install Mesa's EGL (libEGL_mesa) with your package manager" >&2
    exit 1
fi
