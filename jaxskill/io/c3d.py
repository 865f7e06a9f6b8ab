"""Import C3D files (motion capture markers + analog channels) with ``ezc3d``."""

from __future__ import annotations

import numpy as np

from .clock import _assemble, _check_exists, _Stream
from .import_report import ImportReport, StreamInfo
from .recording import UNITS, Recording

__all__ = ["from_c3d"]


def _labels(group: dict) -> list[str]:
    return [str(x).strip() for x in group.get("LABELS", {}).get("value", [])]


def _c3d_units(params, group: str, n: int, default: str) -> list[str]:
    u = params.get(group, {}).get("UNITS", {}).get("value", [])
    if isinstance(u, str):
        u = [u]
    u = [str(x).strip() for x in u]
    return u if len(u) >= n else u + [default] * (n - len(u))


def from_c3d(path, *, marker: str | None = None, emg: list[str] | None = None,
             force: list[str] | None = None, force_unit: str = "N", clock: str | None = None,
             fs: float | None = None, emg_clock: str = "own", gap_factor: float = 3.0,
             on_nan: str = "raise", missing: str = "raise", offsets: dict[str, float] | None = None,
             protocol: str = "") -> tuple[Recording, ImportReport]:
    """Read a C3D file (motion capture + analog channels) with ``ezc3d``.

    Args:
        path: the ``.c3d`` file.
        marker: the marker label used as the endpoint ``position`` (default: the only marker, or an
            error listing the labels when there are several). Marker coordinates are converted from
            ``POINT:UNITS`` (mm by default) to m; every other marker goes to ``report.extra[label]``
            (its occluded frames bridged linearly, NaN outside its visible span; it does not shorten
            the common span, and a marker with < 2 visible frames is left out with a note).
        emg: analog labels of the sEMG channels (converted from ``ANALOG:UNITS``, V when absent; an
            unknown unit raises). ``force``: three analog labels (Fx, Fy, Fz) in ``force_unit``.
        clock: ``"position"`` (marker frames) or ``"force"``/``"emg"`` (analog rate); default: the
            marker rate. Markers and analogs share the file's start (no offsets in a C3D); analog sample
            ``j`` is at ``j / ANALOG:RATE``. ezc3d already applies ANALOG:SCALE/OFFSET/GEN_SCALE.
        on_nan: occluded markers read as NaN: ``"raise"`` (default) or ``"interpolate"`` (bridged,
            counted in the report).
        offsets: role -> known clock offset (s) subtracted from that stream's times (module docstring).
        protocol: stored as ``Recording.protocol``.

    A file without analog channels (markers only) raises when ``emg`` or ``force`` is asked for.

    Returns:
        ``(recording, report)``; see the module docstring for what is filled.
    """
    import ezc3d

    path = _check_exists(path)
    try:
        c = ezc3d.c3d(str(path))
    except Exception as err:  # ezc3d raises RuntimeError/IOError on a corrupt file
        raise ValueError(f"{path}: not a readable C3D file ({err}).") from err
    params = c["parameters"]
    pts = np.asarray(c["data"]["points"], np.float64)  # (4, M, F)
    ana = np.asarray(c["data"]["analogs"], np.float64)  # (1, A, F * ratio)
    mlabels = _labels(params.get("POINT", {}))
    alabels = _labels(params.get("ANALOG", {}))
    prate = float(np.ravel(params["POINT"]["RATE"]["value"])[0]) if mlabels else float("nan")
    arate = float(np.ravel(params["ANALOG"]["RATE"]["value"])[0]) if alabels else float("nan")
    streams: dict[str, _Stream] = {}
    notes: list[str] = []
    if marker is None and len(mlabels) == 1:
        marker = mlabels[0]
    if marker is None and mlabels:
        raise ValueError(f"{path}: pass marker=...; the file has markers {mlabels}.")
    if marker is not None:
        if marker not in mlabels:
            raise ValueError(f"{path}: marker {marker!r} not found; available markers: {mlabels}.")
        unit = _c3d_units(params, "POINT", 1, "mm")[0]
        if unit not in UNITS["length"]:
            raise ValueError(f"{path}: POINT:UNITS is {unit!r}; known length units are {list(UNITS['length'])}.")
        scale = UNITS["length"][unit]
        if pts.shape[2] == 0:
            raise ValueError(f"{path}: the file has no marker frames.")
        t = np.arange(pts.shape[2]) / prate
        for i, lab in enumerate(mlabels):
            name = "position" if lab == marker else lab
            if name != "position" and np.sum(np.all(np.isfinite(pts[:3, i, :]), axis=0)) < 2:
                notes.append(f"marker {lab!r} has fewer than 2 visible frames; left out of report.extra.")
                continue
            streams[name] = _Stream(StreamInfo(name=name, source=f"marker {lab}", stamps="file",
                                               channels=["x", "y", "z"]), t, pts[:3, i, :].T * scale)
    aunits = _c3d_units(params, "ANALOG", len(alabels), "V")

    def analog(labels, role, quantity, default_unit):
        if not alabels or ana.size == 0:
            raise ValueError(f"{path}: the file has no analog channels (ANALOG:LABELS is empty); {role} expects "
                             f"analog channel(s) {list(labels)}.")
        missing_l = [x for x in labels if x not in alabels]
        if missing_l:
            raise ValueError(f"{path}: analog channel(s) {missing_l} (for {role}) not found; "
                             f"available analog channels: {alabels}.")
        idx = [alabels.index(x) for x in labels]
        cols = []
        for i in idx:
            u = aunits[i] or default_unit
            if quantity == "force":
                u = force_unit
            if u not in UNITS[quantity]:
                raise ValueError(f"{path}: analog channel {alabels[i]!r} has unit {u!r}; known {quantity} "
                                 f"units are {list(UNITS[quantity])}.")
            cols.append(ana[0, i, :] * UNITS[quantity][u])
        v = np.stack(cols, axis=1)
        t = np.arange(v.shape[0]) / arate
        return _Stream(StreamInfo(name=role, source=f"analog {', '.join(labels)}", stamps="file",
                                  channels=list(labels)), t, v)

    if emg:
        streams["emg"] = analog(list(emg), "emg", "voltage", "V")
    if force:
        if len(force) != 3:
            raise ValueError(f"force must name 3 analog channels (Fx, Fy, Fz), got {force!r}.")
        streams["force"] = analog(list(force), "force", "force", force_unit)
    if clock is None and "position" in streams:
        clock = "position"
    return _assemble(streams, source=str(path), clock=clock, fs=fs, emg_clock=emg_clock,
                     gap_factor=gap_factor, on_nan=on_nan, missing=missing, notes=notes, offsets=offsets,
                     protocol=protocol)
