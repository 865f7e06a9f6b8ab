"""Import CSV exports of other software (EMG systems, F/T loggers, motion capture) through a column map."""

from __future__ import annotations

import csv

import numpy as np

from .clock import _assemble, _check_exists, _Stream
from .import_report import ImportReport, StreamInfo
from .recording import UNITS, Recording

__all__ = ["from_csv"]


def from_csv(path, columns: dict, *, units: dict[str, str] | None = None, fs: float | None = None,
             clock: str | None = None, delimiter: str | None = None, skiprows: int = 0,
             emg_clock: str = "own", gap_factor: float = 3.0, on_nan: str = "raise",
             missing: str = "raise", offsets: dict[str, float] | None = None,
             protocol: str = "") -> tuple[Recording, ImportReport]:
    """Read a CSV export (EMG systems, F/T loggers, motion capture) through a small column map.

    Args:
        path: the CSV file; one header row naming the columns (after ``skiprows`` preamble lines).
        columns: role -> column name(s): ``"time"`` (one column; omit it and give ``fs`` for files
            without one), ``"position"`` (3), ``"force"`` (3), ``"joint_angles"`` (any), ``"emg"`` (any),
            ``"command"`` (3, SI), and any other name -> list of columns for ``report.extra``.
        units: role -> unit of those columns, from :data:`jaxskill.io.UNITS` (defaults: s, m, N, rad, V),
            e.g. ``{"time": "ms", "position": "mm", "emg": "mV"}``.
        fs: sample rate of the main clock (Hz); without a time column it also dates rows (row i at i/fs).
        delimiter: default: sniffed from the header (``,``, ``;``, tab).
        offsets: role -> known clock offset (s) subtracted from that role's times (module docstring).
        protocol: stored as ``Recording.protocol``.

    Rows where a role's columns are all empty belong to another device (files that interleave a 2 kHz
    sEMG and a 100 Hz F/T logger in one table leave the slower columns blank); each role keeps only
    its non-empty rows, on the shared time column. A partly empty row counts as NaN.

    Example::

        # Delsys-style export:  "Time [ms]";"Fx";"Fy";"Fz";"X (mm)";"Y (mm)";"Z (mm)";"EMG 1 (mV)";"EMG 2 (mV)"
        rec, report = from_csv("trial.csv", columns={
            "time": "Time [ms]", "force": ["Fx", "Fy", "Fz"],
            "position": ["X (mm)", "Y (mm)", "Z (mm)"], "emg": ["EMG 1 (mV)", "EMG 2 (mV)"]},
            units={"time": "ms", "position": "mm", "emg": "mV"})

    Returns:
        ``(recording, report)``.
    """
    path = _check_exists(path)
    units = dict(units or {})
    quantities = {"time": "time", "position": "length", "force": "force", "joint_angles": "angle",
                  "emg": "voltage"}
    for role, u in units.items():
        q = quantities.get(role)
        if q is None:
            raise ValueError(f"units: unknown role {role!r}; expected some of {list(quantities)}.")
        if u not in UNITS[q]:
            raise ValueError(f"units[{role!r}] = {u!r}; known {q} units are {list(UNITS[q])}.")
    with open(path, newline="") as fh:
        lines = fh.read().splitlines()[skiprows:]
    if not lines:
        raise ValueError(f"{path}: empty CSV file.")
    if delimiter is None:
        try:
            delimiter = csv.Sniffer().sniff(lines[0], delimiters=",;\t").delimiter
        except csv.Error:
            delimiter = ","
    rows = list(csv.reader(lines, delimiter=delimiter))
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if any(x.strip() for x in r)]
    if not body:
        raise ValueError(f"{path}: no data rows after the header.")

    def col(name: str, role: str) -> np.ndarray:
        if name not in header:
            raise ValueError(f"{path}: column {name!r} (for {role}) not found; available columns: {header}.")
        i = header.index(name)
        out = np.empty(len(body))
        for j, r in enumerate(body):
            s = r[i].strip() if i < len(r) else ""
            try:
                out[j] = float(s) if s else np.nan
            except ValueError:
                raise ValueError(f"{path}: non-numeric value {s!r} in column {name!r}, data row {j + 1}.") from None
        return out

    if "time" in columns:
        t = col(columns["time"], "time") * UNITS["time"][units.get("time", "s")]
        if np.any(np.isnan(t)):
            raise ValueError(f"{path}: time column {columns['time']!r} has empty or NaN cells "
                             f"(first at data row {int(np.argmax(np.isnan(t))) + 1}).")
    elif fs is not None:
        t = np.arange(len(body)) / float(fs)
    else:
        raise ValueError(f"{path}: the column map has no 'time' column; give one or pass fs.")
    streams = {}
    for role, names in columns.items():
        if role == "time":
            continue
        names = [names] if isinstance(names, str) else list(names)
        if not names:
            raise ValueError(f"columns[{role!r}] is empty.")
        v = np.stack([col(n, role) for n in names], axis=1)
        if role in quantities:
            v = v * UNITS[quantities[role]][units.get(role, next(iter(UNITS[quantities[role]])))]
        keep = ~np.all(np.isnan(v), axis=1)
        if not keep.any():
            raise ValueError(f"{path}: the columns of {role!r} ({names}) are empty.")
        streams[role] = _Stream(StreamInfo(name=role, source=", ".join(names), stamps="file",
                                           channels=names), t[keep], v[keep])
    return _assemble(streams, source=str(path), clock=clock, fs=fs, emg_clock=emg_clock,
                     gap_factor=gap_factor, on_nan=on_nan, missing=missing, offsets=offsets, protocol=protocol)
