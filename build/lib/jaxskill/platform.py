"""Process-level XLA settings for the CPU paths the project runs (CLI, experiments, benchmarks, tests).

XLA:CPU's fusion emitters make deep kinematic chains (MJX) compile and run orders of magnitude slower
(a 6-deep chain: ~1.8k against ~194k steps/s, 256 s against 8.6 s to compile at batch 1024 with mujoco-mjx
3.17 and jax 0.10.2), while the same emitters make the TCN-PINN train step faster (94 against 111 ms), so a process
that only trains networks keeps them (``mjx=False``). The flag
has to be in ``XLA_FLAGS`` before JAX initializes its backend (the first computation), so entry points
call :func:`use_fast_cpu_flags` first thing. The library itself never changes global settings at import.

For a process that trains networks the same call also keeps freed memory in the C heap
(:func:`keep_freed_memory`): XLA:CPU allocates each executable's temporaries as one block per run (54 MB for
the TCN-PINN train step), which glibc serves by ``mmap`` and unmaps on free, so every step page-faulted its
temporaries in afresh (~6,600-13,000 faults per step). The step ran 1.25x faster with it, but compiling and
simulating ran ~10 % slower, so MJX processes keep glibc's defaults.
"""

from __future__ import annotations

import ctypes
import os
import platform
import sys
from importlib import metadata

FAST_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"
# XLA aborts the process on a flag it does not know; jaxlib 0.11 no longer has this one (seen on the
# GPU machine), so it is only set for the versions where it exists and was measured.
_FLAG_VERSIONS = ("0.6.", "0.7.", "0.8.", "0.9.", "0.10.")


def fast_cpu_flag_supported() -> bool:
    """Whether the installed jaxlib knows ``--xla_cpu_use_fusion_emitters``."""
    try:
        version = metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        return False
    return version.startswith(_FLAG_VERSIONS)


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_MAX, _M_ARENA_MAX = -1, -2, -4, -8
KEEP_FREED_BYTES = 512 << 20


def glibc_linux() -> bool:
    """Whether this process runs on Linux with glibc (where :func:`keep_freed_memory` applies)."""
    return sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"


def keep_freed_memory(trim_threshold: int = KEEP_FREED_BYTES) -> bool:
    """Serve large allocations from glibc's heap instead of fresh ``mmap`` regions, and return freed memory to
    the OS only once more than ``trim_threshold`` bytes (default 512 MiB) lie free at the heap's top; all
    threads share the main arena. Call it before the process starts threads (before JAX starts).

    Without this, a block above glibc's mmap threshold (at most 32 MiB) is mapped on every allocation and
    unmapped on free, so a jitted function whose temporaries exceed it pays the page faults of its whole
    temporary buffer on every call. The cost: a process keeps up to ``trim_threshold`` of freed memory.
    Returns whether the setting took (only on Linux with glibc; elsewhere it does nothing)."""
    if not glibc_linux():
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the process's own C library
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    # One arena: a thread's own arena maps any block over 64 MiB whatever M_MMAP_MAX says. A trim keeps half
    # the threshold (glibc otherwise trims down to 128 KiB, hot blocks included).
    trim = int(trim_threshold)
    settings = ((_M_ARENA_MAX, 1), (_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, trim), (_M_TOP_PAD, trim // 2))
    return all(mallopt(param, value) == 1 for param, value in settings)


def use_fast_cpu_flags(host_devices: int | None = None, *, mjx: bool = True, keep_memory: bool | None = None) -> None:
    """Append the fast CPU flag to ``XLA_FLAGS`` (keeping the user's own flags) if it is not there
    and the installed jaxlib supports it.

    ``mjx``: whether the process runs MJX or other deep sequential simulations (the flag turns the fusion
    emitters off for them). ``False`` for processes that train the networks of :mod:`jaxskill.pinn`, where
    XLA's default (emitters on) is the faster one: the flag is then left out.

    ``host_devices``: also declare this many XLA:CPU devices (``--xla_force_host_platform_device_count``)
    unless the user set a count, so batched MJX rollouts can be sharded over the cores
    (:func:`jaxskill.sim.engine.sharded_vmap`); ``-1`` = one per usable core. Only the CPU platform is
    affected.

    ``keep_memory``: also call :func:`keep_freed_memory`; default ``not mjx`` (the TCN-PINN train step ran
    1.25x faster with it; two compile-bound MJX and HSMM tests ran ~10 % slower).
    """
    if keep_memory is None:
        keep_memory = not mjx
    if keep_memory:
        keep_freed_memory()
    current = os.environ.get("XLA_FLAGS", "")
    if mjx and "xla_cpu_use_fusion_emitters" not in current and fast_cpu_flag_supported():
        current = f"{current} {FAST_CPU_FLAG}".strip()
    if host_devices is not None and "xla_force_host_platform_device_count" not in current:
        n = usable_cores() if host_devices == -1 else int(host_devices)
        if n > 1:
            current = f"{current} --xla_force_host_platform_device_count={n}".strip()
    os.environ["XLA_FLAGS"] = current
