"""Process-level XLA settings for the CPU paths the project runs (CLI, experiments, benchmarks, tests).

XLA:CPU's fusion emitters make deep kinematic chains (MJX) compile and run orders of magnitude slower
(measured in ../shared/DESIGN.md). The flag has to be in ``XLA_FLAGS`` before JAX initializes its
backend (the first computation), so entry points call :func:`use_fast_cpu_flags` first thing. The
library itself never changes global settings at import.
"""

from __future__ import annotations

import os

FAST_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"


def use_fast_cpu_flags() -> None:
    """Append the fast CPU flag to ``XLA_FLAGS`` (keeping the user's own flags) if it is not there."""
    current = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" not in current:
        os.environ["XLA_FLAGS"] = f"{current} {FAST_CPU_FLAG}".strip()
