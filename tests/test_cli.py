"""CLI hygiene: --help everywhere, exit status 0 / non-zero with a one-line reason, --out rules."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import pytest

from ebmbd import cli
from ebmbd.envs import ENVIRONMENTS
from ebmbd.experiments import REPRODUCERS, common


def _commands(parser: argparse.ArgumentParser, prefix=()):
    """Every command path of the CLI, e.g. (), ("solve",), ("reproduce", "table1")."""
    yield prefix
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, (*prefix, name))


ALL_COMMANDS = list(_commands(cli.build_parser()))


def test_every_command_is_listed():
    names = {" ".join(c) for c in ALL_COMMANDS}
    assert {"", "demo", "solve", "reproduce", "list", "reproduce table1"} <= names
    assert {f"reproduce {r}" for r in REPRODUCERS} <= names


@pytest.mark.parametrize("command", ALL_COMMANDS, ids=lambda c: " ".join(c) or "ebmbd")
def test_help_for_every_command(command, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([*command, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: ebmbd" + "".join(f" {c}" for c in command))
    assert "-h, --help" in out


@pytest.mark.parametrize("name", sorted(REPRODUCERS))
def test_every_reproduce_command_has_out_resume_and_force(name, capsys):
    with pytest.raises(SystemExit):
        cli.main(["reproduce", name, "--help"])
    out = capsys.readouterr().out
    assert "--resume" in out and "--force" in out and "--out OUT" in out
    with pytest.raises(SystemExit) as e:  # --out is required: no run can write to an implicit place
        cli.main(["reproduce", name])
    assert e.value.code == 2
    assert "the following arguments are required: --out" in capsys.readouterr().err


def test_console_entry_point_runs_and_exits_zero():
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    r = subprocess.run(
        [sys.executable, "-m", "ebmbd.cli", "list"], capture_output=True, text=True, env=env, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert "methods:" in r.stdout and "eb-mbd" in r.stdout and "obstacles2d" in r.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "ebmbd.cli", "solve", "atlantis"], capture_output=True, text=True, env=env
    )
    assert bad.returncode == 2
    want = "ebmbd: error: unknown environment 'atlantis'; choose one of: " + ", ".join(sorted(ENVIRONMENTS))
    assert bad.stderr.strip() == want


def test_list_exits_zero(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert "reproduce:" in out and "table1" in out


@pytest.fixture
def small_2d_task(monkeypatch):
    """The real 2D task and methods, shortened (horizon 10, few samples) to keep compilation cheap."""
    import ebmbd
    from ebmbd.envs import obstacles2d

    full = obstacles2d.problem
    monkeypatch.setattr(obstacles2d, "problem", lambda **kw: full(**{"horizon": 10, **kw}))
    monkeypatch.setattr(
        obstacles2d,
        "methods",
        lambda: {
            "mbd": ebmbd.MBD(num_samples=16, num_steps=5),
            "eb-mbd": ebmbd.EBMBD(num_samples=16, num_steps=5),
        },
    )


def test_solve_exits_zero_and_reports_the_result(capsys, tmp_path, small_2d_task):
    png = tmp_path / "sub" / "t.png"
    png.parent.mkdir()
    rc = cli.main(
        ["solve", "obstacles2d", "--samples", "8", "--steps", "3", "--seed", "1", "--plot", str(png)]
    )
    out = capsys.readouterr().out
    assert rc == 0
    assert "feasible" in out and "margin" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_unexpected_failure_is_one_line_and_non_zero(capsys, monkeypatch):
    """Any failure that is not bad input still ends with exit 1 and a one-line reason."""
    monkeypatch.setitem(REPRODUCERS, "broken", "ebmbd.experiments.does_not_exist")
    rc = cli.main(["reproduce", "broken", "--out", "anywhere"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert len(err) == 1
    assert err[0].startswith("ebmbd: failed: RuntimeError: reproduce broken is unavailable here")
    # and the rest of the CLI still works
    assert cli.main(["list"]) == 0


def test_unrecognised_option_is_rejected(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["list", "--verbose"])
    assert e.value.code == 2
    assert (
        capsys.readouterr().err.strip().splitlines()[-1] == "ebmbd: error: unrecognized arguments: --verbose"
    )


def test_out_directory_is_created_when_missing(tmp_path):
    out = common.prepare_out_dir(tmp_path / "a" / "b" / "c")
    assert out.is_dir() and (out / "records").is_dir()


def test_out_directory_resume_keeps_and_force_clears_records(tmp_path):
    out = common.prepare_out_dir(tmp_path / "o")
    rec = common.record_path(out, "mbd", 3)
    common.write_json_atomic(rec, {"seed": 3})
    assert common.prepare_out_dir(out, resume=True) == out and rec.exists()
    common.prepare_out_dir(out, force=True)
    assert not rec.exists()


@pytest.mark.slow
def test_demo_force_overwrites(capsys, tmp_path, small_2d_task):
    old = tmp_path / "demo.png"
    old.write_bytes(b"old")
    rc = cli.main(["demo", "--out", str(tmp_path), "--seeds", "1", "--force"])
    assert rc == 0, capsys.readouterr().err
    assert old.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "wrote" in capsys.readouterr().out
