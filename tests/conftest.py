import os

# Tests run on the CPU; keep XLA from grabbing every core's thread pool per process.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# The tests run small problems, where XLA's compile time dominates: compile with LLVM's cheap
# passes and XLA's classic elemental emitters (about 5x faster compiles). This changes no formula
# (float32 results may differ from an optimised build by rounding, which no test depends on);
# users' runs keep XLA's default optimisation. EBMBD_TEST_FULL_OPT=1 runs the tests without it.
if os.environ.get("EBMBD_TEST_FULL_OPT") != "1":
    _fast = (
        "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
        " --xla_cpu_use_fusion_emitters=false"
    )
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_fast}".strip()
