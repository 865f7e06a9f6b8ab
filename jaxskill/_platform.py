"""Process-level XLA settings for the CPU paths the project runs (CLI, experiments, benchmarks, tests).

XLA:CPU's fusion emitters make deep kinematic chains (MJX) compile and run orders of magnitude slower
(measured in ../shared/DESIGN.md), while the same emitters make the TCN-PINN train step faster (94 against
111 ms, benchmarks/NOTES.md), so a process that only trains networks keeps them (``mjx=False``). The flag
has to be in ``XLA_FLAGS`` before JAX initializes its backend (the first computation), so entry points
call :func:`use_fast_cpu_flags` first thing. The library itself never changes global settings at import.
"""

from __future__ import annotations

import os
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


def use_fast_cpu_flags(host_devices: int | None = None, *, mjx: bool = True) -> None:
    """Append the fast CPU flag to ``XLA_FLAGS`` (keeping the user's own flags) if it is not there
    and the installed jaxlib supports it.

    ``mjx``: whether the process runs MJX or other deep sequential simulations (the flag turns the fusion
    emitters off for them). ``False`` for processes that train the networks of :mod:`jaxskill.pinn`, where
    XLA's default (emitters on) is the faster one: the flag is then left out.

    ``host_devices``: also declare this many XLA:CPU devices (``--xla_force_host_platform_device_count``)
    unless the user set a count, so batched MJX rollouts can be sharded over the cores
    (:func:`jaxskill.sim.engine.sharded_vmap`); ``-1`` = one per usable core. Only the CPU platform is
    affected.
    """
    current = os.environ.get("XLA_FLAGS", "")
    if mjx and "xla_cpu_use_fusion_emitters" not in current and fast_cpu_flag_supported():
        current = f"{current} {FAST_CPU_FLAG}".strip()
    if host_devices is not None and "xla_force_host_platform_device_count" not in current:
        n = usable_cores() if host_devices == -1 else int(host_devices)
        if n > 1:
            current = f"{current} --xla_force_host_platform_device_count={n}".strip()
    os.environ["XLA_FLAGS"] = current
