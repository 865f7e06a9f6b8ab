"""Several device streams onto one clock: the shared back end of the importers (bags, C3D, CSV exports).

Lab setups record each device on its own clock and rate (Srivastava 2025, "Physics-Informed Multimodal
Framework for Estimating Human Arm Endpoint Impedance During Physical Human-Robot Interaction", MSc thesis,
TU Delft: sEMG ~2 kHz, motion capture 240 Hz, robot 200 Hz, F/T sensor 1 kHz). Every importer collects the
streams it is asked for, then (the options are those of :class:`~jaxskill.io.ImportOptions`)

1. sorts each stream by time stamp (stable) and drops *exact* duplicate stamps (the first sample is
   kept); both are **reported**, never silent;
2. finds gaps (a step longer than ``gap_factor`` times the stream's median period) and **reports**
   them; the resampled signal is linear across a gap (use :meth:`ImportReport.gap_mask` to mask it);
3. reports each stream's clock offset (its first stamp minus the reference stream's first stamp). A
   *known* device clock offset (a device whose clock runs ``d`` s ahead of the others, measured by a
   sync pulse or NTP) is corrected with ``offsets={stream: d}`` (by role, or by topic for bags): ``d``
   is subtracted from that stream's stamps before anything else, and recorded as
   :attr:`StreamInfo.correction`. The reported ``offset`` is measured after the correction. (The
   offsets of first stamps only estimate clock offsets when all devices started together; then
   ``align="first"`` removes them.)
4. resamples by linear interpolation onto one uniform main clock over the span that every stream
   covers (nothing is extrapolated; what lies outside is reported as ``trimmed_start/_end``). The
   main rate is the ``clock`` stream's median rate, or ``fs`` when given. sEMG keeps its own uniform
   clock at its own rate by default (``emg_clock="own"``: ``Recording.emg_time``/``emg_fs``), since
   decimating 2 kHz sEMG to 200 Hz by interpolation would alias it; ``emg_clock="main"`` puts it on
   the main clock.

``Recording.time`` starts at 0 on the first common sample; :attr:`ImportReport.t0` is that instant on
the source's clock (s; UNIX epoch for bags), so absolute times stay in float64 outside the float32
arrays.

Fields that are filled: ``time``, ``position`` (m), ``force`` (N), ``joint_angles`` (rad), ``emg`` (V)
with ``emg_time``/``emg_fs``, and ``command`` (the commanded perturbation: m or N) where a source gives
one. Bags may carry the perturbation events as a topic (``events``: one ``Vector3Stamped`` per onset,
its vector the signed direction); :func:`jaxskill.io.with_events` attaches events from anywhere else (an
events CSV, a C3D's event list), on the source clock. ``activation`` and ground truth are left ``None``.
``position`` and ``force`` are required by ``Recording``: with no source for one of them the importers
raise, unless ``missing="nan"``, which fills it with NaN and lists it in ``report.missing`` (such a
recording does not pass :func:`jaxskill.io.validate`, which rejects non-finite values, so it cannot be
saved until the field is replaced). Streams with no ``Recording`` field (F/T torque, pose orientation,
other markers, joint velocities) are resampled onto the main clock and kept in
:attr:`ImportReport.extra`; they do not shorten the common span, their NaN samples are bridged (and
counted), and they are NaN outside their own coverage.

NaN samples in a stream raise ``ValueError`` (naming stream, channel, first index and count) unless
``on_nan="interpolate"``: the NaN samples are then left out and bridged linearly from their
neighbours, and counted in the report (``nan_count``). C3D marker occlusions appear as NaN.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .import_report import ImportReport, StreamInfo
from .options import ImportOptions
from .recording import Recording, to_device

# Stream names that fill a Recording field; any other stream goes to ``ImportReport.extra``.
_ROLES = ("position", "force", "joint_angles", "emg", "command")


@dataclasses.dataclass
class _Stream:
    """One source stream as read: stamps ``t`` ``(N,)`` float64 s on the source clock (read order),
    values ``v`` ``(N, C)`` float64 in SI units, and what is known about it."""

    info: StreamInfo
    t: np.ndarray
    v: np.ndarray


def _check_exists(path) -> Path:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"recording file not found: {path}")
    return path


def _clean(s: _Stream, gap_factor: float, on_nan: str, where: str) -> _Stream:
    """Sort by stamp, drop exact duplicate stamps and (with ``on_nan="interpolate"``) NaN samples; fill
    the stream's :class:`StreamInfo` (rate, first/last stamp, duplicates, out-of-order stamps, gaps, NaN)."""
    info, t, v = s.info, np.asarray(s.t, np.float64), np.asarray(s.v, np.float64)
    if v.ndim == 1:
        v = v[:, None]
    info.n_samples = t.size
    if v.shape[-1] == 0:
        raise ValueError(f"{where}: stream '{info.name}' ({info.source}) carries no channels.")
    if t.size == 0:
        raise ValueError(f"{where}: stream '{info.name}' ({info.source}) is empty.")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{where}: stream '{info.name}' ({info.source}) has non-finite time stamps.")
    bad = ~np.all(np.isfinite(v), axis=1)
    if bad.any():
        info.nan_count = int(bad.sum())
        info.first_nan = int(np.argmax(bad))
        if on_nan != "interpolate":
            ch = int(np.argmax(~np.isfinite(v[info.first_nan])))
            name = info.channels[ch] if ch < len(info.channels) else str(ch)
            raise ValueError(
                f"{where}: stream '{info.name}' ({info.source}) has {info.nan_count} sample(s) with NaN/inf; "
                f"the first is sample {info.first_nan}, channel {name}. Pass on_nan='interpolate' to bridge "
                f"them linearly (they are counted in the report).")
    info.nonmonotonic = [int(i) + 1 for i in np.flatnonzero(np.diff(t) < 0)]
    order = np.argsort(t, kind="stable")
    t, v, bad = t[order], v[order], bad[order]
    dup = np.concatenate([[False], np.diff(t) == 0])
    info.duplicates = sorted({float(x) for x in t[dup]})
    keep = ~dup & ~bad
    t, v = t[keep], v[keep]
    if t.size < 2:
        raise ValueError(f"{where}: stream '{info.name}' ({info.source}) has fewer than 2 usable samples.")
    dt = np.diff(t)
    med = float(np.median(dt))
    info.fs = 1.0 / med
    info.first, info.last = float(t[0]), float(t[-1])
    info.gaps = [(float(t[i]), float(t[i + 1])) for i in np.flatnonzero(dt > gap_factor * med)]
    return _Stream(info, t, v)


