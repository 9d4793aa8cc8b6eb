"""Bad input at the API and CLI boundary: a clear exception (type + message) before any compilation.

Every case asserts the exception type (or, for the CLI, the exit status) and the part of the
message that tells the user what is wrong. API cases also assert that the solver compiled
nothing: validation happens before ``jax.jit``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd import cli, solver
from ebmbd.envs import get_env, obstacles2d
from ebmbd.experiments.common import RunDirError, prepare_out_dir


@pytest.fixture(autouse=True)
def nothing_compiled():
    """Every bad input is rejected before the solver compiles anything."""
    before = set(solver._CACHE)
    yield
    assert set(solver._CACHE) == before, "a bad input reached compilation"


def _dyn(x, u):
    return x + u


def _stage(x, u):
    return jnp.sum(x**2) + jnp.sum(u**2)


def _terminal(x):
    return jnp.sum(x**2)


def _cons(x):
    return x[0] + 1.0


def traj(**over):
    kw = dict(
        dynamics=_dyn,
        stage_cost=_stage,
        terminal_cost=_terminal,
        constraint=_cons,
        x0=np.zeros(2),
        horizon=4,
        action_dim=2,
    )
    kw.update(over)
    return ebmbd.TrajectoryProblem(**kw)


def good_vector_problem():
    return ebmbd.Problem(cost=lambda x: jnp.sum(x**2), constraint=lambda x: x[0], dim=2)


# --------------------------------------------------------------------------- TrajectoryProblem
TRAJECTORY_CASES = [
    ("x0-matrix", dict(x0=np.zeros((2, 2))), ValueError, r"x0 must be a non-empty 1-D state vector"),
    (
        "x0-empty",
        dict(x0=np.zeros(0)),
        ValueError,
        r"x0 must be a non-empty 1-D state vector, got shape \(0,\)",
    ),
    ("x0-nan", dict(x0=np.array([0.0, np.nan])), ValueError, r"x0 contains NaN or inf"),
    ("x0-inf", dict(x0=np.array([np.inf, 0.0])), ValueError, r"x0 contains NaN or inf"),
    (
        "dynamics-grows-state",
        dict(dynamics=lambda x, u: jnp.concatenate([x, u])),
        ValueError,
        r"dynamics must return the next state with the shape of x0 \(2,\), got \(4,\)",
    ),
    (
        "dynamics-returns-scalar",
        dict(dynamics=lambda x, u: jnp.sum(x + u)),
        ValueError,
        r"dynamics must return the next state with the shape of x0",
    ),
    (
        "x0-wrong-length-for-dynamics",
        dict(dynamics=lambda x, u: jnp.eye(4) @ x + jnp.ones(4) * jnp.sum(u)),
        TypeError,
        r"dynamics\(x, u\) failed on x \(2,\)",
    ),
    ("dynamics-not-callable", dict(dynamics=3.0), TypeError, r"dynamics must be callable, got float"),
    (
        "stage-cost-vector",
        dict(stage_cost=lambda x, u: x * 2.0),
        ValueError,
        r"stage_cost must return a scalar, got shape \(2,\)",
    ),
    (
        "stage-cost-crashes-on-u",
        dict(stage_cost=lambda x, u: u @ jnp.ones(3)),
        TypeError,
        r"stage_cost failed when called on inputs of shape",
    ),
    (
        "terminal-cost-vector",
        dict(terminal_cost=lambda x: jnp.outer(x, x)),
        ValueError,
        r"terminal_cost must return a scalar, got shape \(2, 2\)",
    ),
    (
        "trajectory-cost-vector",
        dict(trajectory_cost=lambda xs, us: jnp.sum(xs, axis=0)),
        ValueError,
        r"trajectory_cost must return a scalar",
    ),
    (
        "constraint-matrix",
        dict(constraint=lambda x: jnp.outer(x, x)),
        ValueError,
        r"constraint must return a scalar or a vector, got \(2, 2\)",
    ),
    (
        "constraint-not-callable",
        dict(constraint="x >= 0"),
        TypeError,
        r"constraint must be callable, got str",
    ),
    ("horizon-zero", dict(horizon=0), ValueError, r"horizon must be a positive integer, got 0"),
    ("horizon-float", dict(horizon=2.5), ValueError, r"horizon must be a positive integer, got 2.5"),
    ("horizon-bool", dict(horizon=True), ValueError, r"horizon must be a positive integer, got True"),
    (
        "action-dim-negative",
        dict(action_dim=-1),
        ValueError,
        r"action_dim must be a positive integer, got -1",
    ),
    ("action-scale-zero", dict(action_scale=0.0), ValueError, r"action_scale must be a positive number"),
    (
        "action-scale-nan",
        dict(action_scale=float("nan")),
        ValueError,
        r"action_scale must be a positive number",
    ),
]


@pytest.mark.parametrize(
    "over, exc, match", [c[1:] for c in TRAJECTORY_CASES], ids=[c[0] for c in TRAJECTORY_CASES]
)
def test_trajectory_problem_rejects(over, exc, match):
    with pytest.raises(exc, match=match):
        traj(**over)


def test_valid_trajectory_problem_is_accepted():
    """The baseline the cases above perturb is itself valid (so each case tests one defect)."""
    p = traj()
    assert p.decision_shape == (4, 2) and p.num_constraints == 1


# --------------------------------------------------------------------------- Problem
@pytest.mark.parametrize(
    "kw, exc, match",
    [
        (dict(dim=0), ValueError, r"dim must be a positive integer, got 0"),
        (dict(dim="3"), ValueError, r"dim must be a positive integer, got '3'"),
        (dict(cost=lambda x: x), ValueError, r"cost must return a scalar, got shape \(2,\)"),
        (dict(cost=None), TypeError, r"cost must be callable, got NoneType"),
        (
            dict(cost=lambda x: x @ jnp.ones(5)),
            TypeError,
            r"cost failed when called on inputs of shape \(2,\)",
        ),
        (
            dict(constraint=lambda x: x[:, None] * x),
            ValueError,
            r"constraint must return a scalar or a vector",
        ),
    ],
    ids=["dim-zero", "dim-str", "cost-vector", "cost-none", "cost-crashes", "constraint-matrix"],
)
def test_vector_problem_rejects(kw, exc, match):
    base = dict(cost=lambda x: jnp.sum(x**2), constraint=lambda x: x[0], dim=2)
    base.update(kw)
    with pytest.raises(exc, match=match):
        ebmbd.Problem(**base)


# --------------------------------------------------------------------------- methods and barriers
METHOD_CASES = [
    (
        "samples-zero",
        ebmbd.MBD,
        dict(num_samples=0),
        ValueError,
        r"num_samples must be a positive integer, got 0",
    ),
    (
        "samples-float",
        ebmbd.MBD,
        dict(num_samples=10.0),
        ValueError,
        r"num_samples must be a positive integer",
    ),
    (
        "steps-negative",
        ebmbd.EBMBD,
        dict(num_steps=-3),
        ValueError,
        r"num_steps must be a positive integer, got -3",
    ),
    (
        "temperature-zero",
        ebmbd.MBD,
        dict(temperature=0.0),
        ValueError,
        r"temperature must be a positive finite",
    ),
    (
        "temperature-negative",
        ebmbd.EBMBD,
        dict(temperature=-1.0),
        ValueError,
        r"temperature must be a positive",
    ),
    (
        "temperature-nan",
        ebmbd.MBD,
        dict(temperature=float("nan")),
        ValueError,
        r"temperature must be a positive",
    ),
    (
        "temperature-inf",
        ebmbd.MBD,
        dict(temperature=float("inf")),
        ValueError,
        r"temperature must be a positive",
    ),
    (
        "fallback-zero",
        ebmbd.MBD,
        dict(fallback_window=0.0),
        ValueError,
        r"fallback_window must be in \(0, 1\]",
    ),
    ("fallback-above-one", ebmbd.MBD, dict(fallback_window=1.5), ValueError, r"fallback_window must be in"),
    ("fallback-str", ebmbd.MBD, dict(fallback_window="10%"), TypeError, r"fallback_window must be a number"),
    (
        "betas-reversed",
        ebmbd.MBD,
        dict(beta_start=0.1, beta_end=0.01),
        ValueError,
        r"need 0 < beta_start <= beta_end < 1",
    ),
    ("beta-end-one", ebmbd.MBD, dict(beta_end=1.0), ValueError, r"beta_end=1.0"),
    (
        "sampling-variance",
        ebmbd.MBD,
        dict(sampling_variance="paper"),
        ValueError,
        r"sampling_variance must be 'posterior' or 'algorithm', got 'paper'",
    ),
    ("barrier-not-barrier", ebmbd.EBMBD, dict(barrier=0.8), TypeError, r"barrier must be an ebmbd Barrier"),
    (
        "projection-iters",
        ebmbd.ProjectedMBD,
        dict(max_iter=0),
        ValueError,
        r"max_iter must be a positive integer",
    ),
    (
        "dpcc-project-from",
        ebmbd.DPCCMBD,
        dict(project_from=1.0),
        ValueError,
        r"project_from must be in \[0, 1\)",
    ),
]


@pytest.mark.parametrize(
    "cls, kw, exc, match", [c[1:] for c in METHOD_CASES], ids=[c[0] for c in METHOD_CASES]
)
def test_method_rejects(cls, kw, exc, match):
    with pytest.raises(exc, match=match):
        cls(**kw)


def test_numpy_integers_are_valid_counts():
    """np.int64 counts (e.g. from np.arange or a config array) are accepted, not misreported."""
    m = ebmbd.MBD(num_samples=np.int64(8), num_steps=np.int32(3))
    assert m.num_samples == 8 and m.num_steps == 3


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(kappa=0.0), r"kappa must be > 0, got 0.0"),
        (dict(kappa=-1.0), r"kappa must be > 0, got -1.0"),
        (dict(kappa=float("nan")), r"kappa must be > 0, got nan"),
        (dict(c_max=-0.1), r"c_max must be >= 0, got -0.1"),
        (dict(mu=-1.0), r"mu must be >= 0, got -1.0"),
        (dict(mu_final=-0.5), r"mu_final must be >= 0 or None"),
        (dict(aggregation="max"), r"aggregation must be 'min' or 'sum', got 'max'"),
    ],
    ids=[
        "kappa-zero",
        "kappa-negative",
        "kappa-nan",
        "c-max-negative",
        "mu-negative",
        "mu-final",
        "aggregation",
    ],
)
def test_emerging_barrier_rejects(kw, match):
    with pytest.raises(ValueError, match=match):
        ebmbd.EmergingBarrier(**kw)


# --------------------------------------------------------------------------- registries
def test_unknown_method_name():
    with pytest.raises(ValueError, match=r"unknown method 'eb_mbd'; choose one of: .*eb-mbd"):
        ebmbd.get_method("eb_mbd")


def test_registry_validates_options():
    with pytest.raises(ValueError, match=r"num_samples must be a positive integer, got -5"):
        ebmbd.get_method("eb-mbd", num_samples=-5)


def test_registry_rejects_unknown_option():
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'samples'"):
        ebmbd.get_method("mbd", samples=10)


def test_unknown_environment_name():
    with pytest.raises(ValueError, match=r"unknown environment 'obstacles3d'; choose one of: .*obstacles2d"):
        get_env("obstacles3d")


# --------------------------------------------------------------------------- solve / solve_batch
def test_solve_rejects_method_name_string():
    with pytest.raises(TypeError, match=r"method must be an ebmbd method such as ebmbd.EBMBD"):
        ebmbd.solve(good_vector_problem(), "eb-mbd")


def test_solve_rejects_method_class_instead_of_instance():
    with pytest.raises(TypeError, match=r"method must be an ebmbd method.*got type"):
        ebmbd.solve(good_vector_problem(), ebmbd.MBD)


def test_solve_rejects_non_problem():
    with pytest.raises(
        TypeError, match=r"problem must be an ebmbd.TrajectoryProblem.*has no 'decision_shape'"
    ):
        ebmbd.solve(lambda x: x, ebmbd.MBD(num_samples=4, num_steps=2))


@pytest.mark.parametrize(
    "seed, exc, match",
    [
        (-1, ValueError, r"seeds must be in \[0, 2\*\*32\), got -1"),
        (2**32, ValueError, r"seeds must be in \[0, 2\*\*32\)"),
        (1.5, TypeError, r"seeds must be integers, got 1.5"),
        ("0", TypeError, r"seeds must be integers, got '0'"),
        (True, TypeError, r"seeds must be integers, got True"),
    ],
    ids=["negative", "too-large", "float", "str", "bool"],
)
def test_solve_rejects_bad_seed(seed, exc, match):
    with pytest.raises(exc, match=match):
        ebmbd.solve(good_vector_problem(), ebmbd.MBD(num_samples=4, num_steps=2), seed=seed)


def test_solve_batch_rejects_empty_seeds():
    with pytest.raises(ValueError, match=r"seeds is empty; pass at least one seed"):
        ebmbd.solve_batch(good_vector_problem(), ebmbd.MBD(num_samples=4, num_steps=2), seeds=[])


def test_solve_batch_rejects_bad_seed_in_list():
    with pytest.raises(ValueError, match=r"seeds must be in \[0, 2\*\*32\), got -7"):
        ebmbd.solve_batch(good_vector_problem(), ebmbd.MBD(num_samples=4, num_steps=2), seeds=[0, -7])


def test_projection_needs_a_differentiable_problem():
    class HostProblem:
        decision_shape = (2,)

        def evaluate(self, d):
            raise AssertionError("never evaluated")

        def outputs(self, d):
            return {"x": d}

    with pytest.raises(TypeError, match=r"ProjectedMBD needs a differentiable JAX problem"):
        ebmbd.solve(HostProblem(), ebmbd.ProjectedMBD(num_samples=4, num_steps=2))


# --------------------------------------------------------------------------- the 2D environment
@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(radius=0.0), r"radius must be positive, got 0.0"),
        (dict(circles=np.zeros((3, 2))), r"circles must be a non-empty \(M, 3\) array"),
        (dict(circles=np.zeros((0, 3))), r"circles must be a non-empty \(M, 3\) array"),
        (dict(circles=[[0.0, 0.0, -1.0]]), r"every circle radius must be positive"),
        (dict(start=(0.0, 0.0, 0.0)), r"start must be a 2-D point \(x, y\), got shape \(3,\)"),
        (dict(target=5.0), r"target must be a 2-D point"),
        (dict(horizon=0), r"horizon must be a positive integer"),
    ],
    ids=["radius", "circles-shape", "circles-empty", "circle-radius", "start", "target", "horizon"],
)
def test_obstacles2d_rejects(kw, match):
    with pytest.raises(ValueError, match=match):
        obstacles2d.problem(**kw)


# --------------------------------------------------------------------------- output directories
def test_out_dir_not_empty_needs_resume_or_force(tmp_path):
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(RunDirError, match=r"is not empty; pass --resume to continue that run or --force"):
        prepare_out_dir(tmp_path)


def test_out_dir_force_and_resume_conflict(tmp_path):
    with pytest.raises(RunDirError, match=r"--force and --resume are mutually exclusive"):
        prepare_out_dir(tmp_path / "new", force=True, resume=True)


def test_out_dir_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(RunDirError, match=r"exists and is not a directory"):
        prepare_out_dir(f, resume=True)


def test_run_dir_error_is_a_value_error():
    assert issubclass(RunDirError, ValueError)


# --------------------------------------------------------------------------- CLI
def _cli(argv, capsys):
    """Run the CLI in-process; returns (exit status, stderr). argparse errors exit via SystemExit."""
    try:
        rc = cli.main(argv)
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


def _assert_one_line(err: str, match: str):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("ebmbd: error: "), err
    assert match in lines[0], err


def test_cli_unknown_environment(capsys):
    rc, err = _cli(["solve", "mars"], capsys)
    assert rc == 2
    _assert_one_line(err, "unknown environment 'mars'; choose one of")


def test_cli_unknown_method(capsys):
    rc, err = _cli(["solve", "obstacles2d", "--method", "dpcc"], capsys)
    assert rc == 2
    _assert_one_line(err, "unknown method 'dpcc' for obstacles2d; choose one of")


def test_cli_non_positive_samples(capsys):
    rc, err = _cli(["solve", "obstacles2d", "--samples", "0"], capsys)
    assert rc == 2
    assert "argument --samples: expected a positive integer, got 0" in err.strip().splitlines()[-1]


def test_cli_non_integer_steps(capsys):
    rc, err = _cli(["solve", "obstacles2d", "--steps", "ten"], capsys)
    assert rc == 2
    assert "argument --steps: expected a positive integer, got 'ten'" in err.strip().splitlines()[-1]


def test_cli_non_positive_temperature(capsys):
    rc, err = _cli(["solve", "obstacles2d", "--temperature", "0", "--samples", "4", "--steps", "2"], capsys)
    assert rc == 2
    _assert_one_line(err, "temperature must be a positive finite number, got 0.0")


def test_cli_negative_seed(capsys):
    rc, err = _cli(["solve", "obstacles2d", "--seed", "-1", "--samples", "4", "--steps", "2"], capsys)
    assert rc == 2
    _assert_one_line(err, "seeds must be in [0, 2**32), got -1")


def test_cli_reproduce_unknown_method(capsys, tmp_path):
    rc, err = _cli(["reproduce", "table1", "--methods", "mbd,mppi", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2
    _assert_one_line(err, "unknown method(s) ['mppi']")
    assert not (tmp_path / "o").exists(), "a rejected run must not create its --out directory"


@pytest.mark.parametrize(
    "flag, value, match",
    [
        ("--trajectories", "0", "--trajectories must be positive, got 0"),
        ("--chunk", "-2", "--chunk must be positive, got -2"),
        ("--projection-trajectories", "-1", "--projection-trajectories must be >= 0, got -1"),
    ],
)
def test_cli_reproduce_bad_counts(capsys, tmp_path, flag, value, match):
    rc, err = _cli(["reproduce", "table1", flag, value, "--out", str(tmp_path / "o")], capsys)
    assert rc == 2
    _assert_one_line(err, match)


def test_cli_reproduce_refuses_non_empty_out(capsys, tmp_path):
    (tmp_path / "notes.txt").write_text("keep me")
    rc, err = _cli(["reproduce", "table1", "--out", str(tmp_path)], capsys)
    assert rc == 2
    _assert_one_line(err, "is not empty; pass --resume to continue that run or --force to overwrite it")
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_cli_reproduce_force_and_resume_together(capsys, tmp_path):
    rc, err = _cli(["reproduce", "table1", "--force", "--resume", "--out", str(tmp_path)], capsys)
    assert rc == 2
    assert "argument --resume: not allowed with argument --force" in err.strip().splitlines()[-1]


def test_cli_reproduce_requires_out(capsys):
    rc, err = _cli(["reproduce", "table1"], capsys)
    assert rc == 2
    assert "the following arguments are required: --out" in err.strip().splitlines()[-1]


def test_cli_unknown_experiment(capsys):
    rc, err = _cli(["reproduce", "table9", "--out", "x"], capsys)
    assert rc == 2
    assert "invalid choice: 'table9'" in err.strip().splitlines()[-1]


def test_cli_unknown_command(capsys):
    rc, err = _cli(["optimise"], capsys)
    assert rc == 2
    assert "invalid choice: 'optimise'" in err.strip().splitlines()[-1]


def test_cli_demo_refuses_to_overwrite(capsys, tmp_path):
    (tmp_path / "demo.png").write_bytes(b"old")
    rc, err = _cli(["demo", "--out", str(tmp_path), "--seeds", "1"], capsys)
    assert rc == 2
    _assert_one_line(err, "already holds demo.png; pass --force to overwrite it")
    assert (tmp_path / "demo.png").read_bytes() == b"old"


def test_cli_demo_out_is_a_file(capsys, tmp_path):
    f = tmp_path / "demo"
    f.write_text("x")
    rc, err = _cli(["demo", "--out", str(f)], capsys)
    assert rc == 2
    _assert_one_line(err, "exists and is not a directory")


def test_cli_demo_zero_seeds(capsys):
    rc, err = _cli(["demo", "--seeds", "0"], capsys)
    assert rc == 2
    assert "argument --seeds: expected a positive integer, got 0" in err.strip().splitlines()[-1]


# --------------------------------------------------------------------------- the UVMS task and its backends
@pytest.fixture
def uvms():
    pytest.importorskip("mujoco")
    return get_env("uvms")


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        (dict(backend="bullet"), ValueError, r"unknown backend 'bullet'; choose one of: mujoco, mjx"),
        (dict(backend=None), TypeError, r"backend must be a string such as 'mujoco' or 'mjx', got NoneType"),
        (dict(horizon=0), ValueError, r"horizon must be a positive integer, got 0"),
        (dict(horizon=1.5), ValueError, r"horizon must be a positive integer, got 1.5"),
        (
            dict(control_weights=(0.1, 0.1, 0.1)),
            ValueError,
            r"control_weights must be 11 non-negative numbers",
        ),
        (dict(control_weights=(-0.1,) * 11), ValueError, r"control_weights must be 11 non-negative numbers"),
        (dict(timestep=0.5), ValueError, r"timestep must be in \(0, 0.1\] s, got 0.5"),
        (
            dict(arm_start=(10.0, 10.0, 10.0)),
            ValueError,
            r"arm start \(10.0, 10.0, 10.0\) is outside the joint",
        ),
    ],
    ids=[
        "backend-name",
        "backend-type",
        "horizon-zero",
        "horizon-float",
        "weights-shape",
        "weights-neg",
        "timestep",
        "arm-start",
    ],
)
def test_uvms_problem_rejects(uvms, kw, exc, match):
    with pytest.raises(exc, match=match):
        uvms.problem(**kw)


def test_uvms_backend_registry_rejects_unknown_name():
    pytest.importorskip("mujoco")
    from ebmbd.backends import backend_class

    with pytest.raises(ValueError, match=r"unknown backend 'MJX'; choose one of: mujoco, mjx"):
        backend_class("MJX")


def test_cli_table2_unknown_backend_leaves_no_out_dir(uvms, capsys, tmp_path):
    rc, err = _cli(["reproduce", "table2", "--backend", "physx", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2
    _assert_one_line(err, "unknown backend 'physx'; choose one of: mujoco, mjx")
    assert not (tmp_path / "o").exists()


def test_cli_table2_bad_counts(uvms, capsys, tmp_path):
    rc, err = _cli(["reproduce", "table2", "--horizon", "0", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2
    _assert_one_line(err, "--horizon must be positive, got 0")
