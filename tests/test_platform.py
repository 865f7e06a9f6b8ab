"""Process-level settings (jaxskill.platform): what each kind of entry point puts in XLA_FLAGS, and the kept
freed memory of the network processes."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from jaxskill import platform as jplatform


@pytest.fixture
def flags(monkeypatch):
    monkeypatch.setattr(jplatform, "fast_cpu_flag_supported", lambda: True)
    monkeypatch.setattr(jplatform, "usable_cores", lambda: 3)
    monkeypatch.setattr(jplatform, "keep_freed_memory", lambda: True)  # not this test process's allocator

    def run(current, **kw):
        monkeypatch.setenv("XLA_FLAGS", current)
        jplatform.use_fast_cpu_flags(**kw)
        return os.environ["XLA_FLAGS"].split()

    return run


def test_mjx_processes_turn_the_fusion_emitters_off_and_keep_the_users_flags(flags):
    assert flags("--xla_foo=1") == ["--xla_foo=1", jplatform.FAST_CPU_FLAG]


def test_network_processes_keep_xlas_default(flags):
    assert flags("--xla_foo=1", mjx=False) == ["--xla_foo=1"]


def test_a_users_own_emitter_setting_wins(flags):
    assert flags("--xla_cpu_use_fusion_emitters=true") == ["--xla_cpu_use_fusion_emitters=true"]


def test_host_devices_one_per_core_unless_the_user_set_a_count(flags):
    assert "--xla_force_host_platform_device_count=3" in flags("", host_devices=-1, mjx=False)
    assert flags("--xla_force_host_platform_device_count=8", host_devices=-1, mjx=False) == [
        "--xla_force_host_platform_device_count=8"]


def test_an_unsupported_jaxlib_gets_no_flag(flags, monkeypatch):
    monkeypatch.setattr(jplatform, "fast_cpu_flag_supported", lambda: False)
    assert flags("") == []


_FAULTS_PER_CALL = """
import resource, sys
from jaxskill import platform as jplatform
if sys.argv[1] == "keep":
    assert jplatform.keep_freed_memory()
import jax, jax.numpy as jnp
# a 64 MiB temporary between two passes: above glibc's largest mmap threshold (32 MiB)
f = jax.jit(lambda x: jnp.sum(jax.lax.optimization_barrier(jnp.sin(x)) * 2))
x = jnp.ones(16 << 20)
for _ in range(10):
    f(x).block_until_ready()
counts = []
for _ in range(5):
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    f(x).block_until_ready()
    counts.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
print(min(counts))
"""


def _huge_pages_always() -> bool:
    path = Path("/sys/kernel/mm/transparent_hugepage/enabled")
    return path.exists() and "[always]" in path.read_text()


@pytest.mark.skipif(not jplatform.glibc_linux(), reason="glibc only")
@pytest.mark.skipif(_huge_pages_always(), reason="with huge pages always on, a fresh block faults 2 MiB at a time")
def test_kept_memory_stops_a_jitted_functions_temporaries_page_faulting_on_every_call():
    """Without :func:`keep_freed_memory` every call maps its 64 MiB temporary afresh (one fault per 4 KiB page);
    with it the block is reused. (The minimum over calls: this VM's kernel pages idle memory out now and then.)"""

    def faults(mode):
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "JAX_PLATFORMS": "cpu"}
        out = subprocess.run([sys.executable, "-c", _FAULTS_PER_CALL, mode], capture_output=True, text=True,
                             env=env, timeout=300, check=True)
        return float(out.stdout.split()[-1])

    system, kept = faults("system"), faults("keep")
    assert system > 8000, system  # 16384 pages of 4 KiB
    assert kept < 0.05 * system, (kept, system)


def test_network_processes_keep_freed_memory_and_mjx_processes_do_not(monkeypatch):
    calls = []
    monkeypatch.setattr(jplatform, "keep_freed_memory", lambda: calls.append(1) or True)
    monkeypatch.setenv("XLA_FLAGS", "")
    jplatform.use_fast_cpu_flags(mjx=False)
    assert calls == [1]
    jplatform.use_fast_cpu_flags()
    jplatform.use_fast_cpu_flags(mjx=False, keep_memory=False)
    assert calls == [1]
    jplatform.use_fast_cpu_flags(keep_memory=True)
    assert calls == [1, 1]