def _correct(streams: dict[str, _Stream], offsets: Mapping[str, float] | None) -> dict[str, _Stream]:
    """Subtract each known clock offset (s, by stream name) from that stream's stamps."""
    out = dict(streams)
    for k, d in (offsets or {}).items():
        if k not in streams:
            raise ValueError(f"offsets: {k!r} is not among the imported streams {list(streams)}.")
        s = streams[k]
        out[k] = _Stream(dataclasses.replace(s.info, correction=float(d)), np.asarray(s.t, np.float64) - d, s.v)
    return out


def _shift(info: StreamInfo, by: float) -> None:
    """Move a stream's reported times (first, last, gaps, duplicates) ``by`` s earlier."""
    info.first -= by
    info.last -= by
    info.gaps = [(a - by, b - by) for a, b in info.gaps]
    info.duplicates = [d - by for d in info.duplicates]


def _pick_clock(cl: dict[str, _Stream], clock: str | None, where: str) -> str:
    """The clock stream: ``clock``, or the fastest measured role (not sEMG or command)."""
    if clock is None:
        main = ([k for k in cl if k in _ROLES and k not in ("emg", "command")]
                or [k for k in cl if k in _ROLES] or list(cl))
        return max(main, key=lambda k: cl[k].info.fs)
    if clock not in cl:
        raise ValueError(f"{where}: clock stream {clock!r} is not among the imported streams {list(cl)}.")
    return clock


def _interp(s: _Stream, grid: np.ndarray, fill=None) -> np.ndarray:
    """``(len(grid), C)``: the stream interpolated linearly at ``grid`` (s); ``fill`` outside its span
    (None: its end values)."""
    return np.stack([np.interp(grid, s.t, s.v[:, c], left=fill, right=fill) for c in range(s.v.shape[1])], axis=1)


def _resample(cl: dict[str, _Stream], start: float, end: float, rate: float, options: ImportOptions,
              where: str) -> tuple[dict, dict, dict, float | None]:
    """``(fields, extra, extra_channels, emg_fs)``: the roles on the main clock of ``rate`` Hz over
    ``[start, end]`` (sEMG on its own clock with ``emg_clock="own"``), the extra streams NaN outside
    their own span. ``fields["time"]`` is ``(T,)`` s from 0."""
    n = int(math.floor((end - start) * rate + 1e-6)) + 1
    rel = np.arange(n) / rate
    grid = np.minimum(start + rel, end)  # float rounding only: the last sample may land 1 ulp past `end`
    fields: dict = {"time": rel}
    extra, extra_ch = {}, {}
    efs = None
    for k, s in cl.items():
        if k == "emg" and options.emg_clock == "own":
            efs = float(options.emg_fs) if options.emg_fs is not None else s.info.fs
            ne = int(math.floor((end - start) * efs + 1e-6)) + 1
            erel = np.arange(ne) / efs
            fields["emg"] = _interp(s, np.minimum(start + erel, end))
            fields["emg_time"] = erel
        elif k in _ROLES:
            arr = _interp(s, grid)
            if k in ("position", "force", "command") and arr.shape[1] != 3:
                raise ValueError(f"{where}: stream '{k}' ({s.info.source}) must have 3 channels, "
                                 f"got {arr.shape[1]}.")
            fields[k] = arr
        else:
            extra[k] = _interp(s, grid, np.nan)
            extra_ch[k] = list(s.info.channels)
    return fields, extra, extra_ch, efs


