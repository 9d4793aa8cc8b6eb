"""How the solver uses the devices: XLA compiler options (``ebmbd._devices``) and seed chunks."""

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


@pytest.mark.parametrize("samples", [16, 175, 350, 700, 1400])
@pytest.mark.parametrize("per_device", [1, 2, 5, 13, 25, 50])
def test_seed_chunks_hold_the_cache_budget_and_pad_little(samples, per_device):
    problem = obstacles2d.problem()
    method = ebmbd.EBMBD(num_samples=samples, num_steps=10)
    chunks, chunk = ebmbd.solver.seed_chunks(problem, method, per_device, "cpu", False)
    seed_bytes = samples * 70 * 2 * 4
    assert chunks * chunk >= per_device
    assert chunks * chunk - per_device <= per_device // 10
    if per_device * seed_bytes <= 4 * ebmbd.solver.CPU_CHUNK_BYTES:
        assert (chunks, chunk) == (1, per_device)  # small batches run as one vmap
    else:  # the largest chunk within the budget is taken when it pads nothing
        assert chunk == 1 or chunk * seed_bytes <= ebmbd.solver.CPU_CHUNK_BYTES
        limit = max(1, min(per_device, ebmbd.solver.CPU_CHUNK_BYTES // seed_bytes))
        assert chunks > 1 or limit == per_device
        if per_device % limit == 0:
            assert chunk == limit
    # GPUs and host callbacks get the whole batch at once
    assert ebmbd.solver.seed_chunks(problem, method, per_device, "gpu", False) == (1, per_device)
    assert ebmbd.solver.seed_chunks(problem, method, per_device, "cpu", True) == (1, per_device)


def test_chunked_batch_solves_every_seed_as_one_vmap_does(monkeypatch):
    """Chunks of seeds, with padding, give each seed the plan of the unchunked batch."""
    problem = obstacles2d.problem(horizon=12)
    method = ebmbd.EBMBD(num_samples=16, num_steps=4)
    seeds = [3, 1, 4, 1, 5, 9, 2, 6, 5, 3, 5, 8, 9, 7, 9, 3, 2, 38, 4, 6, 26]  # repeats; padded chunks
    devices = len(ebmbd.solver.batch_devices(problem, method, False))
    per_device = -(-len(seeds) // devices)
    seed_bytes = 16 * 12 * 2 * np.dtype(np.float32).itemsize
    ebmbd.solver.clear_cache()
    monkeypatch.setattr(ebmbd.solver, "CPU_CHUNK_BYTES", 2 * seed_bytes)  # chunks of 2 seeds
    chunks, chunk = ebmbd.solver.seed_chunks(problem, method, per_device, jax.devices()[0].platform, False)
    if jax.default_backend() == "cpu":
        assert chunks > 1 and chunk == 2 and chunks * chunk > per_device  # padded
    chunked = ebmbd.solve_batch(problem, method, seeds=seeds)
    ebmbd.solver.clear_cache()
    monkeypatch.setattr(ebmbd.solver, "CPU_CHUNK_BYTES", 1 << 62)
    whole = ebmbd.solve_batch(problem, method, seeds=seeds)
    ebmbd.solver.clear_cache()
    assert chunked.cost.shape == whole.cost.shape == (len(seeds),)
    np.testing.assert_array_equal(chunked.status, whole.status)
    np.testing.assert_allclose(chunked.cost, whole.cost, rtol=1e-5)
    np.testing.assert_allclose(chunked.actions, whole.actions, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(chunked.cost[1], chunked.cost[3], rtol=1e-6)  # seed 1 twice
    np.testing.assert_allclose(chunked.cost[4], chunked.cost[10], rtol=1e-6)  # seed 5 twice
    single = ebmbd.solve(problem, method, seed=9)
    np.testing.assert_allclose(chunked.cost[5], single.cost, rtol=1e-5)
