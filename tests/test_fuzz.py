"""Fuzzing the public API: random argument types and values for every public constructor and
for ``solve``. Each call either returns a valid object / result, or raises ValueError or
TypeError with a message; never another exception, never a raw failure deep inside JAX."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ebmbd
from ebmbd.methods.nlp import DirectNLP

WORDS = ["min", "sum", "iterate", "lowest-cost", "threefry", "hash", "infinite", "penalty", "posterior"]
WORDS += ["algorithm", "exact", "straight", "eb-mbd", "single_integrator", "", "0.5", "nan"]

VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e39, -1e39, 1e-300, 0.0, -0.0, 0.5, 0.9, 2, 3, 100, 2**40]),
    st.sampled_from(WORDS),
    st.text(max_size=4),
    st.complex_numbers(max_magnitude=10, allow_nan=False),
    st.lists(st.floats(-5, 5), max_size=3),
    st.lists(st.floats(-5, 5), min_size=1, max_size=3).map(np.array),
    st.floats(-5, 5).map(lambda v: jnp.asarray(v, jnp.float32)),
    st.floats(-5, 5).map(np.float32),
    st.integers(1, 8).map(np.int64),
)

CONSTRUCTORS = [
    ebmbd.EmergingBarrier,
    ebmbd.AdaptiveBarrier,
    ebmbd.MBD,
    ebmbd.EBMBD,
    ebmbd.MPPI,
    ebmbd.CEM,
    ebmbd.ProjectedMBD,
    ebmbd.DPCCMBD,
    DirectNLP,
]


def _check_error(e: BaseException) -> None:
    assert isinstance(e, ValueError | TypeError), f"{type(e).__name__}: {e}"
    assert str(e).strip(), f"{type(e).__name__} without a message"


def _kwargs(cls):
    names = [f.name for f in dataclasses.fields(cls)]
    values = st.one_of(VALUES, st.sampled_from([ebmbd.EmergingBarrier(), ebmbd.AdaptiveBarrier()]))
    return st.dictionaries(st.sampled_from(names), values, max_size=3)


FUZZ = settings(
    max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)


@pytest.mark.parametrize("cls", CONSTRUCTORS, ids=lambda c: c.__name__)
def test_method_and_barrier_constructors(cls):
    @FUZZ
    @given(_kwargs(cls))
    def run(kwargs):
        try:
            obj = cls(**kwargs)
        except Exception as e:  # noqa: BLE001 - the point is which exceptions come out
            _check_error(e)
            return
        assert isinstance(obj, cls)
        hash(obj)  # usable as the solver's cache key
        for f in dataclasses.fields(obj):  # whatever was accepted is a valid value
            v = getattr(obj, f.name)
            if isinstance(v, float):
                assert not math.isinf(v) or f.name in ("max_cpu_time",), (f.name, v)

    run()


def _dyn(x, u):
    return x + u


FUNCTIONS = st.sampled_from(
    [
        _dyn,
        lambda x, u: (x + u) > 0,
        lambda x, u: (x + u).astype(jnp.int32),
        lambda x, u: x + u + 0j,
        lambda x, u: jnp.zeros(7),
        lambda x, u: 1 / 0,
        "not a function",
        None,
    ]
)
SCALARS = st.sampled_from(
    [
        lambda *a: jnp.sum(a[0] ** 2),
        lambda *a: jnp.sum(a[0]) > 0,
        lambda *a: jnp.int32(3),
        lambda *a: jnp.sum(a[0]) + 1j,
        lambda *a: jnp.ones(3),
        None,
        3.0,
    ]
)


def _traj_kwargs():
    return st.fixed_dictionaries(
        {},
        optional={
            "dynamics": FUNCTIONS,
            "stage_cost": SCALARS,
            "terminal_cost": SCALARS,
            "constraint": SCALARS,
            "x0": VALUES,
            "horizon": VALUES,
            "action_dim": VALUES,
            "action_scale": VALUES,
            "trajectory_cost": SCALARS,
        },
    )


def _traj_base():
    return dict(
        dynamics=_dyn,
        stage_cost=lambda x, u: jnp.sum(u**2),
        terminal_cost=lambda x: jnp.sum(x**2),
        constraint=lambda x: 1.0 - x[0],
        x0=np.zeros(2),
        horizon=3,
        action_dim=2,
    )


@FUZZ
@given(_traj_kwargs())
def test_trajectory_problem_constructor(over):
    try:
        p = ebmbd.TrajectoryProblem(**{**_traj_base(), **over})
    except Exception as e:  # noqa: BLE001
        _check_error(e)
        return
    assert p.x0.ndim == 1 and np.all(np.isfinite(np.asarray(p.x0)))
    assert np.all(np.asarray(p.action_scale) > 0)


@FUZZ
@given(st.fixed_dictionaries({}, optional={"cost": SCALARS, "constraint": SCALARS, "dim": VALUES}))
def test_problem_constructor(over):
    try:
        p = ebmbd.Problem(**{"cost": lambda x: jnp.sum(x**2), "constraint": None, "dim": 2, **over})
    except Exception as e:  # noqa: BLE001
        _check_error(e)
        return
    assert p.dim > 0


PROBLEMS = {
    "traj": ebmbd.TrajectoryProblem(**_traj_base()),
    "vector": ebmbd.Problem(cost=lambda x: jnp.sum((x - 2.0) ** 2), constraint=lambda x: 1.0 - x[0], dim=2),
    "free": ebmbd.Problem(cost=lambda x: jnp.sum((x - 2.0) ** 2), constraint=None, dim=2),
}
METHODS = {
    "mbd": ebmbd.MBD(num_samples=8, num_steps=3),
    "eb-mbd": ebmbd.EBMBD(num_samples=8, num_steps=3),
    "adaptive": ebmbd.EBMBD(num_samples=8, num_steps=3, barrier=ebmbd.AdaptiveBarrier()),
}


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.one_of(st.sampled_from(sorted(PROBLEMS)), VALUES),
    st.one_of(st.sampled_from(sorted(METHODS)), VALUES),
    st.one_of(st.integers(0, 2**32 - 1), VALUES),
)
def test_solve(problem, method, seed):
    problem = PROBLEMS.get(problem, problem) if isinstance(problem, str) else problem
    method = METHODS.get(method, method) if isinstance(method, str) else method
    try:
        r = ebmbd.solve(problem, method, seed=seed)
    except Exception as e:  # noqa: BLE001
        _check_error(e)
        return
    assert isinstance(r, ebmbd.SolveResult)
    assert isinstance(r.message, str) and r.message
    if bool(r.feasible):
        assert float(r.margin) >= 0 and math.isfinite(float(r.cost))
    else:
        assert not (float(r.margin) >= 0 and math.isfinite(float(r.cost))), r.message
