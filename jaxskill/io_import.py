"""Import real recordings (ROS 1/2 bags, C3D, CSV exports) into a :class:`jaxskill.io.Recording`.

Lab setups record each device on its own clock and rate (Srivastava 2025: sEMG ~2 kHz, motion capture
240 Hz, robot 200 Hz, F/T sensor 1 kHz). Every importer here collects the streams it is asked for, then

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
its vector the signed direction); :func:`with_events` attaches events from anywhere else (an events
CSV, a C3D's event list), on the source clock. ``activation`` and ground truth are left ``None``. ``position`` and
``force`` are required by ``Recording``: with no source for one of them the importers raise, unless
``missing="nan"``, which fills it with NaN and lists it in ``report.missing`` (such a recording does
not pass :func:`jaxskill.io.validate`, which rejects non-finite values, so it cannot be saved until the
field is replaced). Streams with no ``Recording`` field (F/T torque, pose orientation, other markers,
joint velocities) are resampled onto the main clock and kept in :attr:`ImportReport.extra`; they do
not shorten the common span, their NaN samples are bridged (and counted), and they are NaN outside
their own coverage.

NaN samples in a stream raise ``ValueError`` (naming stream, channel, first index and count) unless
``on_nan="interpolate"``: the NaN samples are then left out and bridged linearly from their
neighbours, and counted in the report (``nan_count``). C3D marker occlusions appear as NaN.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .io import UNITS, Recording

__all__ = ["ImportReport", "StreamInfo", "from_rosbag", "from_c3d", "from_csv", "bag_topics", "with_events",
           "read_events"]

_ROLES = ("position", "force", "joint_angles", "emg", "command")


# --------------------------------------------------------------------------- report


@dataclasses.dataclass
class StreamInfo:
    """What was found in one source stream. Times are s relative to :attr:`ImportReport.t0`.

    Attributes:
        name: the role (``"force"``, ``"position"``, ``"joint_angles"``, ``"emg"``) or extra name.
        source: topic / label(s) / column(s) it came from.
        msgtype: the ROS message type (``""`` for C3D and CSV).
        stamps: ``"header"``, ``"bag"`` (receive time) or ``"file"``.
        n_samples: samples read (before duplicates are dropped).
        fs: median sample rate, Hz.
        first, last: first and last stamp.
        offset: first stamp minus the reference stream's first stamp (s).
        duplicates: stamps that occurred more than once (later copies were dropped).
        nonmonotonic: indices (in read order) of samples whose stamp is earlier than the previous one.
        gaps: ``(start, end)`` of each step longer than ``gap_factor`` median periods.
        nan_count: samples with a NaN in any channel; ``first_nan``: read-order index of the first.
        trimmed_start, trimmed_end: s of this stream outside the common span (not resampled).
        channels: channel names where known (joint names, marker/analog labels, columns).
        correction: the known clock offset (s) subtracted from this stream's stamps (``offsets=``).
    """

    name: str
    source: str
    msgtype: str = ""
    stamps: str = "header"
    n_samples: int = 0
    fs: float = float("nan")
    first: float = float("nan")
    last: float = float("nan")
    offset: float = 0.0
    duplicates: list[float] = dataclasses.field(default_factory=list)
    nonmonotonic: list[int] = dataclasses.field(default_factory=list)
    gaps: list[tuple[float, float]] = dataclasses.field(default_factory=list)
    nan_count: int = 0
    first_nan: int | None = None
    trimmed_start: float = 0.0
    trimmed_end: float = 0.0
    channels: list[str] = dataclasses.field(default_factory=list)
    correction: float = 0.0


@dataclasses.dataclass
class ImportReport:
    """Everything the import found or did that is not in the :class:`Recording` itself.

    Attributes:
        source: the file or bag path.
        t0: the first common sample on the source clock (s); ``Recording.time`` is relative to it.
        fs: the main clock rate (Hz); ``clock``: the stream that set it, or ``"fs"``.
        emg_fs: the sEMG clock rate (Hz) or None.
        streams: one :class:`StreamInfo` per stream, by name.
        extra: streams without a Recording field, resampled onto the main clock, ``(T, C)``.
        extra_channels: channel names of each ``extra`` entry.
        missing: required Recording fields that had no source and were filled with NaN.
        notes: free-text remarks (stamp fallbacks, alignment, events outside the span).
        events: perturbation events read with the streams (``source``, ``n`` kept, ``dropped`` onsets
            outside the common span, on the source clock relative to ``t0``), or None.
    """

    source: str
    t0: float
    fs: float
    clock: str
    emg_fs: float | None
    streams: dict[str, StreamInfo]
    extra: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    extra_channels: dict[str, list[str]] = dataclasses.field(default_factory=dict)
    missing: list[str] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)
    events: dict | None = None

    @property
    def offsets(self) -> dict[str, float]:
        """Clock offset (first stamp minus the reference's first stamp, s) per stream."""
        return {k: s.offset for k, s in self.streams.items()}

    @property
    def clean(self) -> bool:
        """True when no stream had duplicates, out-of-order stamps, gaps, NaN or missing fields."""
        return not self.missing and not any(
            s.duplicates or s.nonmonotonic or s.gaps or s.nan_count for s in self.streams.values())

    def gap_mask(self, time, streams=None) -> np.ndarray:
        """Boolean mask over ``time`` (s, relative to ``t0``): True inside a gap of any of ``streams``."""
        t = np.asarray(time, dtype=np.float64)
        mask = np.zeros(t.shape, bool)
        for name, s in self.streams.items():
            if streams is not None and name not in streams:
                continue
            for a, b in s.gaps:
                mask |= (t > a) & (t < b)
        return mask

    def to_dict(self) -> dict:
        """Everything but the ``extra`` arrays, as JSON-ready Python types (for an import report file)."""
        d = dataclasses.asdict(self)
        d.pop("extra")
        d["extra_shapes"] = {k: list(np.shape(v)) for k, v in self.extra.items()}
        d["clean"] = self.clean
        return d

    def summary(self) -> str:
        """A few lines for a log: rate, span, and every irregularity per stream."""
        lines = [f"{self.source}: main clock {self.fs:g} Hz ({self.clock}), t0 = {self.t0:.6f} s"
                 + (f", sEMG {self.emg_fs:g} Hz" if self.emg_fs else "")]
        for name, s in self.streams.items():
            lines.append(
                f"  {name} <- {s.source} [{s.msgtype or 'file'}; {s.stamps} stamps]: {s.n_samples} samples, "
                f"{s.fs:.4g} Hz, offset {s.offset:+.6f} s, {len(s.duplicates)} duplicate(s), "
                f"{len(s.nonmonotonic)} out of order, {len(s.gaps)} gap(s), {s.nan_count} NaN sample(s), "
                f"trimmed {s.trimmed_start:.4g}/{s.trimmed_end:.4g} s"
                + (f", clock corrected by {-s.correction:+.6f} s" if s.correction else ""))
        if self.missing:
            lines.append(f"  missing (NaN-filled): {', '.join(self.missing)}")
        if self.events is not None:
            dropped = len(self.events["dropped"])
            lines.append(f"  events <- {self.events['source']}: {self.events['n']} onset(s)"
                         + (f", {dropped} outside the span left out" if dropped else ""))
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


# --------------------------------------------------------------------------- core


@dataclasses.dataclass
class _Stream:
    info: StreamInfo
    t: np.ndarray  # (N,) float64 s on the source clock, read order
    v: np.ndarray  # (N, C) float64


def _clean(s: _Stream, gap_factor: float, on_nan: str, where: str) -> _Stream:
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


def _assemble(streams: dict[str, _Stream], *, source: str, clock: str | None = None,
              fs: float | None = None, emg_clock: str = "own", emg_fs: float | None = None,
              gap_factor: float = 3.0, on_nan: str = "raise", missing: str = "raise",
              align: str = "stamps", notes=(), t_base: float = 0.0, offsets: dict | None = None,
              events: tuple | None = None, protocol: str = "") -> tuple[Recording, ImportReport]:
    """Clean, align and resample named streams into a Recording (the shared back end of the importers).

    ``streams`` maps a name to a stream; the names ``position``, ``force``, ``joint_angles`` and
    ``emg`` fill those Recording fields, any other name goes to ``report.extra``.
    ``align="stamps"`` trusts the stamps (one shared clock); ``align="first"`` shifts every stream so
    that its first stamp coincides with the reference's (for devices with unsynchronized clocks whose
    recordings started together); the offsets are reported either way. Stream times are s on the
    source clock minus ``t_base`` (added back into ``report.t0``). ``offsets``: stream name -> known
    clock offset (s) subtracted from its stamps first. ``events``: ``(t, axis, sign, source)`` onsets
    on the streams' clock (already corrected); those outside the common span are left out and listed.
    """
    where = source
    if on_nan not in ("raise", "interpolate"):
        raise ValueError(f"on_nan must be 'raise' or 'interpolate', got {on_nan!r}.")
    if missing not in ("raise", "nan"):
        raise ValueError(f"missing must be 'raise' or 'nan', got {missing!r}.")
    if emg_clock not in ("own", "main"):
        raise ValueError(f"emg_clock must be 'own' or 'main', got {emg_clock!r}.")
    if align not in ("stamps", "first"):
        raise ValueError(f"align must be 'stamps' or 'first', got {align!r}.")
    if gap_factor <= 1:
        raise ValueError(f"gap_factor must be > 1, got {gap_factor!r}.")
    if fs is not None and not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive rate in Hz, got {fs!r}.")
    offsets = dict(offsets or {})
    for k, d in offsets.items():
        if k not in streams:
            raise ValueError(f"offsets: {k!r} is not among the imported streams {list(streams)}.")
        if not (isinstance(d, (int, float)) and np.isfinite(d)):
            raise ValueError(f"offsets[{k!r}] must be a finite number of seconds, got {d!r}.")
        s = streams[k]
        streams[k] = _Stream(dataclasses.replace(s.info, correction=float(d)), np.asarray(s.t, np.float64) - d, s.v)
    miss = [r for r in ("position", "force") if r not in streams]
    if miss and missing == "raise":
        raise ValueError(f"{where}: no source for required field(s) {miss}; give one, or pass missing='nan' "
                         f"to fill with NaN (the recording then fails jaxskill.io.validate until replaced).")
    if not streams:
        raise ValueError(f"{where}: no streams to import.")
    # Extra streams (other markers, torque) never raise on NaN and do not limit the common span:
    # outside their own coverage they are NaN in report.extra.
    cl = {k: _clean(s, gap_factor, on_nan if k in _ROLES else "interpolate", where) for k, s in streams.items()}
    span = [s for k, s in cl.items() if k in _ROLES] or list(cl.values())
    if clock is None:
        main = ([k for k in cl if k in _ROLES and k not in ("emg", "command")]
                or [k for k in cl if k in _ROLES] or list(cl))
        clock = max(main, key=lambda k: cl[k].info.fs)
    elif clock not in cl:
        raise ValueError(f"{where}: clock stream {clock!r} is not among the imported streams {list(cl)}.")
    ref = cl[clock].info.first
    for s in cl.values():
        s.info.offset = s.info.first - ref
        if align == "first" and s.info.offset != 0.0:
            sh = s.info.offset
            s.t = s.t - sh
            s.info.first -= sh
            s.info.last -= sh
            s.info.gaps = [(a - sh, b - sh) for a, b in s.info.gaps]
            s.info.duplicates = [d - sh for d in s.info.duplicates]
    start = max(s.t[0] for s in span)
    end = min(s.t[-1] for s in span)
    if not end > start:
        raise ValueError(f"{where}: the streams do not overlap in time (latest start {start!r} s, earliest "
                         f"end {end!r} s); offsets: { {k: s.info.offset for k, s in cl.items()} }.")
    rate = float(fs) if fs is not None else cl[clock].info.fs
    n = int(math.floor((end - start) * rate + 1e-6)) + 1
    rel = np.arange(n) / rate
    grid = np.minimum(start + rel, end)  # float rounding only: the last sample may land 1 ulp past `end`

    def interp(s: _Stream, g: np.ndarray, fill=None) -> np.ndarray:
        return np.stack([np.interp(g, s.t, s.v[:, c], left=fill, right=fill) for c in range(s.v.shape[1])],
                        axis=1)

    fields: dict = {"time": rel}
    extra, extra_ch = {}, {}
    efs = None
    for k, s in cl.items():
        if k == "emg" and emg_clock == "own":
            efs = float(emg_fs) if emg_fs is not None else s.info.fs
            ne = int(math.floor((end - start) * efs + 1e-6)) + 1
            erel = np.arange(ne) / efs
            fields["emg"] = interp(s, np.minimum(start + erel, end))
            fields["emg_time"] = erel
        elif k in _ROLES:
            arr = interp(s, grid)
            if k in ("position", "force", "command") and arr.shape[1] != 3:
                raise ValueError(f"{where}: stream '{k}' ({s.info.source}) must have 3 channels, "
                                 f"got {arr.shape[1]}.")
            fields[k] = arr
        else:
            extra[k] = interp(s, grid, np.nan)
            extra_ch[k] = list(s.info.channels)
    for k in miss:
        fields[k] = np.full((n, 3), np.nan)
    infos = {}
    for k, s in cl.items():
        s.info.trimmed_start = max(float(start - s.t[0]), 0.0)
        s.info.trimmed_end = max(float(s.t[-1] - end), 0.0)
        s.info.first -= start
        s.info.last -= start
        s.info.gaps = [(a - start, b - start) for a, b in s.info.gaps]
        s.info.duplicates = [d - start for d in s.info.duplicates]
        infos[k] = s.info
    ev_fields, ev_info = {}, None
    if events is not None:
        et, ea, es, esrc = events
        et = np.asarray(et, np.float64) - start
        inside = (et >= 0) & (et <= end - start)
        ev_info = {"source": esrc, "n": int(inside.sum()), "dropped": [float(x) for x in et[~inside]]}
        if not inside.any():
            raise ValueError(f"{where}: none of the {et.size} perturbation event(s) from {esrc} lies in the "
                             f"common span [0, {end - start:.6g}] s (onsets relative to t0: "
                             f"{[round(float(x), 4) for x in et[:5]]}...).")
        ev_fields = dict(event_time=jnp.asarray(et[inside], jnp.result_type(float)),
                         event_axis=jnp.asarray(np.asarray(ea)[inside], jnp.int32),
                         event_sign=jnp.asarray(np.asarray(es)[inside], jnp.int32))
    dtype = jnp.result_type(float)
    rec = Recording(
        time=jnp.asarray(fields["time"], dtype), position=jnp.asarray(fields["position"], dtype),
        force=jnp.asarray(fields["force"], dtype), fs=rate,
        emg=None if "emg" not in fields else jnp.asarray(fields["emg"], dtype),
        emg_time=None if "emg_time" not in fields else jnp.asarray(fields["emg_time"], dtype),
        joint_angles=None if "joint_angles" not in fields else jnp.asarray(fields["joint_angles"], dtype),
        command=None if "command" not in fields else jnp.asarray(fields["command"], dtype),
        emg_fs=efs, protocol=protocol, **ev_fields)
    report = ImportReport(source=str(source), t0=float(start) + t_base, fs=rate, clock=clock if fs is None else "fs",
                          emg_fs=efs, streams=infos, extra=extra, extra_channels=extra_ch, missing=miss,
                          notes=list(notes), events=ev_info)
    return rec, report


def _check_exists(path) -> Path:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"recording file not found: {path}")
    return path


