"""The native CSV recording format.

``<stem>.csv`` has a header row of ``name [unit]`` columns on the main clock (``time``, ``x y z``,
``fx fy fz``, optional ``q1..q5``, ``cmd_x cmd_y cmd_z``, ``activation``, and ``emg1..emgC`` when sEMG
shares the clock); sEMG on its own clock goes to ``<stem>.emg.csv`` (``time``, ``emg1..``); events,
ground truth and the protocol go to ``<stem>.json``. Units other than SI (those in
:data:`~jaxskill.io.UNITS`) are converted on loading. CSV exports of other software (another layout)
are read by :func:`jaxskill.io.from_csv` with a column map instead.
"""

from __future__ import annotations

import csv
import json
import os
import re
from pathlib import Path

import numpy as np

from .atomic import atomic_write
from .recording import UNITS, Recording, _to_recording, validate

__all__ = ["save_csv", "load_csv"]

# ``name [unit]`` (the unit part optional, so a missing unit can be named in the error)
_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[\s*([^\]]*)\s*\])?\s*$")


def _columns(rec: Recording, emg_on_main: bool):
    """``[(name, unit, (T,) values)]`` of the main file's columns."""
    cols: list[tuple[str, str, np.ndarray]] = [("time", "s", np.asarray(rec.time))]
    for i, ax in enumerate("xyz"):
        cols.append((ax, "m", np.asarray(rec.position)[:, i]))
    for i, ax in enumerate("xyz"):
        cols.append((f"f{ax}", "N", np.asarray(rec.force)[:, i]))
    if rec.joint_angles is not None:
        for j in range(rec.joint_angles.shape[1]):
            cols.append((f"q{j + 1}", "rad", np.asarray(rec.joint_angles)[:, j]))
    if rec.command is not None:
        unit = "N" if rec.protocol == "pulses" else "m"
        for i, ax in enumerate("xyz"):
            cols.append((f"cmd_{ax}", unit, np.asarray(rec.command)[:, i]))
    if rec.activation is not None:
        cols.append(("activation", "1", np.asarray(rec.activation)))
    if emg_on_main and rec.emg is not None:
        for c in range(rec.emg.shape[1]):
            cols.append((f"emg{c + 1}", "V", np.asarray(rec.emg)[:, c]))
    return cols


def _write_csv(path: Path, cols) -> None:
    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([f"{name} [{unit}]" for name, unit, _ in cols])
            w.writerows(np.column_stack([c for _, _, c in cols]).tolist())

    atomic_write(path, write)


def save_csv(rec: Recording, path: str | os.PathLike) -> Path:
    """Save as ``<stem>.csv`` (+ ``<stem>.emg.csv`` for sEMG on its own clock, + ``<stem>.json``)."""
    path = Path(path)
    validate(rec, source=str(path))
    emg_on_main = rec.emg is not None and rec.emg_time is None
    side = {"protocol": rec.protocol, "format": "jaxskill.recording/1"}
    for k in ("event_time", "event_axis", "event_sign", "truth_M", "truth_B", "truth_K"):
        v = getattr(rec, k)
        if v is not None:
            side[k] = np.asarray(v).tolist()
    # Sidecars first, main file last, so a complete main file implies complete sidecars.
    if rec.emg is not None and not emg_on_main:
        cols = [("time", "s", np.asarray(rec.emg_time))] + [
            (f"emg{c + 1}", "V", np.asarray(rec.emg)[:, c]) for c in range(rec.emg.shape[1])
        ]
        _write_csv(path.with_suffix(".emg.csv"), cols)
    atomic_write(path.with_suffix(".json"), lambda tmp: Path(tmp).write_text(json.dumps(side)))
    _write_csv(path, _columns(rec, emg_on_main))
    return path


