"""Long runs never lose work: atomic records, resume after SIGTERM and SIGKILL, identical final table."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ebmbd.experiments import common

TABLE1_ARGS = [
    "reproduce",
    "table1",
    "--trajectories",
    "6",
    "--projection-trajectories",
    "0",
    "--chunk",
    "2",
    "--methods",
    "mbd,eb-mbd",
]
TOTAL = 12  # 6 seeds x 2 methods
RUNTIME_KEYS = {"runtime_s"}


def _env(cache: Path):
    env = dict(os.environ)
    env.setdefault("JAX_PLATFORMS", "cpu")
    env["PYTHONUNBUFFERED"] = "1"
    # Share compiled executables between the runs of one test: only compilation time is saved,
    # the executables (and so the numbers) are the ones a fresh compile produces.
    env["JAX_COMPILATION_CACHE_DIR"] = str(cache)
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    return env


def _cmd(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "ebmbd.cli", *TABLE1_ARGS, "--out", str(out), *extra]


def _start(cache: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        _cmd(out, *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(cache)
    )


def _records(out: Path) -> list[Path]:
    d = out / "records"
    return sorted(d.glob("*.json")) if d.is_dir() else []


def _tmp_files(out: Path) -> list[Path]:
    return [p for p in out.rglob("*") if p.is_file() and p.name.endswith(".tmp")]


def _interrupt_after(
    proc: subprocess.Popen, out: Path, more_than: int, sig: int, timeout: float = 240
) -> int:
    """Wait until ``out`` holds more than ``more_than`` records, then send ``sig``; returns (rc, stderr)."""
    t0 = time.monotonic()
    while len(_records(out)) <= more_than:
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"run ended (rc {proc.returncode}) before it could be interrupted: {err[-2000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail("no new record appeared in time")
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _assert_records_whole(out: Path) -> None:
    for p in _records(out):
        rec = json.loads(p.read_text())  # a half-written file would not parse
        assert {"method", "seed", "cost", "feasible", "actions", "states"} <= rec.keys(), p
        assert p.name == common.record_path(out, rec["method"], rec["seed"]).name


def _strip_runtimes(obj):
    if isinstance(obj, dict):
        return {k: _strip_runtimes(v) for k, v in obj.items() if k not in RUNTIME_KEYS}
    if isinstance(obj, list):
        return [_strip_runtimes(v) for v in obj]
    return obj


@pytest.mark.slow
def test_table1_kill_and_resume_gives_the_same_table(tmp_path, capsys):
    from ebmbd import cli

    ref_dir, run_dir, cache = tmp_path / "ref", tmp_path / "run", tmp_path / "jax-cache"
    # the uninterrupted reference
    ref = subprocess.run(_cmd(ref_dir), capture_output=True, text=True, env=_env(cache), timeout=300)
    assert ref.returncode == 0, ref.stderr[-2000:]
    assert len(_records(ref_dir)) == TOTAL

    # 1. SIGTERM partway: the CLI exits cleanly, says how to resume, leaves only whole records.
    rc, err = _interrupt_after(_start(cache, run_dir), run_dir, 0, signal.SIGTERM)
    n1 = len(_records(run_dir))
    assert rc == 143, err
    assert "rerun with --resume" in err.strip().splitlines()[-1]
    assert 0 < n1 < TOTAL
    assert _tmp_files(run_dir) == []
    _assert_records_whole(run_dir)
    assert not (run_dir / "table1.json").exists()

    # Rerunning without --resume is refused and deletes nothing.
    assert cli.main([*TABLE1_ARGS, "--out", str(run_dir)]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert len(_records(run_dir)) == n1

    # 2. Resume, then SIGKILL partway (no cleanup at all can run).
    rc, err = _interrupt_after(_start(cache, run_dir, "--resume"), run_dir, n1, signal.SIGKILL)
    n2 = len(_records(run_dir))
    assert rc == -signal.SIGKILL
    assert n1 < n2 < TOTAL, "the resumed run must add records and be stopped before the end"
    _assert_records_whole(run_dir)
    # What SIGKILL can leave at worst: a temporary file of a write that never reached its rename.
    stray = run_dir / "records" / ".mbd__seed00005.json.k1ll3d.tmp"
    stray.write_text('{"method": "mbd", "seed": 5, "co')

    # 3. Resume to the end.
    final = subprocess.run(
        _cmd(run_dir, "--resume"), capture_output=True, text=True, env=_env(cache), timeout=300
    )
    assert final.returncode == 0, final.stderr[-2000:]
    assert len(_records(run_dir)) == TOTAL
    assert _tmp_files(run_dir) == [], "stray temporary files must be cleaned up on resume"
    _assert_records_whole(run_dir)

    got = json.loads((run_dir / "table1.json").read_text())
    want = json.loads((ref_dir / "table1.json").read_text())
    assert set(got["rows"]) == {"mbd", "eb-mbd"}
    assert _strip_runtimes(got) == _strip_runtimes(want)
    # and the records themselves, trajectory by trajectory
    for p in _records(ref_dir):
        a = _strip_runtimes(json.loads(p.read_text()))
        b = _strip_runtimes(json.loads((run_dir / "records" / p.name).read_text()))
        assert a == b, p.name


# --------------------------------------------------------------------------- atomic writes (unit level)
def test_atomic_write_leaves_whole_file_and_no_tmp(tmp_path):
    p = tmp_path / "r.json"
    common.write_json_atomic(p, {"a": [1.0, float("inf"), float("nan")]})
    assert json.loads(p.read_text()) == {"a": [1.0, "inf", None]}
    assert [f.name for f in tmp_path.iterdir()] == ["r.json"]
    assert p.stat().st_mode & 0o644 == 0o644, "records must be readable like any other file"


def test_failed_atomic_write_keeps_the_old_file(tmp_path):
    p = tmp_path / "r.json"
    common.write_json_atomic(p, {"v": 1})
    with pytest.raises(TypeError, match="not JSON serializable"):
        common.write_json_atomic(p, {"v": object()})
    assert json.loads(p.read_text()) == {"v": 1}
    assert [f.name for f in tmp_path.iterdir()] == ["r.json"]


def test_stray_tmp_files_are_ignored_and_removed_on_resume(tmp_path):
    out = common.prepare_out_dir(tmp_path / "o")
    common.write_json_atomic(common.record_path(out, "mbd", 0), {"method": "mbd", "seed": 0})
    stray = out / "records" / ".mbd__seed00001.json.abcd.tmp"
    stray.write_text('{"method": "mb')
    # a half-written temporary file never counts as a finished trajectory
    assert common.pending_seeds(out, "mbd", [0, 1]) == [1]
    assert common.load_record(out, "mbd", 1) is None
    common.prepare_out_dir(out, resume=True)
    assert not stray.exists()
    assert common.load_record(out, "mbd", 0) == {"method": "mbd", "seed": 0}


def test_force_discards_previous_records_only(tmp_path):
    out = common.prepare_out_dir(tmp_path / "o")
    common.write_json_atomic(common.record_path(out, "mbd", 0), {"seed": 0})
    (out / "notes.txt").write_text("mine")
    common.prepare_out_dir(out, force=True)
    assert common.pending_seeds(out, "mbd", [0]) == [0]
    assert (out / "notes.txt").read_text() == "mine"


def test_wilson_interval_matches_the_closed_form_and_its_edge_cases():
    wilson_interval = common.wilson_interval
    lo, hi = wilson_interval(22, 50)  # p = 0.44, z = 1.96: 0.444 ± 0.133
    assert lo == pytest.approx(0.3116, abs=1e-3) and hi == pytest.approx(0.5769, abs=1e-3)
    assert wilson_interval(0, 5)[0] == 0.0 and 0.4 < wilson_interval(0, 5)[1] < 0.45
    assert wilson_interval(5, 5)[1] == 1.0
    assert all(v != v for v in wilson_interval(0, 0))  # nan


def test_table2_summary_reports_success_with_its_wilson_interval():
    from ebmbd.experiments import table2

    def rec(success, outcome):
        return dict(
            cost=400.0, outcome=outcome, success=success, feasible=True, final_distance=0.05, runtime_s=3.0
        )

    recs = {"eb-mbd": [rec(True, "success")] * 22 + [rec(False, "stuck outside")] * 28}
    rows = table2.summarise(recs)
    assert rows["eb-mbd"]["success_pct"] == pytest.approx(44.0)
    assert rows["eb-mbd"]["stuck_outside_pct"] == pytest.approx(56.0)
    assert "| 44 [31–58] (48) |" in table2.markdown(rows)
