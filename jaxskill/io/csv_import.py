"""Import CSV exports of other software (EMG systems, F/T loggers, motion capture) through a column map."""

from __future__ import annotations

import csv
from collections.abc import Mapping

import numpy as np

from .clock import _assemble, _check_exists, _Stream
from .import_report import ImportReport, StreamInfo
from .options import UNIT_ROLES, ImportOptions, _resolve
from .recording import UNITS, Recording

__all__ = ["from_csv"]


def from_csv(path, columns: Mapping | None = None, options: ImportOptions | None = None,
             **overrides) -> tuple[Recording, ImportReport]:
    """Read a CSV export (EMG systems, F/T loggers, motion capture) through a small column map.

    Args:
        path: the CSV file; one header row naming the columns (after ``options.skiprows`` preamble lines;
            ``options.delimiter`` default: sniffed from the header, ``,``, ``;`` or tab).
        columns: role -> column name(s) (default: ``options.sources``): ``"time"`` (one column; omit it
            and give ``fs`` for files without one: row i at i / fs), ``"position"`` (3), ``"force"`` (3),
            ``"joint_angles"`` (any), ``"emg"`` (any), ``"command"`` (3, SI), and any other name -> list of
            columns for ``report.extra``.
        options: :class:`~jaxskill.io.ImportOptions`; ``**overrides`` replace its fields, e.g.
            ``units={"time": "ms", "position": "mm", "emg": "mV"}`` (role -> unit of those columns, from
            :data:`jaxskill.io.UNITS`; defaults s, m, N, rad, V) or ``clock="force"``.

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
    opts = _resolve(options, overrides)
    columns = columns if columns is not None else opts.sources
    if columns is None:
        raise ValueError(f"{path}: from_csv needs a column map (columns=, or ImportOptions.sources).")
    units = opts.units or {}
    header, body = _read_table(path, opts)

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
    elif opts.fs is not None:
        t = np.arange(len(body)) / opts.fs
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
        if role in UNIT_ROLES:
            table = UNITS[UNIT_ROLES[role]]
            v = v * table[units.get(role, next(iter(table)))]
        keep = ~np.all(np.isnan(v), axis=1)
        if not keep.any():
            raise ValueError(f"{path}: the columns of {role!r} ({names}) are empty.")
        streams[role] = _Stream(StreamInfo(name=role, source=", ".join(names), stamps="file",
                                           channels=names), t[keep], v[keep])
    return _assemble(streams, opts, source=str(path))


def _read_table(path, opts: ImportOptions) -> tuple[list[str], list[list[str]]]:
    """``(header, data rows)`` of a CSV file, blank rows left out."""
    with open(path, newline="") as fh:
        lines = fh.read().splitlines()[opts.skiprows:]
    if not lines:
        raise ValueError(f"{path}: empty CSV file.")
    delimiter = opts.delimiter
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
    return header, body
