"""The CPU set-up ``import ebmbd`` does: XLA flags appended to XLA_FLAGS, honouring the user's."""

import os

import jax._src.xla_bridge as xla_bridge
import pytest

from ebmbd import _devices


@pytest.fixture
def fresh_backend(monkeypatch):
    """Pretend JAX's backend has not started yet, so configure_xla_flags acts."""
    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: False)
    monkeypatch.delenv("EBMBD_XLA_FLAGS", raising=False)


def test_flags_are_appended_after_the_users(fresh_backend, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    _devices.configure_xla_flags()
    flags = os.environ["XLA_FLAGS"].split()
    assert flags[0] == "--xla_dump_to=/tmp/x"
    assert "--xla_cpu_experimental_ynn_fusion_type=" in flags
    assert len(flags) == 1 + len(_devices.xla_cpu_flags())


def test_a_flag_the_user_set_is_left_alone(fresh_backend, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_experimental_ynn_fusion_type=dot")
    _devices.configure_xla_flags()
    flags = os.environ["XLA_FLAGS"].split()
    assert flags.count("--xla_cpu_experimental_ynn_fusion_type=dot") == 1
    assert not any(f == "--xla_cpu_experimental_ynn_fusion_type=" for f in flags)


def test_opt_out_and_bad_setting(fresh_backend, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv("EBMBD_XLA_FLAGS", "0")
    _devices.configure_xla_flags()
    assert os.environ["XLA_FLAGS"] == ""
    monkeypatch.setenv("EBMBD_XLA_FLAGS", "yes")
    with pytest.raises(ValueError, match="EBMBD_XLA_FLAGS must be 0 or 1"):
        _devices.configure_xla_flags()


def test_nothing_changes_once_the_backend_runs(monkeypatch):
    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: True)
    monkeypatch.setenv("XLA_FLAGS", "")
    _devices.configure_xla_flags()
    assert os.environ["XLA_FLAGS"] == ""


def test_avx512_flag_follows_the_cpu(monkeypatch):
    monkeypatch.setattr(_devices, "_has_avx512", lambda: True)
    assert _devices.xla_cpu_flags()["xla_cpu_prefer_vector_width"] == "512"
    monkeypatch.setattr(_devices, "_has_avx512", lambda: False)
    assert "xla_cpu_prefer_vector_width" not in _devices.xla_cpu_flags()
