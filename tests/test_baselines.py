"""MPPI, constrained CEM, DirectNLP, random obstacle fields and the comparison command."""

import argparse
import json

import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd.envs import random_field
from ebmbd.methods import REGISTRY, get_method


def _halfplane():
    # min ||x - (2, 2)||^2 s.t. x_0 <= 1: optimum (1, 2), cost 1
    return ebmbd.Problem(cost=lambda x: jnp.sum((x - 2.0) ** 2), constraint=lambda x: 1.0 - x[0], dim=2)


@pytest.mark.parametrize(
    "method",
    [
        ebmbd.MPPI(num_samples=128, num_steps=40, temperature=0.01),
        ebmbd.MPPI(num_samples=128, num_steps=40, temperature=0.01, constraint_mode="penalty"),
        ebmbd.CEM(num_samples=128, num_steps=40),
    ],
    ids=["mppi-infinite", "mppi-penalty", "cem"],
)
def test_baseline_reaches_the_constrained_optimum(method):
    res = ebmbd.solve_batch(_halfplane(), method, seeds=range(4))
    assert np.all(res.feasible)
    np.testing.assert_allclose(res.x, np.tile([1.0, 2.0], (4, 1)), atol=0.15)


def test_registered_and_exported():
    assert REGISTRY["mppi"] is ebmbd.MPPI and REGISTRY["cem"] is ebmbd.CEM
    assert isinstance(get_method("cem", num_samples=10), ebmbd.CEM)


def test_cem_ranks_feasible_first():
    from ebmbd.problems import Evaluation

    cem = ebmbd.CEM(num_samples=4, num_steps=2, elite_fraction=0.5)
    ev = Evaluation(jnp.asarray([1.0, 5.0, 0.5, 9.0]), jnp.asarray([[-0.1], [0.2], [-0.5], [0.1]]))
    elite = np.asarray(cem.alive(None, 0, ev))
    # the two feasible samples (costs 5 and 9) beat the cheaper infeasible ones
    assert elite.tolist() == [False, True, False, True]


def test_mppi_scores():
    from ebmbd.problems import Evaluation

    ev = Evaluation(jnp.asarray([1.0, 2.0]), jnp.asarray([[0.5, -0.2], [0.1, 0.3]]))
    inf = np.asarray(ebmbd.MPPI(constraint_mode="infinite").score(ev))
    pen = np.asarray(ebmbd.MPPI(constraint_mode="penalty", penalty=10.0).score(ev))
    assert np.isinf(inf[0]) and inf[1] == 2.0
    np.testing.assert_allclose(pen, [1.0 + 10 * 0.2, 2.0])


@pytest.mark.parametrize(
    "cls,kwargs",
    [
        (ebmbd.MPPI, {"temperature": 0}),
        (ebmbd.MPPI, {"constraint_mode": "hard"}),
        (ebmbd.MPPI, {"noise_std": -1}),
        (ebmbd.CEM, {"elite_fraction": 0}),
        (ebmbd.CEM, {"smoothing": 1.5}),
        (ebmbd.CEM, {"min_std": 0}),
        (ebmbd.DirectNLP, {"dynamics": "euler"}),
        (ebmbd.DirectNLP, {"init": "random"}),
        (ebmbd.DirectNLP, {"max_iter": 0}),
    ],
)
def test_bad_parameters_raise(cls, kwargs):
    with pytest.raises(ValueError):
        cls(**kwargs)


