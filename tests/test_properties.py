"""Property-based tests (hypothesis) over random problems: honest feasibility, determinism, dtypes.

Every reported ``feasible``/``margin``/``cost`` is recomputed from the returned decision with an
independent NumPy (float64) implementation of the dynamics, costs and constraints, never with
the library's own JAX code.

Example counts: the default profile is small and derandomised (a fixed, reproducible set of
examples, cheap enough for every test run). ``EBMBD_HYPOTHESIS_PROFILE=long`` runs many more
random examples::

    EBMBD_HYPOTHESIS_PROFILE=long pytest tests/test_properties.py

This file doubles as the worker for the cross-process tests:
``python tests/test_properties.py worker SEED OUT.npz`` solves a batch of random problems built
from SEED and saves the results.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import ebmbd
from ebmbd.envs import obstacles2d
from ebmbd.methods.mbd import masked_softmax

PROFILE = os.environ.get("EBMBD_HYPOTHESIS_PROFILE", "default")
LONG = PROFILE == "long"
if PROFILE not in ("default", "long"):
    raise ValueError(f"EBMBD_HYPOTHESIS_PROFILE must be 'default' or 'long', got {PROFILE!r}")


def examples(default: int, long: int) -> settings:
    """Hypothesis settings: ``default`` examples (derandomised) or ``long`` random ones."""
    return settings(
        max_examples=long if LONG else default,
        derandomize=not LONG,
        deadline=None,
        database=None if not LONG else settings.default.database,
        # the default profile reports the failing example as found: shrinking recompiles per try
        phases=list(Phase) if LONG else [Phase.explicit, Phase.generate],
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        print_blob=True,
    )


# Tolerance of the float32 solve against the float64 NumPy recomputation (short horizons).
TOL = 1e-4


# ---- independent NumPy models
def np_obstacles(decision, circles, start, target, action_scale=5.0, step=0.3):
    """The 2D task in float64 NumPy: (actions, states, cost, g)."""
    u = np.asarray(decision, np.float64) / action_scale
    x = [np.asarray(start, np.float64)]
    for ut in u:
        n = np.linalg.norm(ut)
        move = 0.0 if n == 0 else step / (1.0 + np.exp(-0.1 * n)) * ut / n
        x.append(x[-1] + move)
    xs = np.array(x)
    tgt = np.asarray(target, np.float64)
    cost = sum(np.linalg.norm(xs[t + 1] - tgt) + 0.1 * np.linalg.norm(u[t]) for t in range(len(u) - 1))
    cost += 20.0 * np.linalg.norm(xs[-1] - tgt)
    c = np.asarray(circles, np.float64)
    d = np.sqrt((xs[:, None, 0] - c[None, :, 0]) ** 2 + (xs[:, None, 1] - c[None, :, 1]) ** 2) - c[None, :, 2]
    return u, xs, float(cost), float(d.min())


def assert_honest(feasible, margin, cost, g_true, cost_true, scale=1.0, what=""):
    """``feasible`` agrees with the recomputed g (up to float32 rounding); margin and cost match."""
    tol = TOL * scale
    feasible = bool(feasible)
    if feasible:
        assert g_true >= -tol, f"{what}: reported feasible but the recomputed g is {g_true}"
        assert np.isfinite(cost_true), what
    elif np.isfinite(cost_true):
        assert g_true <= tol, f"{what}: reported infeasible but the recomputed g is {g_true}"
    assert abs(float(margin) - g_true) <= tol, f"{what}: margin {margin} vs recomputed {g_true}"
    assert float(cost) == pytest.approx(cost_true, rel=1e-4, abs=1e-4 * scale), what


# ---- strategies
coord = st.floats(-4.0, 6.0, allow_nan=False, width=32)
circle = st.tuples(coord, coord, st.floats(0.25, 1.5, width=32))
point = st.tuples(coord, coord)


@st.composite
def methods(draw, num_samples=12, num_steps=6, projection=True):
    """Any registered method, tiny, with settings chosen to make the weighted mean land in obstacles."""
    names = sorted(ebmbd.REGISTRY) if projection else ["mbd", "eb-mbd", "mppi", "cem"]
    names = [n for n in names if n in ebmbd.REGISTRY]
    name = draw(st.sampled_from(names))
    kw = dict(num_samples=num_samples, num_steps=num_steps)
    kw["fallback_window"] = draw(st.sampled_from([0.1, 0.5, 1.0]))
    if name in ("mbd", "eb-mbd", "projected-mbd", "dpcc-mbd"):
        kw["temperature"] = draw(st.sampled_from([0.01, 0.3, 5.0]))
    if name == "eb-mbd":
        kw["barrier"] = ebmbd.EmergingBarrier(
            c_max=draw(st.floats(0.0, 3.0)), kappa=draw(st.floats(0.1, 3.0)), mu=draw(st.floats(0.0, 2.0))
        )
    if name in ("projected-mbd", "dpcc-mbd"):
        kw["max_iter"] = 5
    return name, ebmbd.get_method(name, **kw)


# ---- 1. non-convex maps: never a false "feasible"
@examples(default=5, long=80)
@given(
    circles=st.lists(circle, min_size=1, max_size=12),
    start=point,
    target=point,
    horizon=st.integers(2, 8),
    method=methods(),
)
@pytest.mark.slow
def test_feasible_is_honest_on_random_circle_fields(circles, start, target, horizon, method):
    name, m = method
    p = obstacles2d.problem(circles=circles, start=start, target=target, horizon=horizon)
    batch = ebmbd.solve_batch(p, m, seeds=[0, 1, 2])
    results = [batch[i] for i in range(3)]
    for j, r in enumerate(results):
        u, xs, cost, g = np_obstacles(r.decision, circles, start, target)
        what = f"{name} result {j}"
        assert_honest(r.feasible, r.margin, r.cost, g, cost, scale=1.0 + abs(cost), what=what)
        np.testing.assert_allclose(r.actions, u, rtol=1e-6, atol=1e-7, err_msg=what)
        np.testing.assert_allclose(r.states, xs, atol=TOL, err_msg=what)
        assert np.all(np.isfinite(r.decision)), what
        assert bool(r.feasible) == (r.status in (0, 1)), what
        assert ("infeasible" in r.message) == (not r.feasible), what


@examples(default=3, long=30)
@given(
    circles=st.lists(circle, min_size=1, max_size=8),
    start=point,
    target=point,
    horizon=st.integers(2, 8),
    dynamics=st.sampled_from(["exact", "single_integrator"]),
)
def test_direct_nlp_feasible_is_honest_on_random_circle_fields(circles, start, target, horizon, dynamics):
    """The other public solver, ``solve_direct`` (IPOPT), on the same random non-convex maps."""
    pytest.importorskip("casadi")
    p = obstacles2d.problem(circles=circles, start=start, target=target, horizon=horizon)
    r = ebmbd.solve_direct(p, ebmbd.DirectNLP(dynamics=dynamics, max_iter=30, max_cpu_time=5.0), seed=0)
    if not np.all(np.isfinite(r.decision)):
        assert not r.feasible
        return
    u, xs, cost, g = np_obstacles(r.decision, circles, start, target)
    assert_honest(r.feasible, r.margin, r.cost, g, cost, scale=1.0 + abs(cost), what=f"direct-nlp {dynamics}")
    np.testing.assert_allclose(r.states, xs, atol=TOL)


def test_the_attack_map_really_makes_the_mean_infeasible():
    """Minimise ‖x‖² on a map of circles with one centred on the optimum's pull.

    The feasible samples surround the central circle, so their weighted mean falls inside it:
    the final iterate is infeasible, and the solver must fall back to a truly feasible sample
    or say ``feasible=False``. The attack must actually happen (some infeasible iterates).
    """
    circles = np.array([(0.0, 0.0, 1.0), (2.0, 0.0, 0.5), (-1.5, 1.5, 0.5), (0.5, -2.0, 0.7)])
    cj = jnp.asarray(circles, jnp.float32)

    def g(x):
        return jnp.min(jnp.sqrt((x[0] - cj[:, 0]) ** 2 + (x[1] - cj[:, 1]) ** 2) - cj[:, 2])

    p = ebmbd.Problem(cost=lambda x: jnp.sum(x**2), constraint=g, dim=2)
    hit = 0
    for m in (
        ebmbd.MBD(num_samples=128, num_steps=30, temperature=1.0),
        ebmbd.EBMBD(
            num_samples=128, num_steps=30, temperature=1.0, barrier=ebmbd.EmergingBarrier(2.0, 1.0, 0.5)
        ),
    ):
        res = ebmbd.solve_batch(p, m, seeds=range(16))
        for i in range(16):
            x = np.asarray(res.x[i], np.float64)
            d = np.sqrt((x[0] - circles[:, 0]) ** 2 + (x[1] - circles[:, 1]) ** 2) - circles[:, 2]
            assert_honest(
                res.feasible[i], res.margin[i], res.cost[i], float(d.min()), float(x @ x), what=str(i)
            )
            if not res.iterate_feasible[i]:
                assert res.status[i] in (1, 2)
        hit += int((~res.iterate_feasible).sum())
    assert hit > 0, "the attack should push some iterates into the central circle"


# ---- 2. random quadratic costs, random linear constraints
@st.composite
def quadratic_problems(draw):
    dim = draw(st.integers(1, 4))
    k = draw(st.integers(1, 4))
    f = st.floats(-2.0, 2.0, width=32)
    L = np.array(draw(st.lists(f, min_size=dim * dim, max_size=dim * dim)), np.float64).reshape(dim, dim)
    Q = L @ L.T + 0.1 * np.eye(dim)
    a = np.array(draw(st.lists(f, min_size=dim, max_size=dim)))
    A = np.array(draw(st.lists(f, min_size=k * dim, max_size=k * dim))).reshape(k, dim)
    b = np.array(draw(st.lists(f, min_size=k, max_size=k)))
    scale = 10.0 ** draw(st.sampled_from([-6, -3, 0, 3, 6, 9]))
    return dict(Q=Q, a=a, A=A, b=b, scale=scale)


def _quadratic(spec):
    Q, a, A, b = (jnp.asarray(spec[n], jnp.float32) for n in ("Q", "a", "A", "b"))
    s = float(spec["scale"])
    return ebmbd.Problem(
        cost=lambda x: s * 0.5 * (x - a) @ Q @ (x - a), constraint=lambda x: A @ x + b, dim=len(spec["a"])
    )


@examples(default=4, long=60)
@given(spec=quadratic_problems(), method=methods(num_samples=16, num_steps=8))
def test_quadratic_with_linear_constraints_reports_honestly(spec, method):
    name, m = method
    res = ebmbd.solve_batch(_quadratic(spec), m, seeds=[0, 1, 2])
    for i in range(3):
        x = np.asarray(res.x[i], np.float64)
        assert np.all(np.isfinite(x)), f"{name}: NaN decision for costs of scale {spec['scale']:g}"
        d = x - spec["a"]
        cost = spec["scale"] * 0.5 * d @ spec["Q"] @ d
        g = float(np.min(spec["A"] @ x + spec["b"]))
        gscale = 1.0 + float(np.abs(spec["A"]).sum(1).max() * np.abs(x).max() + np.abs(spec["b"]).max())
        assert_honest(res.feasible[i], res.margin[i], res.cost[i], g, cost, scale=gscale, what=name)
        assert abs(float(res.cost[i]) - cost) <= 1e-4 * (abs(cost) + spec["scale"] * gscale), name


@examples(default=3, long=50)
@given(
    dim=st.integers(1, 3),
    horizon=st.integers(2, 6),
    data=st.data(),
)
def test_linear_trajectory_problem_with_half_plane_constraints(dim, horizon, data):
    """x+ = A x + B u with quadratic costs and constraints C x + d >= 0 at every state."""
    f = st.floats(-1.0, 1.0, width=32)

    def mat(r, c):
        return np.array(data.draw(st.lists(f, min_size=r * c, max_size=r * c)), np.float64).reshape(r, c)

    k = data.draw(st.integers(1, 3))
    A = np.eye(dim) + 0.3 * mat(dim, dim)
    B, C, d = mat(dim, dim), mat(k, dim), mat(k, 1)[:, 0]
    x0 = mat(dim, 1)[:, 0]
    goal = 2.0 * mat(dim, 1)[:, 0]
    Aj, Bj, Cj, dj, gj = (jnp.asarray(v, jnp.float32) for v in (A, B, C, d, goal))
    p = ebmbd.TrajectoryProblem(
        dynamics=lambda x, u: Aj @ x + Bj @ u,
        stage_cost=lambda x, u: jnp.sum((x - gj) ** 2) + 0.1 * jnp.sum(u**2),
        terminal_cost=lambda x: 10.0 * jnp.sum((x - gj) ** 2),
        constraint=lambda x: Cj @ x + dj,
        x0=x0,
        horizon=horizon,
        action_dim=dim,
        action_scale=2.0,
    )
    name, m = data.draw(methods(num_samples=16, num_steps=6, projection=False))
    res = ebmbd.solve_batch(p, m, seeds=[0, 1])
    for i in range(2):
        u = np.asarray(res.decision[i], np.float64) / 2.0
        xs = [np.asarray(res.states[i][0], np.float64)]
        np.testing.assert_allclose(xs[0], x0, atol=1e-6)
        for t in range(horizon):
            xs.append(A @ xs[-1] + B @ u[t])
        xs = np.array(xs)
        cost = sum(np.sum((xs[t] - goal) ** 2) + 0.1 * np.sum(u[t] ** 2) for t in range(horizon))
        cost += 10.0 * np.sum((xs[-1] - goal) ** 2)
        g = float((xs @ C.T + d).min())
        scale = 1.0 + float(np.abs(xs).max())
        assert_honest(
            res.feasible[i], res.margin[i], res.cost[i], g, cost, scale=scale * (1 + cost), what=name
        )
        np.testing.assert_allclose(res.states[i], xs, atol=TOL * scale * 10)


# ---- 3. stable weights over 15 orders of magnitude
@examples(default=10, long=200)
@given(
    costs=st.lists(st.floats(1e-6, 1e9), min_size=2, max_size=30),
    temperature=st.sampled_from([1e-6, 1e-3, 0.01, 1.0, 1e3]),
    dead=st.lists(st.booleans(), min_size=30, max_size=30),
)
def test_softmax_weights_stable_for_costs_from_1e_minus6_to_1e9(costs, temperature, dead):
    c = np.asarray(costs, np.float32)
    alive = ~np.asarray(dead[: len(c)])
    w = np.asarray(masked_softmax(jnp.asarray(-c / np.float32(temperature)), jnp.asarray(alive)))
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    assert abs(w.sum() - 1.0) < 1e-5
    if alive.any():
        assert np.all(w[~alive] == 0)
        best = np.argmin(np.where(alive, c, np.inf))
        assert w[best] == w.max() and w[best] > 0


def test_weights_do_not_overflow_into_nan_for_huge_costs():
    """Ĵ/λ beyond float32 range used to give NaN weights and a NaN iterate."""
    p = ebmbd.Problem(cost=lambda x: 1e37 + 1e36 * jnp.sum(x**2), constraint=None, dim=2)
    res = ebmbd.solve(p, ebmbd.MBD(num_samples=16, num_steps=5, temperature=0.01), seed=0)
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.cost) and res.feasible
    assert res.nan_count == 0 and "NaN" not in res.message


# ---- 4. NaN is dead, counted, and reported
@examples(default=4, long=40)
@given(
    nan_half=st.sampled_from(["cost", "constraint", "both"]),
    threshold=st.floats(-0.5, 0.5),
    method=methods(num_samples=16, num_steps=6, projection=False),
)
def test_nan_samples_are_dead_counted_and_never_returned(nan_half, threshold, method):
    name, m = method

    # NaN on stripes sin(7 x_0) > threshold: a third to two thirds of any region of the plane
    def cost(x):
        c = jnp.sum((x - 0.5) ** 2)
        return jnp.where(jnp.sin(7.0 * x[0]) > threshold, jnp.nan, c) if nan_half in ("cost", "both") else c

    def cons(x):
        g = 1.0 - jnp.abs(x[1])
        bad = jnp.sin(7.0 * x[0]) > threshold
        return jnp.where(bad, jnp.nan, g) if nan_half in ("constraint", "both") else g

    res = ebmbd.solve(ebmbd.Problem(cost=cost, constraint=cons, dim=2), m, seed=0)
    nan_steps = res.history.nan_fraction > 0
    assert res.nan_count == round(float(np.sum(res.history.nan_fraction)) * m.num_samples)
    assert res.nan_count > 0 and nan_steps.any(), "a third of the space is NaN: some samples must land there"
    assert f"{int(res.nan_count)} sample evaluations were NaN" in res.message
    assert np.all(res.history.alive_fraction <= 1 - res.history.nan_fraction + 1e-6), name
    assert np.all(np.isfinite(res.x))
    x = np.asarray(res.x, np.float64)
    stripe = np.sin(7.0 * x[0]) - threshold
    if abs(stripe) < 1e-4:
        return  # on a stripe's edge float32 and float64 may disagree about NaN; nothing to judge
    returned_nan = stripe > 0
    if res.feasible:
        assert not returned_nan and 1.0 - abs(x[1]) >= -TOL
        assert np.isfinite(res.cost) and not np.isnan(res.margin)
    if returned_nan:
        assert not res.feasible and "infeasible" in res.message
        assert "the returned decision itself evaluates to NaN" in res.message
    else:
        assert "the returned decision itself evaluates to NaN" not in res.message


def test_nan_everywhere_still_returns_with_an_honest_status():
    """Inputs that force NaN: the solve returns, infeasible, finite decision, and says why."""
    p = ebmbd.Problem(cost=lambda x: jnp.sum(x) * jnp.nan, constraint=lambda x: x[0], dim=2)
    for m in (ebmbd.MBD(num_samples=8, num_steps=12), ebmbd.EBMBD(num_samples=8, num_steps=12)):
        res = ebmbd.solve(p, m, seed=0)
        assert not res.feasible and res.status == 2
        assert res.nan_count == 8 * 12 and res.dead_steps == 12
        assert np.all(res.history.nan_fraction == 1) and np.all(res.history.alive_fraction == 0)
        assert np.all(np.isfinite(res.x))
        assert res.cost == np.inf and res.margin == -np.inf  # not NaN: NaN rows are dead rows
        assert "96 sample evaluations were NaN" in res.message
        assert "every sample was dead in 12 of 12 steps" in res.message
        assert "the returned decision itself evaluates to NaN" in res.message


# ---- 5. determinism within a process
@examples(default=2, long=30)
@given(circles=st.lists(circle, min_size=1, max_size=6), seed=st.integers(0, 2**32 - 1), method=methods())
def test_same_seed_bit_identical_within_a_process(circles, seed, method):
    name, m = method
    p1 = obstacles2d.problem(circles=circles, horizon=5)
    p2 = obstacles2d.problem(circles=circles, horizon=5)  # a separate object: compiled separately
    a, b, c = ebmbd.solve(p1, m, seed=seed), ebmbd.solve(p1, m, seed=seed), ebmbd.solve(p2, m, seed=seed)
    for other in (b, c):
        assert a.decision.tobytes() == other.decision.tobytes(), name
        assert np.asarray(a.cost).tobytes() == np.asarray(other.cost).tobytes(), name
        assert a.feasible == other.feasible and a.status == other.status
        for f in ("alive_fraction", "best_cost", "offset"):
            assert getattr(a.history, f).tobytes() == getattr(other.history, f).tobytes(), (name, f)


# ---- 6. across processes, float32 vs float64
def _random_problems(seed: int):
    """Problems for the cross-process checks, built only from ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    n = int(rng.integers(2, 9))
    circles = np.c_[rng.uniform(-1.0, 5.0, (n, 2)), rng.uniform(0.3, 1.0, n)]
    out.append(("circles", obstacles2d.problem(circles=circles, horizon=10)))
    dim, k = 3, 2
    L = rng.normal(size=(dim, dim))
    spec = dict(
        Q=L @ L.T + 0.5 * np.eye(dim),
        a=rng.normal(size=dim),
        A=rng.normal(size=(k, dim)),
        b=rng.normal(size=k) + 0.5,
        scale=1.0,
    )
    out.append(("quadratic", _quadratic(spec)))
    return out


