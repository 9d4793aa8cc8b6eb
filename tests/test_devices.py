"""The XLA compiler options the solver compiles with (``ebmbd._devices.compiler_options``)."""

import jax
import numpy as np
import pytest

import ebmbd
from ebmbd import _devices
from ebmbd.envs import obstacles2d


class _WithOptions:
    compiler_options = {"xla_cpu_experimental_ynn_fusion_type": ""}


def test_problem_options_are_added_to_the_cpu_defaults(monkeypatch):
    monkeypatch.delenv("EBMBD_XLA_FLAGS", raising=False)
    monkeypatch.setattr(_devices, "_has_avx512", lambda: True)
    assert _devices.compiler_options() == {"xla_cpu_prefer_vector_width": 512}
    assert _devices.compiler_options(_WithOptions()) == {
        "xla_cpu_prefer_vector_width": 512,
        "xla_cpu_experimental_ynn_fusion_type": "",
    }
    monkeypatch.setattr(_devices, "_has_avx512", lambda: False)
    assert _devices.compiler_options(_WithOptions()) == _WithOptions.compiler_options
    assert _devices.compiler_options(object()) == {}


def test_opt_out_and_bad_setting(monkeypatch):
    monkeypatch.setenv("EBMBD_XLA_FLAGS", "0")
    assert _devices.compiler_options(_WithOptions()) == {}
    monkeypatch.setenv("EBMBD_XLA_FLAGS", "yes")
    with pytest.raises(ValueError, match="EBMBD_XLA_FLAGS must be 0 or 1"):
        _devices.compiler_options()


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="the options are for XLA's CPU compiler")
def test_options_change_rounding_only():
    """The solver compiled with and without the options agrees on a small 2D batch."""
    problem = obstacles2d.problem(horizon=12)
    method = ebmbd.EBMBD(num_samples=16, num_steps=4)
    assert _devices.compiler_options(problem)  # the closed-form 2D evaluator declares options
    with_options = ebmbd.solve_batch(problem, method, seeds=range(3))
    ebmbd.solver._CACHE.clear()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("EBMBD_XLA_FLAGS", "0")
        without = ebmbd.solve_batch(problem, method, seeds=range(3))
    ebmbd.solver._CACHE.clear()
    np.testing.assert_allclose(with_options.cost, without.cost, rtol=1e-4)
