"""One JAX CPU device per core, configured at ``import ebmbd`` (before JAX's backend starts)."""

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


configure_cpu_devices()
