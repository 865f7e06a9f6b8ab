"""Load a recording from any supported file by its format."""

from __future__ import annotations

import os
from pathlib import Path

from .csv_native import load_csv
from .npz import load_npz
from .recording import Recording

__all__ = ["load"]


def load(path: str | os.PathLike) -> Recording:
    """Load a recording by extension: ``.npz`` or ``.csv``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return load_npz(path)
    if suffix == ".csv":
        return load_csv(path)
    raise ValueError(f"{path}: unknown recording format '{suffix}'; expected .npz or .csv.")
