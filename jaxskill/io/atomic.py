"""Atomic file writes: a file is either its old self or completely new, never half written. The temporary is
named like :mod:`~jaxskill.io.outputs`' (``.jaxskill-tmp-<name>.<pid>.<random>.tmp``), so one a SIGKILL left
behind is recognised and removed by the next write of the same file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .outputs import TMP_PREFIX, clean_stale

__all__ = ["atomic_write"]


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Write through ``write(tmp_path)`` to a temporary file beside ``path``, then rename over it. The file
    gets the permissions a plain ``open`` would give (``0o666`` less the umask), not mkstemp's ``0o600``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(path)
    fd, tmp = tempfile.mkstemp(prefix=f"{TMP_PREFIX}{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        write(tmp)
        if os.path.isfile(tmp):
            os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
