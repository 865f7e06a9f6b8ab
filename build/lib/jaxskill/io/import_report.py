"""The import report: what an importer found in each source stream and what it did about it."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["StreamInfo", "ImportReport"]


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
