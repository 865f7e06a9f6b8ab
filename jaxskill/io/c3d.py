"""Import C3D files (motion capture markers + analog channels) with ``ezc3d``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .clock import _assemble, _check_exists, _Stream
from .import_report import ImportReport, StreamInfo
from .options import ImportOptions, _resolve
from .recording import UNITS, Recording

__all__ = ["from_c3d"]

_C3D_ROLES = ("position", "force", "emg")


def from_c3d(path, *, marker: str | None = None, emg: Sequence[str] | None = None,
             force: Sequence[str] | None = None, options: ImportOptions | None = None,
             **overrides) -> tuple[Recording, ImportReport]:
    """Read a C3D file (motion capture + analog channels) with ``ezc3d``.

    Args:
        path: the ``.c3d`` file.
        marker: the marker label used as the endpoint ``position`` (default: ``options.sources["position"]``,
            else the only marker, or an error listing the labels when there are several). Marker
            coordinates are converted from ``POINT:UNITS`` (mm by default) to m; every other marker goes
            to ``report.extra[label]`` (its occluded frames bridged linearly, NaN outside its visible
            span; it does not shorten the common span, and a marker with < 2 visible frames is left out
            with a note).
        emg: analog labels of the sEMG channels (converted from ``ANALOG:UNITS``, V when absent; an
            unknown unit raises). ``force``: three analog labels (Fx, Fy, Fz) in ``options.force_unit``.
            Defaults: ``options.sources["emg"]`` / ``["force"]``, else none.
        options: :class:`~jaxskill.io.ImportOptions`; ``**overrides`` replace its fields, e.g.
            ``on_nan="interpolate"`` (occluded markers read as NaN) or ``clock="force"``. ``clock``:
            ``"position"`` (marker frames, the default) or ``"force"``/``"emg"`` (analog rate). Markers
            and analogs share the file's start (no offsets in a C3D); analog sample ``j`` is at
            ``j / ANALOG:RATE``. ezc3d already applies ANALOG:SCALE/OFFSET/GEN_SCALE.

    A file without analog channels (markers only) raises when ``emg`` or ``force`` is asked for.

    Returns:
        ``(recording, report)``; see :mod:`jaxskill.io.clock` for what is filled.
    """
    import ezc3d

    path = _check_exists(path)
    opts = _resolve(options, overrides)
    src = dict(opts.sources or {})
    unknown = [k for k in src if k not in _C3D_ROLES]
    if unknown:
        raise ValueError(f"sources: unknown C3D role(s) {unknown}; expected position (a marker), force (3 analog "
                         f"channels), emg (analog channels).")
    marker = marker if marker is not None else _one(src.get("position"), "position")
    emg = emg if emg is not None else _many(src.get("emg"))
    force = force if force is not None else _many(src.get("force"))
    try:
        c = ezc3d.c3d(str(path))
    except Exception as err:  # ezc3d raises RuntimeError/IOError on a corrupt file
        raise ValueError(f"{path}: not a readable C3D file ({err}).") from err
    params = c["parameters"]
    streams, notes = _markers(path, params, np.asarray(c["data"]["points"], np.float64), marker)
    ana = np.asarray(c["data"]["analogs"], np.float64)  # (1, A, F * ratio)
    if emg:
        streams["emg"] = _analog(path, params, ana, list(emg), "emg", "voltage", opts.force_unit)
    if force:
        if len(force) != 3:
            raise ValueError(f"force must name 3 analog channels (Fx, Fy, Fz), got {force!r}.")
        streams["force"] = _analog(path, params, ana, list(force), "force", "force", opts.force_unit)
    if opts.clock is None and "position" in streams:
        opts = opts.replace(clock="position")
    return _assemble(streams, opts, source=str(path), notes=notes)


def _one(src, role: str) -> str | None:
    if src is not None and not isinstance(src, str):
        raise ValueError(f"sources[{role!r}]: a C3D {role} is one marker label, got {list(src)}.")
    return src


def _many(src) -> list[str] | None:
    return None if src is None else [src] if isinstance(src, str) else list(src)


def _labels(group: dict) -> list[str]:
    return [str(x).strip() for x in group.get("LABELS", {}).get("value", [])]


def _c3d_units(params, group: str, n: int, default: str) -> list[str]:
    u = params.get(group, {}).get("UNITS", {}).get("value", [])
    if isinstance(u, str):
        u = [u]
    u = [str(x).strip() for x in u]
    return u if len(u) >= n else u + [default] * (n - len(u))


def _markers(path, params, pts: np.ndarray, marker: str | None) -> tuple[dict[str, _Stream], list[str]]:
    """``(streams, notes)`` of the markers ``pts`` ``(4, M, F)``: ``marker`` as ``position``, the others
    by label, in m on the frame clock."""
    mlabels = _labels(params.get("POINT", {}))
    streams: dict[str, _Stream] = {}
    notes: list[str] = []
    if marker is None and len(mlabels) == 1:
        marker = mlabels[0]
    if marker is None and mlabels:
        raise ValueError(f"{path}: pass marker=...; the file has markers {mlabels}.")
    if marker is None:
        return streams, notes
    if marker not in mlabels:
        raise ValueError(f"{path}: marker {marker!r} not found; available markers: {mlabels}.")
    unit = _c3d_units(params, "POINT", 1, "mm")[0]
    if unit not in UNITS["length"]:
        raise ValueError(f"{path}: POINT:UNITS is {unit!r}; known length units are {list(UNITS['length'])}.")
    scale = UNITS["length"][unit]
    if pts.shape[2] == 0:
        raise ValueError(f"{path}: the file has no marker frames.")
    t = np.arange(pts.shape[2]) / float(np.ravel(params["POINT"]["RATE"]["value"])[0])
    for i, lab in enumerate(mlabels):
        name = "position" if lab == marker else lab
        if name != "position" and np.sum(np.all(np.isfinite(pts[:3, i, :]), axis=0)) < 2:
            notes.append(f"marker {lab!r} has fewer than 2 visible frames; left out of report.extra.")
            continue
        streams[name] = _Stream(StreamInfo(name=name, source=f"marker {lab}", stamps="file",
                                           channels=["x", "y", "z"]), t, pts[:3, i, :].T * scale)
    return streams, notes


def _analog(path, params, ana: np.ndarray, labels: list[str], role: str, quantity: str, force_unit: str) -> _Stream:
    """The analog channels ``labels`` of ``ana`` ``(1, A, N)`` as one stream in SI units (force channels
    in ``force_unit``, the others in their ``ANALOG:UNITS``, V when absent) on the analog clock."""
    alabels = _labels(params.get("ANALOG", {}))
    if not alabels or ana.size == 0:
        raise ValueError(f"{path}: the file has no analog channels (ANALOG:LABELS is empty); {role} expects "
                         f"analog channel(s) {list(labels)}.")
    missing = [x for x in labels if x not in alabels]
    if missing:
        raise ValueError(f"{path}: analog channel(s) {missing} (for {role}) not found; "
                         f"available analog channels: {alabels}.")
    aunits = _c3d_units(params, "ANALOG", len(alabels), "V")
    cols = []
    for i in (alabels.index(x) for x in labels):
        u = force_unit if quantity == "force" else (aunits[i] or "V")
        if u not in UNITS[quantity]:
            raise ValueError(f"{path}: analog channel {alabels[i]!r} has unit {u!r}; known {quantity} "
                             f"units are {list(UNITS[quantity])}.")
        cols.append(ana[0, i, :] * UNITS[quantity][u])
    v = np.stack(cols, axis=1)
    t = np.arange(v.shape[0]) / float(np.ravel(params["ANALOG"]["RATE"]["value"])[0])
    return _Stream(StreamInfo(name=role, source=f"analog {', '.join(labels)}", stamps="file",
                              channels=list(labels)), t, v)