def _read_csv(path: Path) -> dict[str, tuple[str, np.ndarray]]:
    """``{name: (unit, (T,) values)}`` of a ``name [unit]`` CSV file."""
    if not path.exists():
        raise FileNotFoundError(f"recording file not found: {path}")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path}: empty CSV file.")
    header, body = rows[0], rows[1:]
    names = []
    for col in header:
        m = _HEADER.match(col)
        if not m:
            raise ValueError(f"{path}: column header {col!r} is not of the form 'name [unit]'.")
        names.append((m.group(1), (m.group(2) or "").strip()))
    try:
        data = np.array([[float(v) for v in row] for row in body if row], dtype=float)
    except ValueError as err:
        raise ValueError(f"{path}: non-numeric value in the data rows ({err}).") from err
    if data.ndim != 2 or data.shape[1] != len(names):
        raise ValueError(f"{path}: every row must have {len(names)} values.")
    return {name: (unit, data[:, i]) for i, (name, unit) in enumerate(names)}


def _si(path, name: str, quantity: str, unit: str, values: np.ndarray) -> np.ndarray:
    """``values`` in ``unit`` converted to SI; ValueError naming the file and column otherwise."""
    table = UNITS[quantity]
    if unit == "":
        raise ValueError(f"{path}: column '{name}' has no unit; write it as '{name} [{next(iter(table))}]'.")
    if unit not in table:
        raise ValueError(f"{path}: column '{name}' has unit '{unit}'; known {quantity} units are {list(table)}.")
    return values * table[unit]


def load_csv(path: str | os.PathLike) -> Recording:
    """Load and validate a CSV recording written by :func:`save_csv` (or laid out the same way)."""
    path = Path(path)
    cols = _read_csv(path)
    known = {"time", "x", "y", "z", "fx", "fy", "fz", "cmd_x", "cmd_y", "cmd_z", "activation"}
    for name in cols:
        if name not in known and not re.fullmatch(r"(q|emg)\d+", name):
            raise ValueError(f"{path}: unknown column '{name}'; expected {sorted(known)}, qN or emgN.")
    for req in ("time", "x", "y", "z", "fx", "fy", "fz"):
        if req not in cols:
            raise ValueError(f"{path}: required column '{req}' is missing.")
    side_path = path.with_suffix(".json")
    side = json.loads(side_path.read_text()) if side_path.exists() else {}
    protocol = side.get("protocol", "")

    def get(name, quantity):
        unit, v = cols[name]
        return _si(path, name, quantity, unit, v)

    fields = {
        "time": get("time", "time"),
        "position": np.column_stack([get(a, "length") for a in "xyz"]),
        "force": np.column_stack([get(f"f{a}", "force") for a in "xyz"]),
    }
    qs = sorted((n for n in cols if re.fullmatch(r"q\d+", n)), key=lambda n: int(n[1:]))
    if qs:
        fields["joint_angles"] = np.column_stack([get(n, "angle") for n in qs])
    if "cmd_x" in cols:
        quantity = "force" if protocol == "pulses" else "length"
        fields["command"] = np.column_stack([get(f"cmd_{a}", quantity) for a in "xyz"])
    if "activation" in cols:
        fields["activation"] = get("activation", "ratio")
    emgs = sorted((n for n in cols if re.fullmatch(r"emg\d+", n)), key=lambda n: int(n[3:]))
    if emgs:
        fields["emg"] = np.column_stack([get(n, "voltage") for n in emgs])
    emg_path = path.with_suffix(".emg.csv")
    if emg_path.exists():
        ecols = _read_csv(emg_path)
        if "time" not in ecols:
            raise ValueError(f"{emg_path}: required column 'time' is missing.")
        names = sorted((n for n in ecols if re.fullmatch(r"emg\d+", n)), key=lambda n: int(n[3:]))
        if not names:
            raise ValueError(f"{emg_path}: no 'emgN' columns found.")
        fields["emg_time"] = _si(emg_path, "time", "time", *ecols["time"])
        fields["emg"] = np.column_stack([_si(emg_path, n, "voltage", *ecols[n]) for n in names])
    for k in ("event_time", "event_axis", "event_sign", "truth_M", "truth_B", "truth_K"):
        if k in side:
            fields[k] = np.asarray(side[k])
    return validate(_to_recording(fields, protocol), source=str(path))
