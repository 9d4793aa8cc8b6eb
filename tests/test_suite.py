"""The generalisation suite: generated tasks, seed split, NumPy honesty check, scale invariance, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

import ebmbd
from ebmbd.envs import families as F
from ebmbd.envs import families_check as C
from ebmbd.experiments import suite

BASE_2D = list(F.SPECS_2D)


def test_split_is_disjoint_and_even_odd():
    tune, test = F.split_seeds("tune", 50), F.split_seeds("test", 50)
    assert not set(tune) & set(test)
    assert all(F.seed_split(s) == "tune" for s in tune) and all(F.seed_split(s) == "test" for s in test)
    assert F.make_task(BASE_2D[0], 3).split == "test"
    with pytest.raises(ValueError, match="split"):
        F.split_seeds("train", 3)


@pytest.mark.parametrize("family", BASE_2D)
def test_tasks_are_connected_with_clear_endpoints(family):
    for seed in (0, 1):
        t = F.make_task(family, seed)
        lo = np.minimum(t.start, t.target) - 2.5
        hi = np.maximum(t.start, t.target) + 2.5
        assert F.connected(t.circles, t.boxes, t.start, t.target, lo, hi)
        assert 5.0 <= np.linalg.norm(t.target - t.start) <= 12.0
        assert 40 <= t.horizon <= 120
        # independent geometry (clamp-form box distance) agrees that the endpoints are clear
        ends = np.stack([t.start, t.target])
        for box in t.boxes:
            assert np.all(C.box_distance(ends, box) >= F.ENDPOINT_CLEARANCE - 1e-9)
        for cx, cy, r in t.circles:
            assert np.all(np.hypot(ends[:, 0] - cx, ends[:, 1] - cy) - r >= F.ENDPOINT_CLEARANCE - 1e-9)


def test_box_distance_forms_agree():
    rng = np.random.default_rng(0)
    boxes = np.column_stack(
        [rng.uniform(-2, 2, (20, 2)), rng.uniform(0.1, 1, (20, 2)), rng.uniform(0, 3, 20)]
    )
    pts = rng.uniform(-4, 4, (200, 2))
    ours = F.numpy_distances(pts, np.zeros((0, 3)), boxes)
    clamp = np.stack([C.box_distance(pts, b) for b in boxes], -1)
    np.testing.assert_allclose(ours, clamp, atol=1e-9)


@pytest.mark.parametrize("family", ["mixed/bicycle/authors", "boxes/double-integrator/quadratic"])
def test_no_output_reported_feasible_is_infeasible_in_numpy(family):
    tasks = [F.make_task(family, s) for s in (0, 2)]
    method = ebmbd.EBMBD(num_samples=32, num_steps=12)
    results = suite.solve_tasks(tasks, method, batch=2)
    for t, r in zip(tasks, results, strict=True):
        ok, margin = C.feasible(t, r)
        if bool(r["feasible"]):
            assert ok, f"{family} seed {t.seed}: JAX margin {r['margin']}, NumPy margin {margin}"
        if t.kind == "2d":  # the float64 rollout reproduces the solver's states
            x0 = np.asarray(t.problem.x0, float)
            states = C.rollout(t.dynamics, x0, r["actions"])
            np.testing.assert_allclose(states[:, :2], r["states"][:, :2], atol=2e-3)
            assert abs(margin - float(r["margin"]) / t.constraint_scale) < 2e-3


@pytest.mark.parametrize("variant", ["cost x10", "cost x0.1", "constraint x100"])
def test_default_is_scale_free(variant):
    base = F.make_task("circles-sparse/point/authors", 0)
    scaled = F.make_task(f"circles-sparse/point/authors / {variant}", 0)
    method = ebmbd.EBMBD(num_samples=64, num_steps=15)
    a, b = suite.solve_tasks([base, scaled], method, batch=2)
    # Equal in exact arithmetic; float32 rounding of the rescaled costs grows over the 15
    # steps (up to 1.5e-3 on tune seeds 0-8, either generator). The fixed-λ configuration of
    # the next test moves the plan by about 0.26.
    np.testing.assert_allclose(a["actions"], b["actions"], atol=5e-3)
    assert bool(a["feasible"]) == bool(b["feasible"])


def test_paper_temperature_is_not_scale_free():
    """The fixed λ of the paper's configuration does change the plan when the cost is scaled."""
    base = F.make_task("circles-sparse/point/authors", 0)
    scaled = F.make_task("circles-sparse/point/authors / cost x0.1", 0)
    method = ebmbd.EBMBD(num_samples=64, num_steps=15, temperature=1.0, barrier=ebmbd.EmergingBarrier())
    a, b = suite.solve_tasks([base, scaled], method, batch=2)
    assert np.max(np.abs(a["actions"] - b["actions"])) > 5e-2


