"""The native CSV recording format.

``<stem>.csv`` has a header row of ``name [unit]`` columns on the main clock (``time``, ``x y z``,
``fx fy fz``, optional ``q1..q5``, ``cmd_x cmd_y cmd_z``, ``activation``, and ``emg1..emgC`` when sEMG
shares the clock); sEMG on its own clock goes to ``<stem>.emg.csv`` (``time``, ``emg1..``); events,
ground truth and the protocol go to ``<stem>.json``, which also holds the sha256 of the CSV files (``"sha256":
{file name: hex}``): the set is written into a temporary folder and renamed into place file by file, the JSON
last, so a set half replaced by an interrupted write fails its hash check on loading instead of mixing two
recordings. Units other than SI (those in
:data:`~jaxskill.io.UNITS`) are converted on loading. CSV exports of other software (another layout)
are read by :func:`jaxskill.io.from_csv` with a column map instead.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
from pathlib import Path

import numpy as np

from .outputs import staged_files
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


def _write_csv(path: Path, cols) -> str:
    """Write ``cols`` to ``path``; return the file's sha256."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([f"{name} [{unit}]" for name, unit, _ in cols])
        w.writerows(np.column_stack([c for _, _, c in cols]).tolist())
    return _sha256(path)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def csv_set(path: str | os.PathLike) -> list[Path]:
    """The files of the CSV recording ``path``: ``<stem>.csv``, ``<stem>.emg.csv``, ``<stem>.json``."""
    path = Path(path)
    return [path, path.with_suffix(".emg.csv"), path.with_suffix(".json")]


def save_csv(rec: Recording, path: str | os.PathLike) -> Path:
    """Save as ``<stem>.csv`` (+ ``<stem>.emg.csv`` for sEMG on its own clock, + ``<stem>.json``), replacing an
    existing set as one unit (see the module docstring); an old ``<stem>.emg.csv`` the new set lacks is removed.
    (The CLI refuses to replace what is not an earlier recording: :func:`jaxskill.io.outputs.check_output`.)"""
    path = Path(path)
    validate(rec, source=str(path))
    emg_on_main = rec.emg is not None and rec.emg_time is None
    side: dict[str, object] = {"protocol": rec.protocol, "format": "jaxskill.recording/1"}
    if rec.t0:  # the absolute start (float64 JSON), so a set saved back keeps its clock
        side["t0"] = float(rec.t0)
    for k in ("event_time", "event_axis", "event_sign", "truth_M", "truth_B", "truth_K"):
        v = getattr(rec, k)
        if v is not None:
            side[k] = np.asarray(v).tolist()
    main, emg_path, side_path = csv_set(path)
    own_emg = rec.emg is not None and not emg_on_main
    # The JSON goes last and holds the others' hashes: only a complete, consistent set passes load_csv.
    targets = ([emg_path] if own_emg else []) + [main, side_path]
    # an old set's .emg.csv goes only if that set was ours and listed it (a user's file of that name stays;
    # the new set's hashes leave it unread either way)
    old_set = _side(side_path).get("sha256") if side_path.exists() else None
    stale = [emg_path] if not own_emg and isinstance(old_set, dict) and emg_path.name in old_set else []
    with staged_files(targets, remove=stale) as tmps:
        hashes = {}
        if own_emg:
            assert rec.emg is not None
            cols = [("time", "s", np.asarray(rec.emg_time))] + [
                (f"emg{c + 1}", "V", np.asarray(rec.emg)[:, c]) for c in range(rec.emg.shape[1])
            ]
            hashes[emg_path.name] = _write_csv(tmps[0], cols)
        hashes[main.name] = _write_csv(tmps[-2], _columns(rec, emg_on_main))
        side["sha256"] = hashes
        tmps[-1].write_text(json.dumps(side))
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


def _side(side_path: Path) -> dict:
    if not side_path.exists():
        return {}
    try:
        side = json.loads(side_path.read_text())
    except ValueError as err:
        raise ValueError(f"{side_path}: not a JSON side file ({err}).") from None
    if not isinstance(side, dict):
        raise ValueError(f"{side_path}: expected a JSON object (protocol, events, sha256), got "
                         f"{type(side).__name__}.")
    return side


def _verify(path: Path, emg_path: Path, side_path: Path, hashes) -> None:
    """Each file the side file lists has the sha256 it records; ValueError naming the first that does not."""
    if not (isinstance(hashes, dict) and path.name in hashes):
        raise ValueError(f"{side_path}: 'sha256' must map {path.name} (and {emg_path.name}) to hashes.")
    for f in (path, emg_path):
        if f.name not in hashes:
            continue
        if not f.exists():
            raise ValueError(f"{f}: missing; {side_path.name} lists it as part of this recording.")
        if _sha256(f) != hashes[f.name]:
            raise ValueError(f"{f}: sha256 differs from the one {side_path.name} records -- the recording set is "
                             f"corrupt or was half replaced by an interrupted write.")


def load_csv(path: str | os.PathLike) -> Recording:
    """Load and validate a CSV recording written by :func:`save_csv` (or laid out the same way)."""
    path = Path(path)
    side_path = path.with_suffix(".json")
    side = _side(side_path)
    emg_path = path.with_suffix(".emg.csv")
    hashes = side.get("sha256")
    if hashes is not None and path.exists():  # written by save_csv: the set must be the one the JSON describes
        _verify(path, emg_path, side_path, hashes)
    cols = _read_csv(path)
    known = {"time", "x", "y", "z", "fx", "fy", "fz", "cmd_x", "cmd_y", "cmd_z", "activation"}
    for name in cols:
        if name not in known and not re.fullmatch(r"(q|emg)\d+", name):
            raise ValueError(f"{path}: unknown column '{name}'; expected {sorted(known)}, qN or emgN.")
    for req in ("time", "x", "y", "z", "fx", "fy", "fz"):
        if req not in cols:
            raise ValueError(f"{path}: required column '{req}' is missing.")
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
    if emg_path.exists() and (hashes is None or emg_path.name in hashes):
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
    t0 = side.get("t0", 0.0)
    if isinstance(t0, bool) or not isinstance(t0, (int, float)) or not np.isfinite(t0):
        raise ValueError(f"{side_path}: t0 must be a finite number of seconds, got {t0!r}.")
    return validate(_to_recording(fields, protocol, t0=float(t0)), source=str(path))
