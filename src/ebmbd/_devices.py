"""CPU set-up: one JAX device per core (at ``import ebmbd``, before JAX's backend starts),
and the XLA CPU compiler options the solver compiles its loop with."""

import contextlib
import functools
import os


def configure_cpu_devices() -> None:
    """Ask JAX for one CPU device per core, so ``solve_batch`` can use every core.

    XLA's CPU runtime spreads only parts of one computation over the cores; with
    several host devices a batch of seeds is sharded across them (see
    ``ebmbd.solver.batch_devices``), which keeps every core busy
    (``benchmarks/cpu_use.py`` measures both).
    Set ``EBMBD_CPU_DEVICES=1`` to opt out, or any count to override. Nothing is
    changed if JAX's backend is already initialised or the device count was set
    through ``XLA_FLAGS``.
    """
    import jax

    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    count = _device_count()
    if count is None:  # a bad setting: reported by check_environment() before any solve
        return
    # RuntimeError: the backend is already initialised; AttributeError: an older JAX
    with contextlib.suppress(RuntimeError, AttributeError):
        jax.config.update("jax_num_cpu_devices", count)


def _device_count() -> int | None:
    """The CPU device count asked for: ``EBMBD_CPU_DEVICES`` or the core count; None if the setting is bad."""
    wanted = os.environ.get("EBMBD_CPU_DEVICES")
    if not wanted:
        return os.cpu_count() or 1
    try:
        count = int(wanted)
    except ValueError:
        return None
    return count if count >= 1 else None


def check_environment() -> None:
    """Raise a one-line ValueError if ``EBMBD_CPU_DEVICES`` is set to anything but a positive integer.

    Importing ``ebmbd`` never fails on it (so the CLI can report it in one line); the solver
    and the CLI call this before doing any work.
    """
    wanted = os.environ.get("EBMBD_CPU_DEVICES")
    if wanted and _device_count() is None:
        raise ValueError(
            f"EBMBD_CPU_DEVICES must be a positive integer (CPU devices to use), got {wanted!r}; "
            "unset it to use one device per core"
        )


@functools.cache
def _has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx512f" in line for line in f)
    except OSError:
        return False


# XLA emits 256-bit vectors by default; on AVX-512 CPUs 512-bit ones run this library's
# elementwise kernels faster (benchmarks/table1_speed.py: 0.060 -> 0.053 s per Table I
# trajectory; the generic scan evaluator 0.134 -> 0.129 s).
AVX512_OPTIONS = {"xla_cpu_prefer_vector_width": 512}


def compiler_options(problem=None) -> dict:
    """XLA compiler options the solver compiles with (``EBMBD_XLA_FLAGS=0`` turns them off).

    On a CPU: :data:`AVX512_OPTIONS` where the CPU has AVX-512, then the problem's own
    ``compiler_options`` attribute, if it has one (evaluators that XLA compiles better with
    other settings declare them there). They change no formula, but float32 sums may
    associate differently, so results agree with runs without them to rounding only.
    They apply to the solver's compiled loop only, never to the user's own JAX code.
    """
    setting = os.environ.get("EBMBD_XLA_FLAGS", "1")
    if setting not in ("0", "1"):
        raise ValueError(f"EBMBD_XLA_FLAGS must be 0 or 1, got {setting!r}")
    import jax

    if setting == "0" or jax.default_backend() != "cpu":
        return {}
    options = dict(AVX512_OPTIONS) if _has_avx512() else {}
    options.update(getattr(problem, "compiler_options", None) or {})
    return options


configure_cpu_devices()
