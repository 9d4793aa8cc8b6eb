"""The paper's 2D task: dynamics, cost, constraint, and a Table-I-sized integration run."""

import numpy as np
import pytest

import ebmbd
from ebmbd.envs import obstacles2d


def numpy_rollout(actions, start=(-1.0, -2.0), step=0.3):
    x = np.array(start, dtype=np.float64)
    out = [x.copy()]
    for u in np.asarray(actions, dtype=np.float64):
        n = np.linalg.norm(u)
        if n > 0:
            x = x + step / (1 + np.exp(-0.1 * n)) * u / n
        out.append(x.copy())
    return np.array(out)


def numpy_cost(states, actions, target=(5.0, 3.0)):
    t = np.asarray(target)
    stage = np.linalg.norm(states[1:-1] - t, axis=1) + 0.1 * np.linalg.norm(actions[:-1], axis=1)
    return stage.sum() + 20 * np.linalg.norm(states[-1] - t)


def numpy_margin(states, circles):
    d = np.linalg.norm(states[:, None, :] - circles[None, :, :2], axis=-1) - circles[None, :, 2]
    return d.min()


def test_grid_has_48_circles_of_the_paper():
    c = obstacles2d.grid_circles(0.8)
    assert c.shape == (48, 3)
    assert set(c[:, 0]) == set(range(-6, 9, 2)) and set(c[:, 1]) == set(range(-6, 5, 2))


def test_zero_action_does_not_move_and_step_is_bounded():
    p = obstacles2d.problem()
    x = np.asarray(p.dynamics(p.x0, np.zeros(2, np.float32)))
    np.testing.assert_array_equal(x, [-1.0, -2.0])
    big = np.asarray(p.dynamics(p.x0, np.array([1e4, 0.0], np.float32)))
    assert np.linalg.norm(big - np.array([-1.0, -2.0])) == pytest.approx(0.3, rel=1e-5)


def test_cost_and_constraint_match_independent_numpy_implementation():
    p = obstacles2d.problem()
    rng = np.random.default_rng(0)
    y = rng.normal(size=(4, 70, 2)).astype(np.float32)
    ev = p.evaluate(y)
    for i in range(4):
        u = y[i] / 5.0
        xs = numpy_rollout(u)
        assert float(ev.cost[i]) == pytest.approx(numpy_cost(xs, u), rel=1e-4)
        assert float(ev.constraints[i, 0]) == pytest.approx(numpy_margin(xs, p.info["circles"]), abs=1e-4)


def test_custom_circles_start_and_target():
    p = obstacles2d.problem(circles=[(0.0, 0.0, 1.0)], start=(-3.0, 0.0), target=(3.0, 0.0), horizon=5)
    assert p.info["circles"].shape == (1, 3)
    ev = p.evaluate(np.zeros((1, 5, 2), np.float32))
    assert float(ev.constraints[0, 0]) == pytest.approx(2.0)
    assert float(ev.cost[0]) == pytest.approx(4 * 6.0 + 20 * 6.0)  # H-1 = 4 stage terms + terminal


@pytest.fixture(scope="module")
def table1_runs():
    problem = obstacles2d.problem()
    methods = obstacles2d.methods()
    # the paper's EB-MBD is feasible on about 30 % of seeds (Table I), and which seeds varies
    # with float32 rounding (the tests compile with other XLA options than users' runs):
    # 16 seeds make "some seed feasible and arrived" fail by chance about once in 200 runs
    seeds = range(16)
    return problem, {n: ebmbd.solve_batch(problem, methods[n], seeds=seeds) for n in ("mbd", "eb-mbd")}


def test_eb_mbd_reaches_the_goal_feasibly_and_mbd_does_not(table1_runs):
    problem, runs = table1_runs
    eb, mbd = runs["eb-mbd"], runs["mbd"]
    fd_eb = obstacles2d.final_distance(eb.states)
    fd_mbd = obstacles2d.final_distance(mbd.states)
    assert np.mean(fd_eb) < 0.5
    assert np.any(eb.feasible & (fd_eb < 0.5))
    assert np.mean(fd_mbd) > 2.0
    assert not np.any(mbd.feasible & (fd_mbd < 0.5))
    assert np.mean(eb.cost) < 0.6 * np.mean(mbd.cost)


