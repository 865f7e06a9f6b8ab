"""Load a recording from any supported source, picking the reader by its format.

=====================================  ==========================================================
source                                 reader
=====================================  ==========================================================
``.npz``                               :func:`~jaxskill.io.load_npz` (a jaxskill recording)
``.csv`` without ``options.sources``   :func:`~jaxskill.io.load_csv` (a jaxskill recording)
``.csv`` with ``options.sources``      :func:`~jaxskill.io.from_csv` (a CSV export, column map)
``.bag``, a rosbag2 directory, or      :func:`~jaxskill.io.from_rosbag` (topics: ``options.sources``,
its ``.db3`` / ``.mcap`` file          else :func:`~jaxskill.io.default_topics`)
``.c3d``                               :func:`~jaxskill.io.from_c3d` (force: analog ``Fx Fy Fz`` unless
                                       ``options.sources["force"]`` names others)
=====================================  ==========================================================
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np

from .c3d import from_c3d
from .csv_import import from_csv
from .csv_native import load_csv
from .events import read_events, with_events
from .import_report import ImportReport
from .npz import load_npz
from .options import ImportOptions, _resolve
from .recording import Recording
from .ros import from_rosbag

__all__ = ["load", "load_with_report", "source_format"]

SourceFormat = Literal["npz", "csv", "csv_export", "bag", "c3d"]

_BAG_SUFFIXES = (".bag", ".mcap", ".db3")
_KNOWN_SUFFIXES = _BAG_SUFFIXES + (".npz", ".csv", ".c3d")
_C3D_FORCE = ("Fx", "Fy", "Fz")  # the analog force channels a C3D is read with by default


def _is_bag(path: Path) -> bool:
    return path.suffix.lower() in _BAG_SUFFIXES or (path.is_dir() and (path / "metadata.yaml").exists())


def source_format(path: str | os.PathLike, options: ImportOptions | None = None) -> SourceFormat:
    """The format :func:`load` reads ``path`` as (module docstring): ``"npz"`` or ``"csv"`` (jaxskill
    recordings), ``"csv_export"``, ``"bag"`` or ``"c3d"``. FileNotFoundError for a missing file of a
    known (or no) extension, ValueError for an unknown extension."""
    options = _resolve(options, {})
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.exists() and (suffix in _KNOWN_SUFFIXES or not suffix):
        raise FileNotFoundError(f"recording file not found: {path}")
    if _is_bag(path):
        return "bag"
    if suffix == ".c3d":
        return "c3d"
    if suffix == ".csv":
        return "csv_export" if options.sources is not None else "csv"
    if suffix == ".npz":
        return "npz"
    raise ValueError(f"{path}: unknown recording format {suffix!r}; expected a ROS bag (.bag, rosbag2 directory, "
                     f".mcap, .db3), .c3d, .csv or .npz.")


def load(path: str | os.PathLike, options: ImportOptions | None = None) -> Recording:
    """Load a recording from any supported source (module docstring); :func:`load_with_report` also
    returns the import report."""
    return load_with_report(path, options)[0]


def load_with_report(path: str | os.PathLike,
                     options: ImportOptions | None = None) -> tuple[Recording, ImportReport | None]:
    """``(recording, report)`` from any supported source; ``report`` is None for a jaxskill ``.npz`` or
    ``.csv``, which hold SI fields on one clock already.

    ``options`` (:class:`~jaxskill.io.ImportOptions`) says where each stream comes from and how the
    streams go onto one clock; ``options.events`` attaches perturbation events from a CSV file
    (:func:`~jaxskill.io.read_events`, onsets on the source clock). A jaxskill recording takes none of
    ``sources`` (for a ``.npz``), ``offsets``, ``units`` or ``events`` (ValueError).
    """
    options = _resolve(options, {})
    path = Path(path)
    fmt = source_format(path, options)
    if fmt in ("npz", "csv"):
        given = [k for k in ("sources", "offsets", "units") if getattr(options, k) is not None]
        if given:
            raise ValueError(f"{path}: ImportOptions {', '.join(given)} apply to imported sources (bag, .c3d, CSV "
                             f"export); a jaxskill {path.suffix.lower()} recording needs none.")
        if options.events is not None:
            raise ValueError(f"events: {path} is a jaxskill recording with its own events.")
        if fmt == "csv":
            _check_side_file(path.with_suffix(".json"))
        return (load_npz if fmt == "npz" else load_csv)(path), None
    if fmt == "bag":
        bag = path.parent if path.is_file() and path.suffix.lower() in (".mcap", ".db3") else path
        rec, rep = from_rosbag(bag, options=options)
    elif fmt == "c3d":
        force = None if "force" in (options.sources or {}) else list(_C3D_FORCE)
        rec, rep = from_c3d(path, force=force, options=options)
    else:
        rec, rep = from_csv(path, options=options)
    if options.events is not None:
        t, a, s = read_events(options.events)
        rec = with_events(rec, rep, t, a, s, source=str(options.events), protocol=options.protocol or None)
    return rec, rep


def _check_side_file(side: Path) -> None:
    """A CSV recording's JSON side file (events, ground truth, protocol) must be a JSON object; its event axes
    and signs integers. Checked here, naming the file, before the CSV reader trusts it."""
    import json

    if not side.exists():
        return
    try:
        d = json.loads(side.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{side}: not a JSON file ({err}).") from None
    if not isinstance(d, dict):
        raise ValueError(f"{side}: expected a JSON object (protocol, events, truth), got a {type(d).__name__}.")
    if not isinstance(d.get("protocol", ""), str):
        raise ValueError(f"{side}: 'protocol' must be a string, got {d['protocol']!r}.")
    for k in ("event_time", "event_axis", "event_sign", "truth_M", "truth_B", "truth_K"):
        if k in d:
            try:
                v = np.asarray(d[k], np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"{side}: '{k}' must be numbers, got {d[k]!r}.") from None
            if k in ("event_axis", "event_sign") and not np.all(np.isin(v, (0, 1, 2) if k == "event_axis"
                                                                         else (-1, 1))):
                raise ValueError(f"{side}: '{k}' must hold {'0, 1 or 2' if k == 'event_axis' else '+1 or -1'}, "
                                 f"got {d[k]!r}.")