WORKER_METHODS = {
    "mbd": ebmbd.MBD(num_samples=48, num_steps=20),
    "eb-mbd": ebmbd.EBMBD(num_samples=48, num_steps=20),
}
WORKER_PAIRS = {"circles": ("mbd", "eb-mbd"), "quadratic": ("eb-mbd",)}


def solve_all(seed: int) -> dict[str, np.ndarray]:
    out = {}
    for i, (kind, p) in enumerate(_random_problems(seed)):
        for mname in WORKER_PAIRS[kind]:
            r = ebmbd.solve_batch(p, WORKER_METHODS[mname], seeds=range(4))
            key = f"{i}-{kind}-{mname}"
            for f in ("decision", "cost", "margin", "feasible"):
                out[f"{key}/{f}"] = np.asarray(getattr(r, f))
    out["x0_dtype"] = np.array(str(_random_problems(seed)[0][1].x0.dtype))
    return out


def _workers(tmp_path: Path, seed: int, modes: list[str]) -> list[dict[str, np.ndarray]]:
    procs = []
    for j, mode in enumerate(modes):
        env = dict(os.environ, JAX_PLATFORMS="cpu")
        env.pop("JAX_ENABLE_X64", None)
        if mode == "float64":
            env["JAX_ENABLE_X64"] = "1"
        path = tmp_path / f"w{j}-{mode}.npz"
        cmd = [sys.executable, __file__, "worker", str(seed), str(path)]
        procs.append((subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True), path))
    results = []
    for proc, path in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-3000:]
        with np.load(path) as z:
            results.append({k: z[k] for k in z.files})
    return results