def test_random_field_is_seeded_clear_and_connected():
    a, b, c = random_field.random_circles(3), random_field.random_circles(3), random_field.random_circles(4)
    assert a.shape == (30, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all((a[:, 2] >= 0.3) & (a[:, 2] <= 1.0))
    for point in ((-1.0, -2.0), (5.0, 3.0)):
        assert np.all(np.hypot(a[:, 0] - point[0], a[:, 1] - point[1]) - a[:, 2] >= 0.3)
    with pytest.raises(ValueError):
        random_field.random_circles(-1)
    with pytest.raises(ValueError):
        random_field.problem(dynamics="car")


def test_unicycle_dynamics_and_cost():
    p = random_field.problem(seed=0, dynamics="unicycle")
    assert p.x0.shape == (3,) and p.decision_shape == (70, 2)
    y = jnp.zeros((1, 70, 2))
    out = p.outputs(y[0])
    np.testing.assert_allclose(np.asarray(out["states"])[:, :2], np.tile([-1.0, -2.0], (71, 1)), atol=1e-6)
    # full speed straight ahead moves 0.3·tanh(u) per step along the initial heading
    y = jnp.zeros((70, 2)).at[:, 0].set(5.0 * 0.5)
    s = np.asarray(p.outputs(y)["states"])
    step = np.linalg.norm(s[1, :2] - s[0, :2])
    assert step == pytest.approx(0.3 * np.tanh(0.5), rel=1e-5)


def _tiny_field():
    from ebmbd.envs import obstacles2d

    return obstacles2d.problem(circles=[[1.0, 0.1, 0.4]], start=(0.0, 0.0), target=(2.0, 0.0), horizon=12)


@pytest.mark.parametrize("dynamics", ["single_integrator", "exact"])
def test_direct_nlp_reports_ipopt_status_and_recomputes_feasibility(dynamics):
    p = _tiny_field()
    res = ebmbd.solve(p, ebmbd.DirectNLP(dynamics=dynamics, max_cpu_time=20.0), seed=0)
    assert "IPOPT returned" in res.message
    assert isinstance(res.extras["ipopt_status"].item(), str)
    ev = p.evaluate(jnp.asarray(res.decision)[None])
    assert float(res.cost) == pytest.approx(float(ev.cost[0]), rel=1e-5)
    assert bool(res.feasible) == bool(float(ev.constraints.min()) >= 0)
    if dynamics == "single_integrator":
        assert res.extras["ipopt_status"].item() == "Solve_Succeeded"
        assert res.feasible


def test_direct_nlp_batch_and_unsupported_problem():
    res = ebmbd.solve_batch(_tiny_field(), ebmbd.DirectNLP(dynamics="single_integrator"), seeds=[0, 1])
    assert res.cost.shape == (2,) and len(res.message) == 2
    with pytest.raises(TypeError):
        ebmbd.solve(_halfplane(), ebmbd.DirectNLP())


def test_comparison_command_small(tmp_path):
    from ebmbd.experiments import comparison

    p = argparse.ArgumentParser()
    comparison.add_arguments(p)
    args = p.parse_args(
        [
            "--out",
            str(tmp_path / "cmp"),
            "--seeds",
            "2",
            "--tasks",
            "2d-r0.8",
            "--methods",
            "mppi",
            "--uvms-seeds",
            "0",
        ]
    )
    assert comparison.main(args) == 0
    data = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    row = data["rows"]["2d-r0.8"]["mppi"]
    assert row["n"] == 2 and 0 <= row["feasible_pct"] <= 100 and np.isfinite(row["mean_cost"])
    assert (tmp_path / "cmp" / "comparison.md").exists() and (tmp_path / "cmp" / "comparison.png").exists()
    # resuming reuses the records: same table
    args.resume = True
    assert comparison.main(args) == 0
    assert json.loads((tmp_path / "cmp" / "comparison.json").read_text())["rows"] == data["rows"]
    with pytest.raises(ValueError):
        comparison.main(p.parse_args(["--out", str(tmp_path / "x"), "--tasks", "moon"]))


def test_comparison_summary_counts_ipopt_statuses(tmp_path):
    from ebmbd.experiments import comparison

    group = comparison.group_name("2d-r0.8", "direct-nlp")
    recs = []
    for seed, (status, feasible) in enumerate(
        [("Solve_Succeeded", True), ("Maximum_Iterations_Exceeded", False)]
    ):
        recs.append(
            {
                "cost": 200.0 + seed,
                "margin": 0.01 if feasible else -0.1,
                "feasible": feasible,
                "runtime_s": 1.0,
                "ipopt_status": status,
            }
        )
    rows = comparison.summarise({group: recs}, {("2d-r0.8", "direct-nlp"): [0, 1]})
    r = rows["2d-r0.8"]["direct-nlp"]
    assert r["ipopt_status"] == {"Maximum_Iterations_Exceeded": 1, "Solve_Succeeded": 1}
    assert r["feasible_pct"] == 50.0 and r["mean_cost"] == 200.5 and r["mean_cost_feasible"] == 200.0
    assert "IPOPT: Maximum_Iterations_Exceeded ×1, Solve_Succeeded ×1" in comparison.markdown(rows)
