"""Process-level XLA flags (jaxskill._platform): what each kind of entry point puts in XLA_FLAGS."""

import os

import pytest

from jaxskill import _platform


@pytest.fixture
def flags(monkeypatch):
    monkeypatch.setattr(_platform, "fast_cpu_flag_supported", lambda: True)
    monkeypatch.setattr(_platform, "usable_cores", lambda: 3)

    def run(current, **kw):
        monkeypatch.setenv("XLA_FLAGS", current)
        _platform.use_fast_cpu_flags(**kw)
        return os.environ["XLA_FLAGS"].split()

    return run


def test_mjx_processes_turn_the_fusion_emitters_off_and_keep_the_users_flags(flags):
    assert flags("--xla_foo=1") == ["--xla_foo=1", _platform.FAST_CPU_FLAG]


def test_network_processes_keep_xlas_default(flags):
    assert flags("--xla_foo=1", mjx=False) == ["--xla_foo=1"]


def test_a_users_own_emitter_setting_wins(flags):
    assert flags("--xla_cpu_use_fusion_emitters=true") == ["--xla_cpu_use_fusion_emitters=true"]


def test_host_devices_one_per_core_unless_the_user_set_a_count(flags):
    assert "--xla_force_host_platform_device_count=3" in flags("", host_devices=-1, mjx=False)
    assert flags("--xla_force_host_platform_device_count=8", host_devices=-1, mjx=False) == [
        "--xla_force_host_platform_device_count=8"]


def test_an_unsupported_jaxlib_gets_no_flag(flags, monkeypatch):
    monkeypatch.setattr(_platform, "fast_cpu_flag_supported", lambda: False)
    assert flags("") == []
