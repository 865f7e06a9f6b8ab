"""Read a trajectory (some channels over time, on a uniform clock) from a file, e.g. to fit a DMP to it."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .import_report import ImportReport
from .loader import _is_bag, load_with_report
from .npz import _check_zip_header, load_npz
from .options import ImportOptions, _resolve

__all__ = ["Trajectory", "load_trajectory"]


class Trajectory(NamedTuple):
    """A trajectory read by :func:`load_trajectory`.

    Attributes:
        y: ``(T, D)`` samples (the units of the source: SI for recordings).
        dt: the sample period, s.
        channels: the channels read (column / array / field names).
        labels: ``D`` names, one per column of ``y`` (``"position x"``, ``"q 2"``, ...).
        report: the import report of an imported source (bag, C3D, CSV export), else None.
    """

    y: np.ndarray
    dt: float
    channels: list[str]
    labels: list[str]
    report: ImportReport | None


def load_trajectory(path: str | os.PathLike, channels: list[str] | None = None,
                    options: ImportOptions | None = None, *, dt: float | None = None) -> Trajectory:
    """Read the ``channels`` of a trajectory file.

    Sources:

    * an imported recording (a ROS bag, a ``.c3d``, or any file with ``options.sources``: a CSV export),
      through :func:`jaxskill.io.load_with_report`: channels are Recording fields (``position``,
      ``force``, ``joint_angles``, ``command``; default ``position``) on the main clock, whose rate
      ``options.fs`` sets (giving ``dt`` raises);
    * a ``.npz``: a jaxskill recording (channels: ``position``, ``force``, ``joint_angles``,
      ``activation``; default ``position``) or named arrays (a ``time`` or ``t`` array, or ``dt``);
    * a ``.csv`` with a header row ``name [unit]`` (a ``time`` column in s or ms, or ``dt``; default
      channels ``x, y, z`` when present). Units other than the time's are not converted.

    Without ``channels`` (None): the default above, else every column / array (sorted by name).

    Raises:
        FileNotFoundError, or ValueError naming the file: a missing channel, channels of different
        lengths, non-finite values, fewer than 3 samples, or a time axis that is not strictly
        increasing and uniform.
    """
    options = _resolve(options, {})
    path = Path(path)
    if options.sources is not None or path.suffix.lower() == ".c3d" or (path.exists() and _is_bag(path)):
        rec, rep = load_with_report(path, options)
        fields = {"position": rec.position, "force": rec.force, "joint_angles": rec.joint_angles,
                  "command": rec.command}
        y, labels = _fields(path, fields, channels, "the imported recording")
        if dt is not None:
            raise ValueError(f"dt: {path} is imported onto its own clock ({rec.fs:g} Hz); set ImportOptions.fs "
                             f"to change it.")
        return Trajectory(y, 1.0 / rec.fs, list(channels or ["position"]), labels, rep)
    y, step, names = _read_arrays(path, channels, dt)
    d = y.shape[1]
    if len(names) == d:
        labels = list(names)
    elif d % len(names) == 0:
        per = d // len(names)
        labels = [f"{n} {s}" for n in names for s in ("xyz" if per == 3 else range(1, per + 1))]
    else:
        labels = [f"channel {i}" for i in range(d)]
    return Trajectory(y, step, list(names), labels, None)


def _fields(path, fields: dict, channels, what: str) -> tuple[np.ndarray, list[str]]:
    """``(y (T, D), labels)`` of a Recording's ``fields`` by name (default ``position``)."""
    have = sorted(k for k, v in fields.items() if v is not None)
    channels = channels or ["position"]
    missing = [c for c in channels if c not in have]
    if missing:
        raise ValueError(f"{path}: missing channel(s) {missing}; {what} has {have}.")
    parts, labels = [], []
    for c in channels:
        v = np.asarray(fields[c], float)
        parts.append(v)
        sub = "xyz" if v.shape[1] == 3 and c != "joint_angles" else [str(i + 1) for i in range(v.shape[1])]
        labels += [f"{c} {s}" for s in sub]
    y = np.concatenate(parts, axis=1)
    if not np.all(np.isfinite(y)):
        raise ValueError(f"{path}: channels {channels} contain non-finite values.")
    return y, labels


