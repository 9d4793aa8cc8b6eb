"""The shape of the code: import directions, the compile cache, the output rule, presets, hooks."""

from __future__ import annotations

import ast
import gc
import weakref
from pathlib import Path
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd import presets, solver
from ebmbd.problems import Evaluation
from ebmbd.result import (
    STATUS_FALLBACK_SAMPLE,
    STATUS_INFEASIBLE,
    STATUS_ITERATE,
    STATUS_LOWER_COST_SAMPLE,
)

SRC = Path(ebmbd.__file__).parent


def _module_file(name: str) -> Path | None:
    if name == "ebmbd":
        return SRC / "__init__.py"
    rel = Path(*name.split(".")[1:])
    for cand in (SRC / rel.with_suffix(".py"), SRC / rel / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def _imports(name: str) -> set[str]:
    """ebmbd modules imported anywhere in module ``name`` (top level or inside functions)."""
    path = _module_file(name)
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return {m for m in found if m.startswith("ebmbd") and _module_file(m) is not None}


def _reachable(start: str) -> set[str]:
    """Modules ``start`` imports, directly or through others; the package's own ``__init__``
    (the user's entry point, which imports everything) is not followed."""
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m in seen or m == "ebmbd":
            continue
        seen.add(m)
        todo.extend(_imports(m))
        parent = m.rpartition(".")[0]
        if parent:  # importing a.b.c runs a/__init__ and a/b/__init__ first
            todo.append(parent)
    return seen


@pytest.mark.parametrize("module", sorted(p.stem for p in (SRC / "methods").glob("*.py")))
def test_no_import_from_methods_reaches_the_solver(module):
    name = "ebmbd.methods" if module == "__init__" else f"ebmbd.methods.{module}"
    reached = _reachable(name)
    assert "ebmbd.solver" not in reached, f"{name} reaches ebmbd.solver"
    assert "ebmbd.presets" not in reached, f"{name} reaches ebmbd.presets"


def test_the_import_checker_sees_an_import_inside_a_function():
    assert "ebmbd.solver" in _imports("ebmbd.presets")  # presets imports solve inside a function


def _tiny_problem():
    return ebmbd.TrajectoryProblem(
        dynamics=lambda x, u: x + 0.1 * u,
        stage_cost=lambda x, u: jnp.sum(x**2),
        terminal_cost=lambda x: jnp.sum(x**2),
        constraint=lambda x: jnp.linalg.norm(x - 1.0) - 0.5,
        x0=jnp.array([2.0, 2.0]),
        horizon=4,
        action_dim=2,
    )


def test_a_deleted_problem_frees_its_compiled_program():
    problem = _tiny_problem()
    method = ebmbd.EBMBD(num_samples=8, num_steps=3)
    ebmbd.solve(problem, method, seed=0)
    compiled = solver._CACHE.get(problem, (method, None, False))[0]
    assert compiled is not None
    entries = len(solver._CACHE)
    problem_ref, compiled_ref = weakref.ref(problem), weakref.ref(compiled)
    del problem, compiled
    gc.collect()
    assert problem_ref() is None and compiled_ref() is None
    assert len(solver._CACHE) == entries - 1


def test_clear_cache_drops_every_program_and_solve_compiles_again():
    problem = _tiny_problem()
    method = ebmbd.EBMBD(num_samples=8, num_steps=3)
    first = ebmbd.solve(problem, method, seed=0)
    again = ebmbd.solve(problem, method, seed=0)
    assert again.compile_s == 0.0  # a cache hit
    ebmbd.clear_cache()
    assert len(solver._CACHE) == 0
    third = ebmbd.solve(problem, method, seed=0)
    assert third.compile_s > 0.0
    np.testing.assert_array_equal(first.decision, third.decision)


def _rule(ic, im, sc, sm, have, rule="iterate"):
    use, feasible, status = solver.output_rule(
        jnp.float32(ic), jnp.float32(im), jnp.float32(sc), jnp.float32(sm), jnp.bool_(have), rule
    )
    return bool(use), bool(feasible), int(status)


def test_output_rule_cases():
    inf = float("inf")
    # a feasible iterate is returned, even next to a cheaper feasible sample
    assert _rule(5.0, 0.1, 1.0, 0.2, True) == (False, True, STATUS_ITERATE)
    # ... unless the rule is lowest-cost
    assert _rule(5.0, 0.1, 1.0, 0.2, True, "lowest-cost") == (True, True, STATUS_LOWER_COST_SAMPLE)
    assert _rule(1.0, 0.1, 5.0, 0.2, True, "lowest-cost") == (False, True, STATUS_ITERATE)
    # an infeasible iterate falls back to the sample
    assert _rule(1.0, -0.1, 5.0, 0.2, True) == (True, True, STATUS_FALLBACK_SAMPLE)
    # no feasible sample was seen: the infeasible iterate, reported infeasible
    assert _rule(1.0, -0.1, inf, -inf, False) == (False, False, STATUS_INFEASIBLE)
    # a NaN iterate (sanitised to cost inf) is not feasible even with margin >= 0
    assert _rule(inf, 0.0, 2.0, 0.0, True) == (True, True, STATUS_FALLBACK_SAMPLE)
    assert _rule(inf, 0.0, inf, -inf, False) == (False, False, STATUS_INFEASIBLE)


def test_cem_step_computes_alive_and_update_from_one_sort():
    cem = ebmbd.CEM(num_samples=6, elite_fraction=0.5)
    state = cem.init((2,), None)
    samples = jnp.arange(12.0).reshape(6, 2)
    cost = jnp.array([3.0, 1.0, 2.0, 0.5, 9.0, 4.0])
    ev = Evaluation(cost, jnp.array([[1.0], [1.0], [-1.0], [1.0], [1.0], [1.0]]))
    new, alive = cem.step(state, 0, samples, ev, None)
    np.testing.assert_array_equal(alive, cem.alive(state, 0, ev))
    np.testing.assert_array_equal(alive, [True, True, False, True, False, False])
    ref = cem.update(state, 0, samples, ev, None)
    np.testing.assert_array_equal(new.mean, ref.mean)
    np.testing.assert_array_equal(new.std, ref.std)


class _CountedEBMBD(ebmbd.EBMBD):
    calls: ClassVar[list] = []

    def augmented_cost(self, state, k, evaluation):
        self.calls.append(k)
        return super().augmented_cost(state, k, evaluation)


class _CountedMPPI(ebmbd.MPPI):
    calls: ClassVar[list] = []

    def score(self, evaluation):
        self.calls.append(0)
        return super().score(evaluation)


@pytest.mark.parametrize("cls", [_CountedEBMBD, _CountedMPPI])
def test_mbd_and_mppi_steps_compute_their_weighting_cost_once(cls):
    """One ``step`` computes Ĵ (MBD) or S (MPPI) once and returns ``update``'s state and ``alive``'s mask."""
    m = cls(num_samples=4, num_steps=3, temperature=0.5)
    if isinstance(m, ebmbd.EBMBD):  # a fixed schedule: the adaptive one starts with every sample alive
        m = cls(num_samples=4, num_steps=3, temperature=0.5, barrier=presets.PAPER_2D_BARRIER)
    state = m.init((2,), jax.random.key(0))
    samples = jnp.arange(8.0).reshape(4, 2) / 8
    ev = Evaluation(jnp.array([3.0, 1.0, 2.0, 0.5]), jnp.array([[0.2], [-5.0], [0.1], [0.3]]))
    cls.calls.clear()
    new, alive = m.step(state, 1, samples, ev, None)
    assert len(cls.calls) == 1
    np.testing.assert_array_equal(alive, m.alive(state, 1, ev))
    assert not bool(alive[1])  # g = -5 is dead under either weighting
    ref = m.update(state, 1, samples, ev, None)
    for got, want in zip(jax.tree.leaves(new), jax.tree.leaves(ref), strict=True):
        np.testing.assert_array_equal(got, want)


def test_masked_softmax_has_one_home():
    from ebmbd.methods import base, mbd

    assert mbd.masked_softmax is base.masked_softmax
    w = base.masked_softmax(jnp.array([0.0, 1.0, 5.0]), jnp.array([True, True, False]))
    np.testing.assert_allclose(w, [1 / (1 + np.e), np.e / (1 + np.e), 0.0], rtol=1e-6)


def test_every_listed_method_is_a_preset_and_builds():
    for name in presets.PRESETS:
        m = presets.method(name, **presets.TABLE1_BUDGET)
        assert isinstance(m, ebmbd.Method | ebmbd.methods.base.DirectSolver), name
    for name in ebmbd.REGISTRY:
        assert name in presets.PRESETS, name
    with pytest.raises(ValueError, match="unknown method 'nope'; choose one of: mbd"):
        presets.method("nope")


def test_the_default_preset_takes_only_the_budgets_size():
    # a task's temperature, output rule and noise must not leak into the default
    for budget in (presets.TABLE1_BUDGET, presets.UVMS_BUDGET):
        m = presets.method("eb-mbd-default", **budget)
        assert m == ebmbd.EBMBD(num_samples=budget["num_samples"], num_steps=budget["num_steps"])
        assert m.temperature == "spread" and m.noise == "hash" and m.output_rule == "iterate"
    assert presets.method("eb-mbd", **presets.TABLE1_BUDGET).temperature == 0.01  # the paper's


def test_the_paper_schedule_is_written_once():
    literal = "c_max=0.8, kappa=0.31, mu=1.0"
    homes = [p for p in SRC.rglob("*.py") if literal in p.read_text()]
    assert [p.name for p in homes] == ["presets.py"], homes


def test_direct_nlp_takes_a_warm_start_callable():
    pytest.importorskip("casadi")
    from ebmbd.envs import obstacles2d

    p = obstacles2d.problem(circles=[[1.0, 0.1, 0.4]], start=(0.0, 0.0), target=(2.0, 0.0), horizon=8)
    calls = []

    def warm(problem, seed):
        calls.append(seed)
        return jnp.zeros(problem.decision_shape)

    res = ebmbd.solve(p, ebmbd.DirectNLP(dynamics="single_integrator", init=warm, max_cpu_time=10.0), seed=3)
    assert calls == [3]
    assert "IPOPT returned" in res.message
    with pytest.raises(ValueError, match="eb_mbd_warm_start"):
        ebmbd.DirectNLP(init="eb-mbd")


def test_cli_solve_takes_a_listed_method_the_task_does_not_configure(capsys):
    from ebmbd import cli
    from ebmbd.envs import obstacles2d

    assert "mppi" not in obstacles2d.methods()
    code = cli.main(["solve", "obstacles2d", "--method", "mppi", "--samples", "8", "--steps", "2"])
    assert code == 0
    assert "cost" in capsys.readouterr().out
    assert cli.main(["solve", "obstacles2d", "--method", "nope"]) == 2
    assert "choose one of: mbd, eb-mbd" in capsys.readouterr().err
    assert cli.main(["solve", "obstacles2d", "--method", "cem", "--temperature", "1"]) == 2
    assert "--temperature does not apply to method 'cem'" in capsys.readouterr().err