# --------------------------------------------------------------------------- ROS bags

# role -> accepted message types (rosbags names both ROS 1 and ROS 2 types ``pkg/msg/Type``)
_MSGTYPES = {
    "force": ("geometry_msgs/msg/WrenchStamped",),
    "position": ("geometry_msgs/msg/PoseStamped",),
    "joint_angles": ("sensor_msgs/msg/JointState",),
    "emg": ("std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64MultiArray"),
    "command": ("geometry_msgs/msg/Vector3Stamped",),
    "events": ("geometry_msgs/msg/Vector3Stamped",),
}


def _norm_type(t: str) -> str:
    parts = t.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else t


def _open_bag(path, wanted=None):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
    try:
        reader.open()
    except Exception as err:  # AnyReaderError, and sqlite3 / struct / yaml errors of damaged files
        want = f"; wanted {wanted}" if wanted else ""
        raise ValueError(f"{path}: not a readable ROS 1 or ROS 2 bag -- truncated or corrupt? "
                         f"({type(err).__name__}: {err}){want}.") from err
    return reader


def bag_topics(path) -> dict[str, tuple[str, int]]:
    """Topics of a ROS 1 / ROS 2 bag: ``{topic: (message type, message count)}`` (counts as the bag's
    index lists them)."""
    path = _check_exists(path)
    reader = _open_bag(path)
    try:
        out: dict[str, tuple[str, int]] = {}
        for c in reader.connections:
            mt, n = out.get(c.topic, (_norm_type(c.msgtype), 0))
            out[c.topic] = (mt, n + int(c.msgcount))
        return out
    finally:
        reader.close()


