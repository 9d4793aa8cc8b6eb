"""``--executor ray``: the same records as a local run, retries of killed workers, resume after a
killed driver, task errors as the local error, and ``ebmbd sweep`` on Ray Tune.

One local Ray instance (2 CPUs) serves the whole module. Its workers share a JAX compilation
cache (only compilation time is saved: the executables are those a fresh compile makes).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from ebmbd.cli import main as cli
from ebmbd.experiments import common, executor

# 4 seeds of EB-MBD in chunks of 2: two Ray tasks
SMALL = ["reproduce", "table1", "--trajectories", "4", "--projection-trajectories", "0"]
SMALL += ["--chunk", "2", "--methods", "eb-mbd"]
TOTAL = 4
RUNTIME_KEYS = ("runtime_s", "compile_s")
WORKER_ENV = (
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    "RAY_worker_niceness",
)


def _records(out: Path) -> list[Path]:
    d = out / "records"
    return sorted(d.glob("*.json")) if d.is_dir() else []


def _body(p: Path) -> dict:
    rec = json.loads(p.read_text())
    return {k: v for k, v in rec.items() if k not in RUNTIME_KEYS}


def _assert_same_records(ref: Path, got: Path) -> None:
    want = _records(ref)
    assert [p.name for p in _records(got)] == [p.name for p in want]
    for p in want:
        assert _body(p) == _body(got / "records" / p.name), p.name


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    ray = pytest.importorskip("ray")
    cache = tmp_path_factory.mktemp("jax-cache")
    old = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update({WORKER_ENV[0]: str(cache), WORKER_ENV[1]: "0"})  # inherited by the workers only
    os.environ.setdefault("RAY_worker_niceness", "0")
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env=_worker_env())
    finally:
        for k, v in old.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    yield {"address": ray.get_runtime_context().gcs_address, "cache": cache}
    ray.shutdown()


def _worker_env():
    return {"env_vars": {"JAX_PLATFORMS": "cpu"}}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The local run of SMALL."""
    out = tmp_path_factory.mktemp("local") / "run"
    assert cli([*SMALL, "--out", str(out)]) == 0
    assert len(_records(out)) == TOTAL
    return out


def test_ray_table1_records_are_identical_to_local(cluster, reference, tmp_path):
    out = tmp_path / "ray"
    assert cli([*SMALL, "--out", str(out), "--executor", "ray"]) == 0
    _assert_same_records(reference, out)
    rows = [json.loads((d / "table1.json").read_text())["rows"]["eb-mbd"] for d in (out, reference)]
    for r in rows:
        r.pop("runtime_s")
    assert rows[0] == rows[1], "the same table"


@pytest.mark.slow
def test_a_task_error_is_raised_on_the_driver_as_the_local_error(cluster, tmp_path):
    from ebmbd.envs import obstacles2d

    problem = obstacles2d.problem()
    errors = {}
    for kind in ("local", "ray"):
        job = executor.Job("bad", {"batch": 2}, problem, "not-a-method", [0, 1], 2, lambda res, i: {})
        with common.open_run(tmp_path / kind, "test") as run, pytest.raises(TypeError) as e:
            executor.run_jobs(run, [job], executor.Executor(kind))
        errors[kind] = e.value
    assert type(errors["ray"]) is TypeError, "the task's own exception, not a Ray wrapper"
    assert str(errors["ray"]) == str(errors["local"])
    assert "method must be an ebmbd method" in str(errors["ray"])


