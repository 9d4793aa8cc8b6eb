"""Bad input that used to get through or get a raw message: one clear error naming the argument
and the fix, raised where the value enters, before anything compiles."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import point_problem

import ebmbd
from ebmbd import cli


@pytest.fixture
def no_compile(monkeypatch):
    """Fail the test if anything reaches ``jax.jit``: validation must come first."""

    def refuse(*a, **k):
        raise AssertionError("a bad input reached jax.jit")

    monkeypatch.setattr(jax, "jit", refuse)


def _ok(x):
    return 1.0 - x[0]


# -- x0 -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "x0, exc, msg",
    [
        ([1e39, 0.0], ValueError, r"x0 overflows float32 .*rescale the state, or enable jax_enable_x64"),
        (np.array([1 + 2j, 0.0]), TypeError, r"x0 must be real, got complex values"),
        (["a", "b"], TypeError, r"x0 must be a 1-D vector of real numbers, got dtype <U1"),
        ("00", TypeError, r"x0 must be a 1-D vector of real numbers"),
        ([[0.0], [0.0, 1.0]], TypeError, r"x0 must be a 1-D vector of real numbers, got list"),
        ([True, False], TypeError, r"x0 must be a 1-D vector of real numbers, got dtype bool"),
    ],
)
def test_bad_x0(no_compile, x0, exc, msg):
    with pytest.raises(exc, match=msg):
        point_problem(_ok, x0=x0)


# -- output dtypes of user functions ------------------------------------------------------------------


@pytest.mark.parametrize(
    "over, msg",
    [
        (
            dict(dynamics=lambda x, u: (x + u).astype(jnp.int32)),
            r"dynamics must return floating-point states, got int32",
        ),
        (dict(dynamics=lambda x, u: (x + u) > 0), r"dynamics must return floating-point states, got bool"),
        (
            dict(stage_cost=lambda x, u: jnp.sum(u**2) + 1j),
            r"stage_cost must return a real scalar, got complex64",
        ),
        (dict(terminal_cost=lambda x: jnp.sum(x) > 0), r"terminal_cost must return a real scalar, got bool"),
        (dict(constraint=lambda x: x[0] + 0j), r"constraint must return real margins .* got complex64"),
    ],
)
def test_bad_output_dtypes_name_the_function(no_compile, over, msg):
    with pytest.raises(TypeError, match=msg):
        point_problem(**{"constraint": _ok, **over})


def test_float16_dynamics_and_integer_costs_are_converted_and_solve():
    problem = point_problem(
        _ok,
        horizon=4,
        dynamics=lambda x, u: (x + u).astype(jnp.float16),
        terminal_cost=lambda x: jnp.int32(3),
    )
    r = ebmbd.solve(problem, ebmbd.MBD(num_samples=8, num_steps=3))
    assert r.states.dtype == np.float32 and np.isfinite(r.cost)


def test_complex_cost_of_a_vector_problem_is_rejected(no_compile):
    with pytest.raises(TypeError, match=r"cost must return a real scalar, got complex64"):
        ebmbd.Problem(cost=lambda x: jnp.sum(x) + 1j, constraint=None, dim=2)


def test_checks_trace_in_float64_under_x64():
    """Under jax_enable_x64 the functions are traced with float64 inputs, as the solver will call them."""
    code = (
        "import jax, jax.numpy as jnp, numpy as np, ebmbd\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "seen = []\n"
        "def dyn(x, u):\n"
        "    seen.append(x.dtype)\n"
        "    return x + u\n"
        "p = ebmbd.TrajectoryProblem(dynamics=dyn, stage_cost=lambda x, u: jnp.sum(u**2),\n"
        "    terminal_cost=lambda x: jnp.sum(x**2), constraint=None, x0=[1e39, 0.0],\n"
        "    horizon=3, action_dim=2)\n"
        "assert p.x0.dtype == jnp.float64 and set(seen) == {jnp.dtype('float64')}, seen\n"
        "print('ok')\n"
    )
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(Path(ebmbd.__file__).parents[1]))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


# -- action_scale ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "scale, exc, msg",
    [
        (np.ones(3), ValueError, r"action_scale must be a scalar or have shape \(2,\) \(one per action\)"),
        ("5", TypeError, r"action_scale must be a positive number .* got str '5'"),
        (1e-300, ValueError, r"action_scale must be a positive number, finite and invertible in float32"),
        (1e39, ValueError, r"action_scale must be a positive number, finite and invertible in float32"),
        (-1.0, ValueError, r"action_scale must be a positive number"),
        (True, TypeError, r"action_scale must be a positive number"),
    ],
)
def test_bad_action_scale(no_compile, scale, exc, msg):
    with pytest.raises(exc, match=msg):
        point_problem(_ok, action_scale=scale)


def test_per_action_scale_vector_is_accepted():
    p = point_problem(_ok, horizon=3, action_scale=np.array([5.0, 2.0]))
    np.testing.assert_allclose(p.actions(jnp.ones((3, 2))), np.tile([0.2, 0.5], (3, 1)))


# -- barrier parameters ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cls, kw, exc, msg",
    [
        (
            ebmbd.EmergingBarrier,
            dict(c_max=float("inf")),
            ValueError,
            r"EmergingBarrier: c_max must be finite",
        ),
        (ebmbd.EmergingBarrier, dict(c_max=1e39), ValueError, r"c_max must be finite \(at most 3.4e38"),
        (ebmbd.EmergingBarrier, dict(mu=float("inf")), ValueError, r"mu must be finite"),
        (ebmbd.EmergingBarrier, dict(c_max="0.8"), TypeError, r"c_max must be a real number, got str '0.8'"),
        (ebmbd.EmergingBarrier, dict(kappa=jnp.array(0.3)), TypeError, r"kappa must be a real number"),
        (ebmbd.EmergingBarrier, dict(mu_final="1"), TypeError, r"mu_final must be a real number"),
        (ebmbd.AdaptiveBarrier, dict(mu=float("inf")), ValueError, r"AdaptiveBarrier: mu must be finite"),
        (ebmbd.AdaptiveBarrier, dict(target_alive="0.5"), TypeError, r"target_alive must be a real number"),
    ],
)
def test_bad_barrier_parameters(cls, kw, exc, msg):
    with pytest.raises(exc, match=msg):
        cls(**kw)


def test_barrier_none_final_hardness_is_still_allowed():
    assert ebmbd.EmergingBarrier(mu_final=None).mu_final is None


# -- method hyperparameters -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cls, kw, exc, msg",
    [
        (ebmbd.MBD, dict(temperature="0.01"), TypeError, r"temperature must be a .*number, got str '0.01'"),
        (ebmbd.CEM, dict(init_std="1.0"), TypeError, r"init_std must be a .*number, got str '1.0'"),
        (
            ebmbd.MBD,
            dict(temperature=jnp.array(0.01)),
            TypeError,
            r"temperature must be a .*number, got ArrayImpl",
        ),
        (
            ebmbd.MBD,
            dict(temperature=np.array([0.01])),
            TypeError,
            r"temperature must be a .*number, got ndarray",
        ),
        (ebmbd.MBD, dict(beta_start="1e-4"), TypeError, r"beta_start must be a real number"),
        (ebmbd.MPPI, dict(noise_std=1e39), ValueError, r"noise_std = 1e\+39 overflows float32"),
        (
            ebmbd.MBD,
            dict(temperature=1e-300),
            ValueError,
            r"temperature must be a positive finite number, got 1e-300 \(between",
        ),
        (ebmbd.MBD, dict(num_samples="5"), ValueError, r"num_samples must be a positive integer, got '5'"),
    ],
)
def test_bad_hyperparameters(cls, kw, exc, msg):
    with pytest.raises(exc, match=msg):
        cls(**kw)


def test_numpy_scalars_are_fine():
    assert ebmbd.MBD(temperature=np.float32(0.01), num_samples=np.int64(8)).num_samples == 8


def test_abstract_barrier_and_method_say_so():
    with pytest.raises(TypeError, match=r"ebmbd.Barrier is the abstract base; use ebmbd.EmergingBarrier"):
        ebmbd.EBMBD(barrier=ebmbd.Barrier())
    with pytest.raises(
        TypeError, match=r"ebmbd.Method is the abstract base and init, sample, update, iterate"
    ):
        ebmbd.Method()

    class NoSchedule(ebmbd.Barrier):
        pass

    with pytest.raises(TypeError, match="NoSchedule defines no schedule"):
        NoSchedule()


def test_solve_batch_with_an_integer_for_seeds(no_compile):
    with pytest.raises(TypeError, match=r"seeds must be an iterable of integers such as range\(3\)"):
        ebmbd.solve_batch(point_problem(_ok), ebmbd.MBD(), seeds=3)
    with pytest.raises(TypeError, match=r"seeds must be an iterable"):
        ebmbd.solve_batch(point_problem(_ok), ebmbd.MBD(), seeds="012")


# -- command line -----------------------------------------------------------------------------------


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_solve_plot_path_is_checked_before_the_solve(tmp_path, capsys, monkeypatch):
    def no_solve(*a, **k):
        raise AssertionError("the solve ran before --plot was checked")

    monkeypatch.setattr(ebmbd, "solve", no_solve)
    base = ["solve", "obstacles2d", "--samples", "4", "--steps", "2", "--plot"]
    assert cli.main([*base, str(tmp_path / "missing" / "p.png")]) == 2
    assert "does not exist; create it first" in _one_line(capsys)
    assert cli.main([*base, str(tmp_path / "p.txt")]) == 2
    assert "--plot must name a .png file" in _one_line(capsys)
    existing = tmp_path / "old.png"
    existing.write_bytes(b"mine")
    assert cli.main([*base, str(existing)]) == 2
    assert "exists; pass --force to overwrite it" in _one_line(capsys)
    assert existing.read_bytes() == b"mine"


def test_bad_cpu_device_count_is_one_line():
    env = dict(os.environ, EBMBD_CPU_DEVICES="abc", JAX_PLATFORMS="cpu")
    env["PYTHONPATH"] = str(Path(ebmbd.__file__).parents[1])
    r = subprocess.run([sys.executable, "-m", "ebmbd.cli", "list"], capture_output=True, text=True, env=env)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "ebmbd: error: EBMBD_CPU_DEVICES must be a positive integer (CPU devices to use), got 'abc'; "
        "unset it to use one device per core"
    ]


def test_bad_cpu_device_count_stops_a_library_solve(monkeypatch, no_compile):
    monkeypatch.setenv("EBMBD_CPU_DEVICES", "0")
    with pytest.raises(ValueError, match="EBMBD_CPU_DEVICES must be a positive integer"):
        ebmbd.solve(point_problem(_ok), ebmbd.MBD())