def from_rosbag(path, topics: dict[str, str], *, clock: str | None = None, fs: float | None = None,
                stamps: str = "header", emg_layout: str = "sample", emg_fs: float | None = None,
                emg_channels: int | None = None, emg_block_stamp: str = "last", emg_clock: str = "own",
                gap_factor: float = 3.0, on_nan: str = "raise", missing: str = "raise",
                align: str = "stamps", offsets: dict[str, float] | None = None,
                protocol: str = "") -> tuple[Recording, ImportReport]:
    """Read a ROS 1 (``.bag``) or ROS 2 (bag directory) recording with ``rosbags``' AnyReader.

    Args:
        path: a ``.bag`` file (ROS 1) or a rosbag2 directory (sqlite3 or mcap).
        topics: role -> topic, e.g. ``{"force": "/ft/wrench", "position": "/tool/pose",
            "joint_angles": "/joint_states", "emg": "/emg"}``. Message types per role:
            ``force``: geometry_msgs/WrenchStamped (``wrench.force``, N; ``wrench.torque`` goes to
            ``report.extra["torque"]``); ``position``: geometry_msgs/PoseStamped (``pose.position``, m;
            the quaternion x y z w goes to ``report.extra["orientation"]``); ``joint_angles``:
            sensor_msgs/JointState (``position``, rad, in the order of the first message's ``name``;
            joint names in ``report.streams["joint_angles"].channels``); ``emg``:
            std_msgs/Float32MultiArray (or Float64MultiArray), V; ``command``: geometry_msgs/Vector3Stamped,
            the commanded perturbation (m or N) -> ``Recording.command``; ``events``:
            geometry_msgs/Vector3Stamped, one message per perturbation onset (``header.stamp``) whose
            ``vector`` points along the signed perturbation direction (axis = its largest component)
            -> ``Recording.event_time/axis/sign``.
        clock: the role whose median rate sets the main clock (default: the fastest measured stream,
            not sEMG or command); ``fs`` (Hz) overrides the rate.
        stamps: ``"header"`` (default) uses ``header.stamp`` -- the acquisition time, free of transport
            and recording latency -- and falls back to the bag receive time for a stream whose stamps are
            all zero (noted in the report); ``"bag"`` always uses the receive time. MultiArray messages
            have no header, so sEMG always uses the receive time.
        emg_layout: ``"sample"``: one message is one sample of all channels (``data`` has C values).
            ``"block"``: one message is a block of samples, row-major ``(samples, channels)``; the channel
            count comes from ``layout.dim[1].size`` or ``emg_channels``; ``emg_fs`` (Hz) is required and
            the message stamp belongs to the block's ``emg_block_stamp`` (``"last"`` or ``"first"``)
            sample, the others spaced by ``1/emg_fs``.
        emg_clock: ``"own"`` (sEMG on its own uniform clock at its median rate or ``emg_fs``) or ``"main"``.
        gap_factor: a step longer than this many median periods is reported as a gap.
        on_nan: ``"raise"`` or ``"interpolate"``; missing: ``"raise"`` or ``"nan"`` (module docstring).
        align: ``"stamps"`` (default: all stamps on one clock) or ``"first"`` (shift each stream so
            its first stamp meets the clock stream's, for unsynchronized device clocks).
        offsets: known clock offsets, role or topic -> s that device's clock runs ahead (e.g.
            ``{"/emg": 0.05}``): subtracted from its stamps (``report.streams[...].correction``).
        protocol: stored as ``Recording.protocol`` (``"sin2"``, ``"pulses"`` or ``""``).

    Returns:
        ``(recording, report)``.

    Raises:
        FileNotFoundError: the path does not exist. ValueError: an unknown role, a topic not in the bag
        (the message lists the bag's topics and types), an empty stream, a truncated or corrupt bag
        (fewer messages than its index lists, or unreadable records), NaN values (unless
        ``on_nan="interpolate"``). TypeError: a topic of the wrong message type.
    """
    path = _check_exists(path)
    if stamps not in ("header", "bag"):
        raise ValueError(f"stamps must be 'header' or 'bag', got {stamps!r}.")
    if emg_layout not in ("sample", "block"):
        raise ValueError(f"emg_layout must be 'sample' or 'block', got {emg_layout!r}.")
    if emg_layout == "block" and emg_fs is None:
        raise ValueError("emg_layout='block' needs emg_fs (Hz), the rate inside a block.")
    if emg_block_stamp not in ("first", "last"):
        raise ValueError(f"emg_block_stamp must be 'first' or 'last', got {emg_block_stamp!r}.")
    unknown = [r for r in topics if r not in _MSGTYPES]
    if unknown:
        raise ValueError(f"unknown role(s) {unknown} in topics; expected some of {list(_MSGTYPES)}.")
    if len(set(topics.values())) != len(topics):
        raise ValueError(f"each role needs its own topic, got {topics}.")
    if clock is not None and (clock not in topics or clock == "events"):
        raise ValueError(f"clock {clock!r} is not among the requested stream roles {list(topics)}.")
    role_of = {topic: role for role, topic in topics.items()}
    corr: dict[str, float] = {}
    for k, d in (offsets or {}).items():
        role = k if k in topics else role_of.get(k)
        if role is None:
            raise ValueError(f"offsets: {k!r} is neither a requested role nor topic ({topics}).")
        if not isinstance(d, (int, float)) or not math.isfinite(d):
            raise ValueError(f"offsets[{k!r}] must be a finite number of seconds, got {d!r}.")
        corr[role] = float(d)
    notes = []
    reader = _open_bag(path, topics)
    try:
        available = {c.topic: _norm_type(c.msgtype) for c in reader.connections}
        conns = {}
        for role, topic in topics.items():
            if topic not in available:
                listing = ", ".join(f"{t} ({m})" for t, m in sorted(available.items()))
                raise ValueError(f"{path}: topic {topic!r} (for {role}, expected "
                                 f"{' or '.join(_MSGTYPES[role])}) is not in the bag; available: {listing}.")
            if available[topic] not in _MSGTYPES[role]:
                raise TypeError(f"{path}: topic {topic!r} has type {available[topic]}, but {role} needs "
                                f"{' or '.join(_MSGTYPES[role])}.")
            conns[role] = [c for c in reader.connections if c.topic == topic]
        raw: dict[str, dict] = {r: {"bag": [], "head": [], "v": [], "extra": [], "names": None} for r in topics}
        allc = [c for cs in conns.values() for c in cs]
        current = None
        try:
            for conn, tbag, data in reader.messages(connections=allc):
                current = conn.topic
                role = role_of[conn.topic]
                msg = reader.deserialize(data, conn.msgtype)
                d = raw[role]
                d["bag"].append(tbag)
                if role == "emg":
                    arr = np.asarray(msg.data, np.float64)
                    if emg_layout == "sample":
                        d["v"].append(arr)
                    else:
                        dims = list(msg.layout.dim)
                        nch = emg_channels or (int(dims[1].size) if len(dims) >= 2 else None)
                        if nch is None:
                            raise ValueError(f"{path}: sEMG block on {topics['emg']!r} has no layout.dim[1]; "
                                             f"pass emg_channels.")
                        if arr.size % nch:
                            raise ValueError(f"{path}: sEMG block of {arr.size} values is not a multiple of "
                                             f"{nch} channels.")
                        d["v"].append(arr.reshape(-1, nch))
                    continue
                st = msg.header.stamp
                d["head"].append(int(st.sec) * 1_000_000_000 + int(st.nanosec))
                if role == "force":
                    f, m = msg.wrench.force, msg.wrench.torque
                    d["v"].append((f.x, f.y, f.z))
                    d["extra"].append((m.x, m.y, m.z))
                elif role == "position":
                    p, q = msg.pose.position, msg.pose.orientation
                    d["v"].append((p.x, p.y, p.z))
                    d["extra"].append((q.x, q.y, q.z, q.w))
                elif role in ("command", "events"):
                    v = msg.vector
                    d["v"].append((v.x, v.y, v.z))
                else:
                    names = list(msg.name)
                    if d["names"] is None:
                        d["names"] = names
                    pos = np.asarray(msg.position, np.float64)
                    if names and names != d["names"]:
                        idx = {n: i for i, n in enumerate(names)}
                        if set(idx) != set(d["names"]):
                            raise ValueError(f"{path}: joint names on {topics[role]!r} change between messages "
                                             f"({d['names']} vs {names}).")
                        pos = pos[[idx[n] for n in d["names"]]]
                    d["v"].append(pos)
        except (ValueError, TypeError):
            raise
        except Exception as err:  # a cut-off or corrupt record: struct, sqlite3, mcap, rosbags errors
            got = {r: len(d["bag"]) for r, d in raw.items()}
            raise ValueError(f"{path}: the bag is truncated or corrupt: reading topic {current!r} failed after "
                             f"{got} messages per role ({type(err).__name__}: {err}).") from err
        for role, cs in conns.items():
            listed = sum(int(c.msgcount) for c in cs)
            if listed and len(raw[role]["bag"]) < listed:
                raise ValueError(f"{path}: the bag is truncated: topic {topics[role]!r} (for {role}) lists "
                                 f"{listed} messages in its index but only {len(raw[role]['bag'])} could be read.")
    finally:
        reader.close()
    streams: dict[str, _Stream] = {}
    ns, kinds = {}, {}
    for role, d in raw.items():
        topic = topics[role]
        if not d["bag"]:
            raise ValueError(f"{path}: topic {topic!r} (for {role}, {available[topic]}) has no messages.")
        ns[role], kinds[role] = np.asarray(d["bag"], np.int64), "bag"
        if role != "emg" and stamps == "header":
            th = np.asarray(d["head"], np.int64)
            if np.all(th == 0):
                notes.append(f"{role} ({topic}): all header stamps are zero; used bag receive times.")
            else:
                ns[role], kinds[role] = th, "header"
    # Integer ns relative to the earliest stamp before going to float: epoch seconds in float64
    # resolve only ~0.2 us, which would bias the estimated rates.
    base = min(int(x.min()) for x in ns.values())
    events = None
    for role, d in raw.items():
        topic, kind = topics[role], kinds[role]
        tbag = ns[role] - base
        if role == "events":
            v = np.asarray(d["v"], np.float64)
            mag = np.abs(v)
            if np.any(mag.max(axis=1) == 0) or not np.all(np.isfinite(v)):
                i = int(np.argmax((mag.max(axis=1) == 0) | ~np.all(np.isfinite(v), axis=1)))
                raise ValueError(f"{path}: event message {i} on {topic!r} has no direction (vector "
                                 f"{v[i].tolist()}); expected the signed perturbation direction.")
            axis = np.argmax(mag, axis=1)
            sign = np.sign(v[np.arange(v.shape[0]), axis]).astype(np.int32)
            te = tbag.astype(np.float64) * 1e-9 - corr.get(role, 0.0)
            order = np.argsort(te, kind="stable")
            events = (te[order], axis[order], sign[order], topic)
            continue
        if role not in ("emg", "joint_angles"):
            v = np.asarray(d["v"], np.float64)
        elif role == "joint_angles":
            lens = {len(x) for x in d["v"]}
            if len(lens) != 1:
                raise ValueError(f"{path}: JointState messages on {topic!r} have varying lengths {sorted(lens)}.")
            v = np.asarray(d["v"], np.float64)
            if v.shape[1] == 0:
                raise ValueError(f"{path}: JointState messages on {topic!r} carry no positions.")
        else:
            if emg_layout == "sample":
                lens = {len(x) for x in d["v"]}
                if len(lens) != 1:
                    raise ValueError(f"{path}: sEMG messages on {topic!r} have varying channel counts "
                                     f"{sorted(lens)}; for blocks pass emg_layout='block'.")
                v = np.asarray(d["v"], np.float64)
            else:
                per = [len(x) for x in d["v"]]
                v = np.concatenate(d["v"], axis=0)
                # Per-sample stamps: block k's stamp marks its first or last sample.
                offs = np.concatenate([np.arange(m) - ((m - 1) if emg_block_stamp == "last" else 0)
                                       for m in per])
                tb = np.repeat(tbag.astype(np.float64) * 1e-9, per) + offs / float(emg_fs)
        t = tb if (role == "emg" and emg_layout == "block") else tbag.astype(np.float64) * 1e-9
        chans = list(raw[role]["names"] or []) if role == "joint_angles" else (
            ["x", "y", "z"] if role in ("force", "position", "command") else [f"emg{i + 1}" for i in range(v.shape[1])])
        streams[role] = _Stream(StreamInfo(name=role, source=topic, msgtype=available[topic], stamps=kind,
                                           channels=chans), t, v)
        if role == "force":
            streams["torque"] = _Stream(StreamInfo(name="torque", source=topic, msgtype=available[topic],
                                                   stamps=kind, channels=["mx", "my", "mz"]),
                                        t, np.asarray(d["extra"], np.float64))
        elif role == "position":
            streams["orientation"] = _Stream(StreamInfo(name="orientation", source=topic,
                                                        msgtype=available[topic], stamps=kind,
                                                        channels=["qx", "qy", "qz", "qw"]),
                                             t, np.asarray(d["extra"], np.float64))
    extra_of = {"force": "torque", "position": "orientation"}
    stream_offsets = {}
    for role, d in corr.items():
        if role == "events":
            continue
        stream_offsets[role] = d
        if role in extra_of:
            stream_offsets[extra_of[role]] = d
    return _assemble(streams, source=str(path), clock=clock, fs=fs, emg_clock=emg_clock, emg_fs=emg_fs,
                     gap_factor=gap_factor, on_nan=on_nan, missing=missing, align=align, notes=notes,
                     t_base=base * 1e-9, offsets=stream_offsets, events=events, protocol=protocol)


