"""CPU set-up done at ``import ebmbd``, before JAX's backend starts: one device per core,
and two XLA CPU code-generation flags that this library's kernels run faster with."""

import contextlib
import os


def configure_cpu_devices() -> None:
    """Ask JAX for one CPU device per core, so ``solve_batch`` can use every core.

    XLA runs each CPU computation on a single thread; with several host devices
    a batch of seeds is sharded across them (see ``ebmbd.solver.batch_devices``).
    Set ``EBMBD_CPU_DEVICES=1`` to opt out, or any count to override. Nothing is
    changed if JAX's backend is already initialised or the device count was set
    through ``XLA_FLAGS``.
    """
    import jax

    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    wanted = os.environ.get("EBMBD_CPU_DEVICES")
    try:
        count = int(wanted) if wanted else (os.cpu_count() or 1)
    except ValueError:
        raise ValueError(f"EBMBD_CPU_DEVICES must be an integer, got {wanted!r}") from None
    if count < 1:
        raise ValueError(f"EBMBD_CPU_DEVICES must be >= 1, got {count}")
    # RuntimeError: the backend is already initialised; AttributeError: an older JAX
    with contextlib.suppress(RuntimeError, AttributeError):
        jax.config.update("jax_num_cpu_devices", count)


# Measured on this project's 2-core AVX-512 machine (benchmarks/run.py, benchmarks/uvms_rollout.py):
# the Table I batch 0.056 -> 0.047 s per trajectory, the UVMS clearance g 44 -> 31 ms per 700 x 101
# states. Neither flag changes what is computed, only how XLA vectorises it (float32 sums may
# associate differently, so results agree to rounding, not bit for bit).
XLA_CPU_FLAGS = {
    # YNNPACK fusions take reductions and small matmuls out of XLA's own loop fusions, which
    # then write their inputs to memory first; our kernels are elementwise chains ending in them.
    "xla_cpu_experimental_ynn_fusion_type": "",
}
AVX512_FLAGS = {"xla_cpu_prefer_vector_width": "512"}  # XLA emits 256-bit vectors by default


def _has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx512f" in line for line in f)
    except OSError:
        return False


def xla_cpu_flags() -> dict:
    """The XLA CPU flags ``ebmbd`` adds at import (``EBMBD_XLA_FLAGS=0`` turns this off)."""
    flags = dict(XLA_CPU_FLAGS)
    if _has_avx512():
        flags.update(AVX512_FLAGS)
    return flags


def configure_xla_flags() -> None:
    """Append :func:`xla_cpu_flags` to ``XLA_FLAGS`` unless the user set them or opted out.

    XLA reads ``XLA_FLAGS`` once, when JAX's backend starts, so this only takes effect if
    ``ebmbd`` is imported before any JAX computation ran. Flags already present in
    ``XLA_FLAGS`` are left as the user set them.
    """
    import jax._src.xla_bridge as xla_bridge

    setting = os.environ.get("EBMBD_XLA_FLAGS", "1")
    if setting not in ("0", "1"):
        raise ValueError(f"EBMBD_XLA_FLAGS must be 0 or 1, got {setting!r}")
    if setting == "0" or xla_bridge.backends_are_initialized():
        return
    current = os.environ.get("XLA_FLAGS", "")
    extra = [f"--{k}={v}" for k, v in xla_cpu_flags().items() if k not in current]
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([current, *extra]).strip()


configure_xla_flags()
configure_cpu_devices()