@examples(default=1, long=5)
@given(seed=st.integers(0, 2**31 - 1))
@pytest.mark.slow
def test_cross_process_bit_identical_and_float64_agrees(tmp_path_factory, seed):
    tmp_path = tmp_path_factory.mktemp("workers")
    a, wide = _workers(tmp_path, seed, ["float32", "float64"])
    here = solve_all(seed)
    assert set(a) == set(here) == set(wide)

    # same seed, a fresh process and this one (each compiling for itself): the very same bytes
    for k in a:
        assert a[k].tobytes() == here[k].tobytes(), k

    # the float64 run really ran in float64
    assert str(a["x0_dtype"]) == "float32" and str(wide["x0_dtype"]) == "float64"
    keys = sorted({k.split("/")[0] for k in a if "/" in k})
    for key in keys:
        assert a[f"{key}/decision"].dtype == np.float32
        assert wide[f"{key}/decision"].dtype == np.float64
        assert wide[f"{key}/cost"].dtype == np.float64

    # float32 vs float64: the same noise (drawn in float32 in both), so only rounding differs.
    # Stated tolerance: feasibility agrees wherever both margins are clear of the boundary by
    # 1e-4; costs agree within 3 % per trajectory and 1e-3 in the median over all of them.
    rel, compared = [], 0
    for key in keys:
        c32, c64 = a[f"{key}/cost"].astype(np.float64), wide[f"{key}/cost"]
        m32, m64 = a[f"{key}/margin"].astype(np.float64), wide[f"{key}/margin"]
        f32, f64 = a[f"{key}/feasible"], wide[f"{key}/feasible"]
        clear = (np.abs(m32) > 1e-4) & (np.abs(m64) > 1e-4)
        np.testing.assert_array_equal(f32[clear], f64[clear], err_msg=key)
        compared += int(clear.sum())
        r = np.abs(c32 - c64) / np.maximum(np.abs(c64), 1e-6)
        assert np.all(r < 3e-2), (key, c32, c64)
        rel.extend(r.tolist())
    assert compared >= len(rel) // 2, "too few results clear of the boundary to compare feasibility"
    assert np.median(rel) < 1e-3, np.median(rel)


if __name__ == "__main__" and len(sys.argv) == 4 and sys.argv[1] == "worker":
    res = solve_all(int(sys.argv[2]))
    tmp = sys.argv[3] + ".part.npz"
    np.savez(tmp, **res)
    os.replace(tmp, sys.argv[3])