# --------------------------------------------------------------------------- C3D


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


# --------------------------------------------------------------------------- CSV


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


# --------------------------------------------------------------------------- events


def read_events(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Perturbation events from a CSV file: ``(onset s, axis 0/1/2, sign +-1)``.

    The header names the columns ``onset`` (or ``time``/``event_time``; ``[s]`` or ``[ms]`` unit
    suffix allowed), ``axis`` (``X``/``Y``/``Z`` or ``0``/``1``/``2``) and ``sign`` (``+1``/``-1``),
    in any order; other columns are ignored, so the per-window table ``jaxskill identify`` writes
    reads back too. Onsets are on the source's clock (bag stamps in epoch s, file time for C3D/CSV).
    """
    path = _check_exists(path)
    with open(path, newline="") as fh:
        rows = [r for r in csv.reader(fh) if any(x.strip() for x in r)]
    if len(rows) < 2:
        raise ValueError(f"{path}: an events file needs a header row and at least one event row.")
    head = [h.split("[")[0].strip().lower() for h in rows[0]]
    unit = {h.split("[")[0].strip().lower(): h.split("[")[1].rstrip("] ").strip() for h in rows[0] if "[" in h}

    def find(*names):
        for n in names:
            if n in head:
                return head.index(n), n
        raise ValueError(f"{path}: no {names[0]!r} column in the events file; expected columns onset [s], "
                         f"axis (X/Y/Z or 0/1/2), sign (+1/-1), got {rows[0]}.")

    (it, tname), (ia, _), (isg, _) = find("onset", "time", "event_time"), find("axis"), find("sign")
    scale = {"s": 1.0, "ms": 1e-3, "": 1.0}.get(unit.get(tname, ""))
    if scale is None:
        raise ValueError(f"{path}: unknown time unit {unit[tname]!r} of column {tname!r}; expected s or ms.")
    t, a, sg = [], [], []
    for j, r in enumerate(rows[1:], start=1):
        try:
            t.append(float(r[it]) * scale)
            ax = r[ia].strip().upper()
            a.append("XYZ".index(ax) if ax in ("X", "Y", "Z") else int(ax))
            sg.append(int(float(r[isg])))
        except (ValueError, IndexError) as err:
            raise ValueError(f"{path}: event row {j} ({r}) is not 'onset, axis, sign' ({err}).") from None
        if a[-1] not in (0, 1, 2) or sg[-1] not in (-1, 1):
            raise ValueError(f"{path}: event row {j}: axis must be X/Y/Z (0/1/2) and sign +-1, got {r}.")
    return np.asarray(t, np.float64), np.asarray(a, np.int32), np.asarray(sg, np.int32)


def with_events(rec: Recording, report: ImportReport, onset, axis, sign, *, source: str = "events",
                protocol: str | None = None) -> Recording:
    """Attach perturbation events to an imported recording.

    ``onset`` ``(n,)`` s on the *source* clock (``report.t0`` is subtracted), ``axis`` 0/1/2, ``sign``
    +-1. Events outside the recording are left out and listed in ``report.events["dropped"]``; with
    none inside it raises. ``protocol`` replaces ``rec.protocol`` when given.
    """
    import equinox as eqx

    et = np.asarray(onset, np.float64) - report.t0
    t = np.asarray(rec.time, np.float64)
    inside = (et >= t[0]) & (et <= t[-1])
    if not inside.any():
        raise ValueError(f"{source}: none of the {et.size} event(s) lies in the recording {report.source} "
                         f"([0, {t[-1]:.6g}] s after t0 = {report.t0:.6f} s; first onsets relative to t0: "
                         f"{[round(float(x), 4) for x in et[:5]]}). Onsets must be on the source's clock.")
    report.events = {"source": str(source), "n": int(inside.sum()), "dropped": [float(x) for x in et[~inside]]}
    dtype = jnp.result_type(float)
    rec = eqx.tree_at(lambda r: (r.event_time, r.event_axis, r.event_sign), rec,
                      (jnp.asarray(et[inside], dtype), jnp.asarray(np.asarray(axis)[inside], jnp.int32),
                       jnp.asarray(np.asarray(sign)[inside], jnp.int32)), is_leaf=lambda x: x is None)
    if protocol is not None and protocol != rec.protocol:
        rec = Recording(**{f.name: getattr(rec, f.name) for f in dataclasses.fields(rec) if f.name != "protocol"},
                        protocol=protocol)
    return rec