def _events_in_span(events: tuple, start: float, end: float, where: str) -> tuple[dict, dict]:
    """``(Recording event fields, report.events)`` of ``(t, axis, sign, source)`` onsets inside the span."""
    et, ea, es, esrc = events
    et = np.asarray(et, np.float64) - start
    inside = (et >= 0) & (et <= end - start)
    info = {"source": esrc, "n": int(inside.sum()), "dropped": [float(x) for x in et[~inside]]}
    if not inside.any():
        raise ValueError(f"{where}: none of the {et.size} perturbation event(s) from {esrc} lies in the "
                         f"common span [0, {end - start:.6g}] s (onsets relative to t0: "
                         f"{[round(float(x), 4) for x in et[:5]]}...).")
    fields = dict(event_time=to_device(et[inside], jnp.result_type(float)),
                  event_axis=to_device(np.asarray(ea)[inside], np.int32),
                  event_sign=to_device(np.asarray(es)[inside], np.int32))
    return fields, info


def _assemble(streams: dict[str, _Stream], options: ImportOptions, *, source: str, notes=(), t_base: float = 0.0,
              events: tuple | None = None) -> tuple[Recording, ImportReport]:
    """Clean, align and resample named streams into ``(Recording, ImportReport)`` (module docstring).

    ``streams`` maps a name to a stream; ``position``, ``force``, ``joint_angles``, ``emg`` and
    ``command`` fill those Recording fields, any other name goes to ``report.extra``. Read from
    ``options``: ``clock``, ``fs``, ``emg_clock``, ``emg_fs``, ``align``, ``offsets`` (by stream name),
    ``gap_factor``, ``on_nan``, ``missing``, ``protocol``. Stream times are s on the source clock minus
    ``t_base`` (added back into ``report.t0``). ``events``: ``(t, axis, sign, source)`` onsets on the
    streams' clock (already corrected); those outside the common span are left out and listed.
    """
    where = source
    streams = _correct(streams, options.offsets)
    miss = [r for r in ("position", "force") if r not in streams]
    if miss and options.missing == "raise":
        raise ValueError(f"{where}: no source for required field(s) {miss}; give one, or pass missing='nan' "
                         f"to fill with NaN (the recording then fails jaxskill.io.validate until replaced).")
    if not streams:
        raise ValueError(f"{where}: no streams to import.")
    # Extra streams (other markers, torque) never raise on NaN and do not limit the common span:
    # outside their own coverage they are NaN in report.extra.
    cl = {k: _clean(s, options.gap_factor, options.on_nan if k in _ROLES else "interpolate", where)
          for k, s in streams.items()}
    span = [s for k, s in cl.items() if k in _ROLES] or list(cl.values())
    clock = _pick_clock(cl, options.clock, where)
    ref = cl[clock].info.first
    for s in cl.values():
        s.info.offset = s.info.first - ref
        if options.align == "first" and s.info.offset != 0.0:
            s.t = s.t - s.info.offset
            _shift(s.info, s.info.offset)
    start = max(s.t[0] for s in span)
    end = min(s.t[-1] for s in span)
    if not end > start:
        raise ValueError(f"{where}: the streams do not overlap in time (latest start {start!r} s, earliest "
                         f"end {end!r} s); offsets: { {k: s.info.offset for k, s in cl.items()} }.")
    rate = options.fs if options.fs is not None else cl[clock].info.fs
    fields, extra, extra_ch, efs = _resample(cl, start, end, rate, options, where)
    for k in miss:
        fields[k] = np.full((fields["time"].size, 3), np.nan)
    for s in cl.values():
        s.info.trimmed_start = max(float(start - s.t[0]), 0.0)
        s.info.trimmed_end = max(float(s.t[-1] - end), 0.0)
        _shift(s.info, start)
    ev_fields, ev_info = ({}, None) if events is None else _events_in_span(events, start, end, where)
    dtype = jnp.result_type(float)
    arrays = {k: to_device(v, dtype) for k, v in fields.items()}
    rec = Recording(**arrays, fs=rate, emg_fs=efs, protocol=options.protocol, **ev_fields)
    report = ImportReport(source=str(source), t0=float(start) + t_base, fs=rate,
                          clock=clock if options.fs is None else "fs", emg_fs=efs,
                          streams={k: s.info for k, s in cl.items()}, extra=extra, extra_channels=extra_ch,
                          missing=miss, notes=list(notes), events=ev_info)
    return rec, report