def test_reported_cost_margin_distance_agree_with_recomputation(table1_runs):
    problem, runs = table1_runs
    circles = problem.info["circles"]
    for res in runs.values():
        for i in range(len(res)):
            r = res[i]
            xs = numpy_rollout(r.actions)
            np.testing.assert_allclose(r.states, xs, atol=2e-4)
            assert r.cost == pytest.approx(numpy_cost(xs, r.actions), rel=1e-4)
            g = numpy_margin(xs, circles)
            assert r.margin == pytest.approx(g, abs=2e-4)
            if abs(g) > 1e-4:
                assert bool(r.feasible) == (g >= 0)
            np.testing.assert_allclose(r.actions, r.decision / 5.0, rtol=1e-6)


@pytest.mark.parametrize("vector", [False, True])
def test_closed_form_evaluator_matches_generic_rollout(vector):
    from ebmbd.problems import TrajectoryProblem

    p = obstacles2d.problem(vector_constraint=vector)
    y = np.random.default_rng(1).normal(size=(16, 70, 2)).astype(np.float32) * 3
    fast = p.evaluate(y)
    generic = TrajectoryProblem.evaluate(p, y)
    np.testing.assert_allclose(fast.cost, generic.cost, rtol=1e-5)
    np.testing.assert_allclose(fast.constraints, generic.constraints, atol=1e-5)
    assert fast.constraints.shape == (16, 48 if vector else 1)


def test_sdf_grid_is_a_certified_lower_bound_within_sqrt2_h():
    h = 0.05
    exact = obstacles2d.problem(horizon=8)
    grid = obstacles2d.problem(horizon=8, sdf_resolution=h)
    y = np.random.default_rng(2).normal(size=(256, 8, 2)).astype(np.float32) * 6
    ge = np.asarray(exact.evaluate(y).constraints[:, 0])
    gg = np.asarray(grid.evaluate(y).constraints[:, 0])
    assert np.all(gg <= ge + 1e-5)
    assert np.all(ge - gg <= np.sqrt(2) * h + 1e-5)
    assert np.any(ge < 0) and np.any(ge > 0)  # the sample covers both verdicts
    assert not np.any((gg >= 0) & (ge < 0))
    pts = np.random.default_rng(3).uniform(-12, 14, size=(2, 5000)).astype(np.float32)
    sdf = grid.info["sdf_grid"]
    lb = np.asarray(sdf.lower_bound(pts[0], pts[1]))
    c = grid.info["circles"]
    true = (np.hypot(pts[0][:, None] - c[:, 0], pts[1][:, None] - c[:, 1]) - c[:, 2]).min(axis=1)
    assert np.all(lb <= true + 1e-5)  # a lower bound everywhere, inside and outside the grid
    ny, nx = sdf.values.shape
    inside = (
        (pts[0] >= sdf.x_min)
        & (pts[0] <= sdf.x_min + (nx - 1) * h)
        & (pts[1] >= sdf.y_min)
        & (pts[1] <= sdf.y_min + (ny - 1) * h)
    )
    assert inside.sum() > 1000 and (~inside).sum() > 100
    assert np.all(true[inside] - lb[inside] <= np.sqrt(2) * h + 1e-5)  # and tight inside


def test_sdf_grid_rejects_bad_resolution():
    with pytest.raises(ValueError, match="sdf_resolution must be positive"):
        obstacles2d.problem(sdf_resolution=0.0)
    with pytest.raises(ValueError, match="coarser"):
        obstacles2d.problem(sdf_resolution=1e-4)


def test_lattice_detection_and_exact_nearest_circle_lookup():
    assert obstacles2d.lattice_of(obstacles2d.grid_circles(0.8)) == ((-6.0, 2.0, 8), (-6.0, 2.0, 6), 0.8)
    odd = obstacles2d.grid_circles(0.8)
    odd[3, 2] = 0.5
    assert obstacles2d.lattice_of(odd) is None  # unequal radii
    assert obstacles2d.lattice_of(odd[:-1]) is None  # incomplete grid
    from ebmbd.problems import TrajectoryProblem

    lattice = obstacles2d.problem(horizon=12)
    assert lattice.info["lattice"] is not None
    y = np.random.default_rng(4).normal(size=(512, 12, 2)).astype(np.float32) * 8  # wanders off the grid too
    a, b = lattice.evaluate(y), TrajectoryProblem.evaluate(lattice, y)  # O(1) lookup vs all 48 circles
    np.testing.assert_allclose(a.constraints, b.constraints, atol=1e-5)
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-6)