def test_family_problem_works_with_solve():
    t = F.make_task("narrow/unicycle/authors", 1)
    res = ebmbd.solve(t.problem, ebmbd.MBD(num_samples=16, num_steps=4), seed=1)
    assert res.states.shape == (t.horizon + 1, 3)
    assert np.isfinite(res.cost)


def test_suite_command_tiny_and_resume(tmp_path, capsys):
    from ebmbd import cli

    out = tmp_path / "s"
    families = "circles-sparse/point/authors,blackbox-balls/d2"
    common = ["reproduce", "suite", "--out", str(out), "--steps", "4", "--seeds", "2", "--families", families]
    argv = [*common, "--samples", "8", "--methods", "mbd,eb-mbd", "--variants-for", "eb-mbd"]
    assert cli.main(argv) == 0
    rows = json.loads((out / "suite.json").read_text())["rows"]
    fam = "circles-sparse/point/authors / cost x10"
    assert set(rows[fam]) == {"eb-mbd"} and rows[fam]["eb-mbd"]["tasks"] == 2
    assert (out / "suite.md").exists() and (out / "suite.png").exists()
    assert all(r["dishonest"] == 0 for fr in rows.values() for r in fr.values())  # NumPy agrees
    records = sorted((out / "records").glob("*.json"))
    assert len(records) == 2 * (2 + 3) * 2  # families x (2 methods + 3 variants of one) x seeds
    first = records[0].stat().st_mtime_ns
    assert cli.main([*argv, "--resume"]) == 0  # nothing left to solve: records untouched
    assert records[0].stat().st_mtime_ns == first
    assert cli.main([*common, "--samples", "16", "--methods", "mbd", "--resume"]) == 2
    assert "other settings" in capsys.readouterr().err
    # records of another default under the same name (an upgrade, an edit) are not reused
    spath = out / "settings.json"
    saved = json.loads(spath.read_text())
    assert "EBMBD(" in saved["methods"]["eb-mbd"] and saved["version"] == ebmbd.__version__
    edited = dict(saved, methods=dict(saved["methods"], **{"eb-mbd": "EBMBD(an earlier default)"}))
    spath.write_text(json.dumps(edited))
    assert cli.main([*argv, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "the configuration of eb-mbd" in err and "new --out" in err
    spath.write_text(json.dumps(dict(saved, version="0.0.1")))
    assert cli.main([*argv, "--resume"]) == 2
    assert "version ('0.0.1' then" in capsys.readouterr().err
    # the same settings and version, made by code whose numbers differ
    stale = {k: v for k, v in saved.items() if k != "results_revision"}  # made before the field
    spath.write_text(json.dumps(stale))
    assert cli.main([*argv, "--resume"]) == 2
    assert "results_revision" in capsys.readouterr().err
    assert records[0].stat().st_mtime_ns == first  # refused before anything was solved


def test_shooting_reference_runs_on_family_tasks_and_is_checked_in_numpy():
    tasks = [F.make_task("blackbox-balls/d2", s) for s in (1, 3)]
    results = suite.solve_tasks(tasks, suite.methods(32, 8)["shooting-nlp"], batch=2)
    for t, r in zip(tasks, results, strict=True):
        ok, _ = C.feasible(t, r)
        assert bool(r["feasible"]) == ok
        assert ok, f"SLSQP from 4 starts should solve the 2D balls task {t.seed}"
        assert r["cost"] >= 0 and r["x"].shape == (2,)


def test_every_named_method_is_built_and_labelled():
    built = suite.methods(8, 4)
    names = suite.METHODS + suite.REFERENCES + suite.CANDIDATES
    assert set(built) == set(names)
    assert all(name in suite.LABELS for name in names)
    assert built["eb-mbd-law-floor"].barrier.law_floor == 2.0


def test_white_flag_leaves_every_method_but_the_mixing_ones():
    """``--white``: the default (white and smooth noise) draws white noise only; the paper's
    configuration, MBD and a fixed smooth share are unchanged."""
    built = suite.methods(8, 4)
    assert built["eb-mbd"].correlated_fraction == "adaptive"
    white = {k: suite.with_white(m) for k, m in built.items()}
    assert (white["eb-mbd"].noise_correlation, white["eb-mbd"].correlated_fraction) == (0.0, 1.0)
    assert white["eb-mbd"] == built["eb-mbd-white"]
    for name in ("mbd", "eb-mbd-paper", "eb-mbd-smooth-half", "mppi", "cem", "shooting-nlp"):
        assert white[name] == built[name]
    assert suite.with_white(built["eb-mbd"], False) is built["eb-mbd"]