def test_executor_ray_without_ray_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    assert cli([*SMALL, "--out", str(tmp_path / "o"), "--executor", "ray"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'pip install -e ".[ray]"' in err[0], err
    assert not (tmp_path / "o").exists(), "refused before --out was created"


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--max-retries", "-1"], "--max-retries"),
        (["--task-cpus", "0"], "--task-cpus"),
        (["--address", "10.0.0.1:6379"], "--address applies to --executor ray"),
    ],
)
def test_bad_executor_flags_are_refused_before_anything_runs(tmp_path, capsys, flags, message):
    assert cli([*SMALL, "--out", str(tmp_path / "o"), *flags]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# -- faults ------------------------------------------------------------------------------------------


def _parent(pid: int) -> int:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return 0
    return int(stat.rpartition(")")[2].split()[1])


def _ours(pid: int) -> bool:
    """Whether ``pid`` descends from this process (a worker of the Ray instance the fixture
    started), not a worker of another Ray instance on the same machine."""
    me = os.getpid()
    while pid > 1:
        pid = _parent(pid)
        if pid == me:
            return True
    return False


def _task_pids() -> list[int]:
    """This Ray instance's processes running a chunk now (Ray titles a busy worker
    ``ray::<task name>``)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        if cmd.startswith(b"ray::ebmbd.solve_chunk") and _ours(int(d.name)):
            pids.append(int(d.name))
    return pids


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_the_run_completes(cluster, reference, tmp_path):
    killed: list[int] = []
    done = threading.Event()

    def killer():
        while not done.is_set() and not killed:
            for pid in _task_pids():
                try:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                except ProcessLookupError:
                    continue
                break
            time.sleep(0.02)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    try:
        rc = cli([*SMALL, "--out", str(tmp_path / "ray"), "--executor", "ray", "--max-retries", "2"])
    finally:
        done.set()
        t.join()
    assert killed, "no worker was running a chunk to be killed"
    assert rc == 0
    _assert_same_records(reference, tmp_path / "ray")


def _subprocess_env(cluster) -> dict:
    env = dict(os.environ)
    env.update(JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1")
    env.update({WORKER_ENV[0]: str(cluster["cache"]), WORKER_ENV[1]: "0"})
    return env


@pytest.mark.slow
def test_a_killed_driver_resumes_with_the_same_records(cluster, reference, tmp_path):
    out = tmp_path / "run"
    # one task at a time (each reserves both CPUs), so the driver dies with a chunk still out
    cmd = [sys.executable, "-m", "ebmbd.cli", *SMALL, "--out", str(out), "--executor", "ray"]
    cmd += ["--address", cluster["address"], "--task-cpus", "2"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_subprocess_env(cluster)
    )
    t0 = time.monotonic()
    while not _records(out):
        if proc.poll() is not None:
            pytest.fail(f"driver ended (rc {proc.returncode}) early: {proc.communicate()[1][-2000:]}")
        if time.monotonic() - t0 > 600:
            proc.kill()
            pytest.fail("no record appeared in time")
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    n = len(_records(out))
    assert 0 < n < TOTAL, "the driver must die with records still to compute"
    assert cli([*SMALL, "--out", str(out), "--executor", "ray", "--resume"]) == 0
    _assert_same_records(reference, out)


# -- ebmbd sweep --------------------------------------------------------------------------------------

SWEEP = ["sweep", "--family", "random-field", "--method", "eb-mbd", "--param", "barrier.mu=0.1,1,10,100"]
SWEEP += ["--tasks", "1", "--seeds", "0:2", "--samples", "8", "--steps", "3"]


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    assert cli([*SWEEP, "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_sweep_over_four_barrier_settings_writes_its_table(local_sweep):
    data = json.loads((local_sweep / "sweep.json").read_text())
    assert [t["setting"]["barrier.mu"] for t in data["trials"]] == [0.1, 1, 10, 100]
    for t in data["trials"]:
        assert t["n"] == 2 and len(t["solves"]) == 2 and {s["task"] for s in t["solves"]} == {0}
        assert 0 <= t["feasible_pct"] <= 100
    assert data["best"]["setting"] in [t["setting"] for t in data["trials"]]
    md = (local_sweep / "sweep.md").read_text().splitlines()
    assert md[0].startswith("| barrier.mu | N | Feasible %") and len(md) == 2 + 4


def test_sweep_rejects_an_unknown_setting_before_solving(tmp_path, capsys):
    args = ["sweep", "--param", "barrier.kapa=1,2", "--out", str(tmp_path / "o")]
    assert cli(args) == 2
    err = capsys.readouterr().err
    assert "no field 'kapa'" in err and "kappa" in err
    assert not (tmp_path / "o").exists()


def test_sweep_families_are_the_task_families():
    """One registry: ``ebmbd sweep --family`` takes every family of ``ebmbd.envs.families``."""
    import argparse

    from ebmbd.envs import families
    from ebmbd.experiments import sweep

    assert sweep.FAMILIES is families.FAMILIES
    assert {"random-field", "random-field-unicycle", "uvms"} <= set(families.FAMILIES)
    assert set(families.family_names()) <= set(families.FAMILIES)
    name = families.family_names()[0]
    p = argparse.ArgumentParser()
    sweep.add_arguments(p)
    args = p.parse_args(["--family", name, "--param", "barrier.mu=1,10", "--tasks", "2", "--out", "unused"])
    spec, params = sweep._spec(args)  # builds every setting, solves nothing
    assert spec.tasks == (0, 2) and params == [("barrier.mu", [1, 10])]  # tune tasks: even seeds
    assert spec.build(2).decision_shape == families.problem(name, 2).decision_shape


@pytest.mark.slow
def test_sweep_on_ray_tune_gives_the_local_numbers(cluster, local_sweep, tmp_path):
    out = tmp_path / "tune"
    assert cli([*SWEEP, "--out", str(out), "--executor", "ray"]) == 0
    got, want = (json.loads((d / "sweep.json").read_text())["trials"] for d in (out, local_sweep))
    assert got == want
    assert (out / "sweep.md").read_text() == (local_sweep / "sweep.md").read_text()


# -- ebmbd sweep --resume -------------------------------------------------------------------------------

SMALL_SWEEP = ["sweep", "--tasks", "1", "--seeds", "0:2", "--samples", "8", "--steps", "3"]


def test_sweep_resume_solves_only_the_settings_without_a_record(tmp_path, capsys, monkeypatch):
    """The records, fingerprints and lock of a sweep; the solves are replaced by a function of
    the setting, so that the test counts them (the real solves: the sweep tests above)."""
    from ebmbd.experiments import sweep

    solved = []

    def evaluate(setting, spec):
        solved.append(dict(setting))
        mu = float(setting["barrier.mu"])
        solves = [
            {"task": 0, "seed": s, "cost": mu + s, "feasible": s == 0, "margin": 0.0} for s in spec.seeds
        ]
        return {**sweep.summarise(solves), "solves": solves}

    monkeypatch.setattr(sweep, "evaluate", evaluate)
    out = tmp_path / "sweep"
    assert cli([*SMALL_SWEEP, "--param", "barrier.mu=1", "--out", str(out)]) == 0
    first = json.loads((out / "sweep.json").read_text())["trials"]
    (rec,) = _records(out)
    assert rec.name == "trial__seed00000.json" and solved == [{"barrier.mu": 1}]
    kept = rec.stat().st_mtime_ns
    # the grid grows by a setting: --resume keeps mu=1 (grid place 0) and solves only mu=10
    grown = [*SMALL_SWEEP, "--param", "barrier.mu=1,10", "--out", str(out)]
    assert cli(grown) == 2, "a non-empty --out needs --resume or --force"
    with common.open_run(out, "sweep", resume=True):  # another live run holds --out
        assert cli([*grown, "--resume"]) == 2
    assert "in use by another ebmbd run" in capsys.readouterr().err
    assert cli([*grown, "--resume"]) == 0
    assert solved == [{"barrier.mu": 1}, {"barrier.mu": 10}]
    assert rec.stat().st_mtime_ns == kept, "the finished setting was not written again"
    assert [p.name for p in _records(out)] == ["trial__seed00000.json", "trial__seed00001.json"]
    trials = json.loads((out / "sweep.json").read_text())["trials"]
    assert [t["setting"]["barrier.mu"] for t in trials] == [1, 10]
    assert trials[0] == first[0] and trials[1]["mean_feasible_cost"] == 10.0
    md = (out / "sweep.md").read_text().splitlines()
    assert len(md) == 2 + 2 and md[2].startswith("| 1 | 2 | 50.0 | 1.5 | 1.0 |")
    # a record made with other settings (here another --samples) is refused, naming it
    other = [*grown[:6], "4", *grown[7:], "--resume"]
    assert other[5:7] == ["--samples", "4"]
    assert cli(other) == 2
    err = capsys.readouterr().err
    assert "records/trial__seed00000.json" in err and "--recompute-stale" in err
    assert len(solved) == 2, "refused before solving"
    # --recompute-stale solves both settings again under the new settings
    assert cli([*other, "--recompute-stale"]) == 0 and len(solved) == 4
    assert len(list((out / "records" / "stale").glob("*.json"))) == 2