def _read_arrays(path: Path, channels, dt) -> tuple[np.ndarray, float, list[str]]:
    """``(y (T, D), dt, channels)`` from a ``.csv`` (header ``name [unit]``) or ``.npz`` (a jaxskill
    recording, or arrays by name)."""
    if not path.exists():
        raise FileNotFoundError(f"trajectory file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        cols, t, channels = _npz_columns(path, channels)
    elif suffix == ".csv":
        cols, t = _csv_columns(path)
        if channels is None and all(c in cols for c in "xyz"):
            channels = ["x", "y", "z"]
    else:
        raise ValueError(f"{path}: unknown trajectory format '{suffix}'; expected .csv or .npz.")
    channels = channels or sorted(cols)
    missing = [c for c in channels if c not in cols]
    if missing:
        raise ValueError(f"{path}: missing channel(s) {missing}; available: {sorted(cols)}.")
    parts = [np.asarray(cols[c], float).reshape(len(cols[c]), -1) for c in channels]
    if len({p.shape[0] for p in parts}) != 1:
        raise ValueError(f"{path}: channels {channels} have different lengths {[p.shape[0] for p in parts]}.")
    y = np.concatenate(parts, axis=1)
    if y.shape[0] < 3:
        raise ValueError(f"{path}: needs at least 3 samples, got {y.shape[0]}.")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"{path}: channels {channels} contain non-finite values.")
    if dt is None:
        if t is None:
            raise ValueError(f"{path}: no time column or array; pass the sample period (dt, or --dt on the command "
                             "line).")
        step = np.diff(np.asarray(t, float))
        # uniform to 1 % of a step, as recordings are checked (float32 stamps round steps by ~0.2 %)
        if np.any(step <= 0) or np.max(np.abs(step / np.mean(step) - 1.0)) > 0.01:
            raise ValueError(f"{path}: time must be strictly increasing and uniformly sampled.")
        dt = float(np.mean(step))
    return y, float(dt), channels


def _npz_columns(path: Path, channels):
    """``(arrays by name, time or None, channels)`` of a ``.npz``: a jaxskill recording's fields
    (default channel ``position``) or its arrays."""
    with open(path, "rb") as fh:  # our own handle: numpy leaves it open when a truncated zip fails to parse
        _check_zip_header(path, fh)
        try:
            npz = np.load(fh, allow_pickle=False)
        except Exception as err:  # zip errors, truncated or pickled files
            raise ValueError(f"{path}: not a readable .npz file ({err}).") from err
        with npz as data:
            recording = "__meta__" in data.files
            cols = {} if recording else {k: np.asarray(data[k], float) for k in data.files}
    if recording:  # a jaxskill recording: its fields
        rec = load_npz(path)
        fields = {"position": rec.position, "force": rec.force, "joint_angles": rec.joint_angles,
                  "activation": rec.activation}
        cols = {k: np.asarray(v) for k, v in fields.items() if v is not None}
        return cols, np.asarray(rec.time), channels or ["position"]
    return cols, cols.pop("time", cols.pop("t", None)), channels


def _csv_columns(path: Path):
    """``(columns by name, time in s or None)`` of a CSV file with a ``name [unit]`` header row."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 3:
        raise ValueError(f"{path}: needs a header row and at least 2 data rows.")
    names = [h.split("[")[0].strip() for h in rows[0]]
    units = [h.split("[")[1].rstrip("] ") if "[" in h else "" for h in rows[0]]
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:] if r], float)
    except ValueError as err:
        raise ValueError(f"{path}: non-numeric value ({err}).") from err
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {data.shape[1]} values per row but {len(names)} header names.")
    cols = dict(zip(names, data.T))
    t = None
    if "time" in cols:
        t = cols.pop("time") * (1e-3 if units[names.index("time")] == "ms" else 1.0)
    return cols, t
