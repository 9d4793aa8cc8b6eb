"""Records that cannot lie: they name their command, settings, version and seed; resume checks
them; a run locks its --out; summaries never drop a missing record; corrupt records are kept aside."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ebmbd.cli import main as cli
from ebmbd.experiments import common

# the smallest `reproduce figures --only kappa`: κ = 10 and MBD, 2 seeds each, 16 samples, 5 steps
KAPPA = ["reproduce", "figures", "--only", "kappa", "--kappas", "10", "--kappa-seeds", "2"]
KAPPA += ["--kappa-samples", "16", "--kappa-steps", "5"]
SETTINGS = {"method": "MBD(num_samples=16)", "problem": {"field_seed": 0}, "batch": 2}


def _recs(out: Path) -> list[Path]:
    return sorted((out / "records").glob("*.json"))


def _body(p: Path) -> dict:
    rec = json.loads(p.read_text())
    return {k: v for k, v in rec.items() if k not in ("runtime_s", "compile_s")}


@pytest.fixture(scope="module")
def kappa_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("kappa") / "run"
    assert cli([*KAPPA, "--out", str(out)]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    (dst / ".lock").unlink(missing_ok=True)
    return dst


# -- every record says what made it --------------------------------------------------------------


def test_each_record_carries_command_settings_version_and_seed(kappa_dir):
    from ebmbd import __version__

    recs = _recs(kappa_dir)
    assert len(recs) == 2 * 2, "figures record one file per (configuration, seed)"
    for p in recs:
        meta = json.loads(p.read_text())["meta"]
        assert meta["command"] == "figures"
        assert meta["version"] == __version__
        assert p.name == common.record_path(kappa_dir, meta["group"], meta["seed"]).name
        assert meta["fingerprint"] == common.fingerprint(meta["settings"])
        assert "num_samples=16" in meta["settings"]["method"] and meta["settings"]["batch"] == 2
    assert json.loads((kappa_dir / "run.json").read_text())["command"] == "figures"


# -- resume refuses, or recomputes, what another command or other settings made ---------------------


def test_resume_of_another_commands_directory_is_refused(kappa_dir, tmp_path, capsys):
    out = _copy(kappa_dir, tmp_path / "o")
    assert cli(["reproduce", "table1", "--out", str(out), "--resume", "--methods", "mbd"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a 'reproduce figures' run, not 'reproduce table1'" in err[0]


def test_resume_refuses_a_record_another_command_wrote_under_the_same_name(tmp_path):
    """table1 and table2 both name records <method>__seedNNNNN.json: the meta tells them apart."""
    with common.open_run(tmp_path / "o", "table2") as run:
        run.write("mbd", 0, SETTINGS, {"method": "mbd", "seed": 0, "cost": 1.0, "outcome": "success"})
    (tmp_path / "o" / "run.json").unlink()  # even without the directory's manifest
    with (
        common.open_run(tmp_path / "o", "table1", resume=True) as run,
        pytest.raises(common.StaleRecordError, match="made by 'reproduce table2', not 'reproduce table1'"),
    ):
        run.pending("mbd", [0], SETTINGS, ("cost",))


def test_resume_refuses_records_made_under_other_settings_and_names_the_setting(tmp_path):
    with common.open_run(tmp_path / "o", "comparison") as run:
        run.write("field__mbd", 0, SETTINGS, {"cost": 1.0})
    other = {**SETTINGS, "problem": {"field_seed": 1}}
    with common.open_run(tmp_path / "o", "comparison", resume=True) as run:
        assert run.pending("field__mbd", [0], SETTINGS) == []
        with pytest.raises(
            common.StaleRecordError, match=r"field__mbd__seed00000.json .*field_seed was 0, now 1"
        ):
            run.pending("field__mbd", [0], other)
        with pytest.raises(common.StaleRecordError, match="batch was 2, now 4"):
            run.pending("field__mbd", [0], {**SETTINGS, "batch": 4})


def test_resume_refuses_records_of_another_results_revision(tmp_path, monkeypatch):
    """Same settings and package version, but code whose numbers differ: the record is refused,
    and a record without the field (made before it existed) counts as revision 1."""
    r = common.RESULTS_REVISION
    assert r >= 2
    with common.open_run(tmp_path / "o", "comparison") as run:
        path = run.write("field__mbd", 0, SETTINGS, {"cost": 1.0})
    assert json.loads(path.read_text())["meta"]["results_revision"] == r
    with common.open_run(tmp_path / "o", "comparison", resume=True) as run:
        assert run.pending("field__mbd", [0], SETTINGS) == []
    monkeypatch.setattr(common, "RESULTS_REVISION", r + 1)
    with (
        common.open_run(tmp_path / "o", "comparison", resume=True) as run,
        pytest.raises(common.StaleRecordError, match=f"results revision {r}, this is {r + 1}"),
    ):
        run.pending("field__mbd", [0], SETTINGS)
    monkeypatch.setattr(common, "RESULTS_REVISION", r)
    rec = json.loads(path.read_text())
    del rec["meta"]["results_revision"]
    path.write_text(json.dumps(rec))
    with (
        common.open_run(tmp_path / "o", "comparison", resume=True) as run,
        pytest.raises(common.StaleRecordError, match=f"results revision 1, this is {r}"),
    ):
        run.pending("field__mbd", [0], SETTINGS)


def test_comparison_resume_with_another_field_seed_is_refused(tmp_path):
    """The settings `reproduce comparison` fingerprints hold the field seed: field 0's record is
    refused for field 1 (before, field 0's cost was reported under field 1)."""
    from ebmbd.experiments import comparison

    a = comparison.settings("field", "mbd", [0], 25, field_seed=0)
    b = comparison.settings("field", "mbd", [0], 25, field_seed=1)
    with common.open_run(tmp_path / "o", "comparison") as run:
        run.write("field__mbd", 0, a, {"task": "field", "method": "mbd", "seed": 0, "cost": 1.0})
    with common.open_run(tmp_path / "o", "comparison", resume=True) as run:
        assert run.pending("field__mbd", [0], a) == []
        with pytest.raises(common.StaleRecordError, match=r"problem.field_seed was 0, now 1"):
            run.pending("field__mbd", [0], b)


def test_method_settings_name_a_callable_the_same_in_every_process():
    code = (
        "from ebmbd import presets; from ebmbd.experiments import common; "
        "print(common.method_settings(presets.method('direct-nlp-warm')))"
    )
    texts = set()
    for prefix in ("", "import ebmbd; "):  # two processes, one with more allocated first
        cmd = [sys.executable, "-c", prefix + code]
        run = subprocess.run(cmd, capture_output=True, text=True, check=True)
        texts.add(run.stdout)
    assert len(texts) == 1, texts  # a resume in another process must see the same settings
    (text,) = texts
    assert "eb_mbd_warm_start" in text and " at 0x" not in text


def test_table2_settings_cover_samples_and_steps():
    import argparse

    pytest.importorskip("mujoco")
    from ebmbd.experiments import table2

    def config(samples, steps):
        args = argparse.Namespace(samples=samples, steps=steps, horizon=4, backend="mujoco", chunk=2)
        problem, methods = table2._problem(args), table2._methods(args)
        return table2.settings(args, problem, methods["eb-mbd"], [0, 1])

    a, b = config(16, 5), config(32, 8)
    assert common.fingerprint(a) != common.fingerprint(b)
    assert any("num_samples=16" in d for d in common._diff(a, b))


def test_resume_with_other_settings_refuses_then_recompute_stale_recomputes(kappa_dir, tmp_path, capsys):
    out = _copy(kappa_dir, tmp_path / "o")
    before = {p.name: _body(p) for p in _recs(out)}
    changed = [*KAPPA[:-2], "--kappa-steps", "6"]
    assert cli([*changed, "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not belong to this run" in err[0] and "num_steps=5" in err[0]
    assert "--recompute-stale" in err[0]
    assert {p.name: _body(p) for p in _recs(out)} == before, "a refused resume changes nothing"
    assert cli([*changed, "--out", str(out), "--resume", "--recompute-stale"]) == 0
    assert "is stale" in capsys.readouterr().err
    assert len(list((out / "records" / "stale").glob("*.json"))) == 4
    for p in _recs(out):
        assert "num_steps=6" in json.loads(p.read_text())["meta"]["settings"]["method"]


def test_recompute_stale_needs_resume(tmp_path, capsys):
    assert cli([*KAPPA, "--out", str(tmp_path / "o"), "--recompute-stale"]) == 2
    assert "--recompute-stale applies to --resume only" in capsys.readouterr().err


# -- corrupt records are named, kept aside and recomputed -------------------------------------------


@pytest.mark.parametrize("content", ['{"seed": 0, "alive_fra', "", "{}", "[1, 2]"])
def test_corrupt_record_is_named_moved_aside_and_recomputed(tmp_path, content):
    with common.open_run(tmp_path / "o", "figures") as run:
        run.write("g", 0, SETTINGS, {"cost": 1.0})
        path = common.record_path(run.out, "g", 0)
        path.write_text(content)
    with common.open_run(tmp_path / "o", "figures", resume=True) as run:
        assert run.pending("g", [0, 1], SETTINGS, ("cost",)) == [0, 1]
    kept = tmp_path / "o" / "records" / "corrupt" / path.name
    assert kept.read_text() == content and not path.exists()


def test_corrupt_record_in_a_real_resume(kappa_dir, tmp_path, capsys):
    out = _copy(kappa_dir, tmp_path / "o")
    victim = _recs(out)[0]
    want = _body(victim)
    victim.write_text(victim.read_text()[:40])  # truncated
    assert cli([*KAPPA, "--out", str(out), "--resume"]) == 0
    err = capsys.readouterr().err
    assert f"records/{victim.name} is corrupt" in err
    assert (out / "records" / "corrupt" / victim.name).exists()
    assert _body(victim) == want, "the recomputed record equals the original"


def test_figures_resume_recomputes_only_the_missing_seed(kappa_dir, tmp_path):
    out = _copy(kappa_dir, tmp_path / "o")
    recs = _recs(out)
    recs[1].unlink()
    kept = {p: p.stat().st_mtime_ns for p in recs if p != recs[1]}
    assert cli([*KAPPA, "--out", str(out), "--resume"]) == 0
    assert recs[1].exists()
    assert {p: p.stat().st_mtime_ns for p in kept} == kept


# -- summaries never drop a missing record ---------------------------------------------------------


def test_summary_with_a_missing_record_names_the_count_and_fails(tmp_path, capsys, monkeypatch):
    real = common.Run.write

    def lose_seed_1(self, group, seed, settings, data):
        if seed == 1 and group == "kappa__mbd":
            return None  # as if another process had deleted it
        return real(self, group, seed, settings, data)

    monkeypatch.setattr(common.Run, "write", lose_seed_1)
    rc = cli([*KAPPA, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert "1 of 2 records are missing" in err[-1] and "kappa__mbd seeds 1" in err[-1]
    assert not (tmp_path / "o" / "kappa_sweep.json").exists(), "no table from partial data"


def test_load_raises_on_missing_records(tmp_path):
    with common.open_run(tmp_path / "o", "table1") as run:
        run.write("mbd", 0, SETTINGS, {"cost": 1.0})
        with pytest.raises(common.IncompleteRunError, match=r"2 of 3 records are missing .*mbd seeds 1, 2"):
            run.load({"mbd": [0, 1, 2]})


# -- one run per --out ------------------------------------------------------------------------------


def test_second_run_on_a_locked_out_is_refused_even_with_force(tmp_path):
    with common.open_run(tmp_path / "o", "table1") as run:
        run.write("mbd", 0, SETTINGS, {"cost": 1.0})
        for kw in ({}, {"force": True}, {"resume": True}):
            with (
                pytest.raises(
                    common.RunDirError, match=rf"in use by another ebmbd run \(pid {os.getpid()}\)"
                ),
                common.open_run(tmp_path / "o", "table1", **kw),
            ):
                pass
        assert common.record_path(run.out, "mbd", 0).exists(), "--force deleted nothing"
    with common.open_run(tmp_path / "o", "table1", resume=True):  # released at the end of the run
        pass


def test_a_lock_file_left_by_a_dead_process_does_not_block(tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    out = tmp_path / "o"
    out.mkdir()
    (out / ".lock").write_text(dead.stdout)  # a run that was SIGKILLed leaves its pid behind
    with common.open_run(out, "table1") as run:
        assert (run.out / ".lock").read_text().strip() == str(os.getpid())


def _env():
    env = dict(os.environ)
    env.setdefault("JAX_PLATFORMS", "cpu")
    env["PYTHONPATH"] = os.pathsep.join([str(Path(common.__file__).parents[2]), env.get("PYTHONPATH", "")])
    return env


def test_two_reproduce_commands_on_one_out_at_once(tmp_path, capsys):
    """The second is refused (also under --force) while the first runs; the first completes whole.

    The first runs in a subprocess; the second, in this process, starts as soon as the first
    holds its lock (a second subprocess would spend seconds importing JAX first)."""
    out = tmp_path / "o"
    first = subprocess.Popen(
        [sys.executable, "-m", "ebmbd.cli", *KAPPA, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    t0 = time.monotonic()
    while not ((out / ".lock").exists() and (out / ".lock").read_text().strip() == str(first.pid)):
        assert first.poll() is None, first.communicate()[1][-2000:]
        assert time.monotonic() - t0 < 120, "the first run never took its lock"
        time.sleep(0.01)
    rc_force = cli([*KAPPA, "--out", str(out), "--force"])
    rc_resume = cli([*KAPPA, "--out", str(out), "--resume"])
    still_running = first.poll() is None
    _, err = first.communicate(timeout=600)
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc_force == rc_resume == 2
    assert lines == 2 * [
        f"ebmbd: error: --out {out} is in use by another ebmbd run (pid {first.pid}); wait for it to "
        "finish or pick another --out (--force does not override this)"
    ]
    assert still_running, "the refusals must have happened while the first run held the lock"
    assert first.returncode == 0, err[-2000:]
    assert len(_recs(out)) == 2 * 2  # κ = 10 and MBD, 2 seeds each: nothing deleted
    rows = json.loads((out / "kappa_sweep.json").read_text())["rows"]
    assert set(rows) == {"kappa=10", "mbd"}
    # and after it, the directory is free again
    assert cli([*KAPPA, "--out", str(out), "--resume"]) == 0


# -- the output directory argument ------------------------------------------------------------------


def test_empty_out_is_rejected(capsys):
    assert cli([*KAPPA, "--out", ""]) == 2
    assert "--out is empty" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", [["table1"], ["table2"], ["comparison"]])
def test_empty_methods_list_is_rejected(cmd, tmp_path, capsys):
    assert cli(["reproduce", *cmd, "--out", str(tmp_path / "o"), "--methods", ","]) == 2
    assert "empty --methods ','" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
