"""The options every importer shares, in one frozen, validated :class:`ImportOptions`."""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from typing import Literal, get_args

from .recording import UNITS

__all__ = ["ImportOptions", "UNIT_ROLES"]

OnNan = Literal["raise", "interpolate"]
Missing = Literal["raise", "nan"]
EmgClock = Literal["own", "main"]
Align = Literal["stamps", "first"]
Stamps = Literal["header", "bag"]
EmgLayout = Literal["sample", "block"]
BlockStamp = Literal["first", "last"]
Protocol = Literal["", "sin2", "pulses"]

# The string options and the values each accepts (from the Literal types above: one source of truth).
_CHOICES = {"emg_clock": EmgClock, "align": Align, "on_nan": OnNan, "missing": Missing, "protocol": Protocol,
            "stamps": Stamps, "emg_layout": EmgLayout, "emg_block_stamp": BlockStamp}

# CSV-export role -> the quantity of its columns (the keys of ``ImportOptions.units``).
UNIT_ROLES = {"time": "time", "position": "length", "force": "force", "joint_angles": "angle", "emg": "voltage"}


@dataclasses.dataclass(frozen=True)
class ImportOptions:
    """How to import a recording: where its streams come from and how they go onto one clock.

    :func:`jaxskill.io.load` reads every field; :func:`~jaxskill.io.from_rosbag`,
    :func:`~jaxskill.io.from_c3d` and :func:`~jaxskill.io.from_csv` take one too (a field that does not
    apply to a format is ignored). Validated on construction: a bad value raises ValueError naming the
    field, what it expects and what it got. Frozen; change a field with ``dataclasses.replace``.

    Sources:
        sources: role -> where the stream comes from, read per format: a topic for bags
            (``{"force": "/ft", "position": "/tool_pose", "emg": "/emg", "events": "/perturbation/events"}``;
            None: the default topics, :func:`jaxskill.io.default_topics`); the endpoint marker and analog
            labels for C3D (``{"position": "hand", "force": ("Fx", "Fy", "Fz"), "emg": ("EMG1", "EMG2")}``);
            the column(s) of a CSV export (``{"time": "t", "force": ("Fx", "Fy", "Fz"), ...}``, any other
            role -> ``report.extra``). For a ``.csv`` file, giving sources makes it a CSV export rather
            than a jaxskill recording. A sequence of names is stored as a tuple; an empty mapping is None.
        events: a CSV file of perturbation events (:func:`jaxskill.io.read_events`: onset s on the source
            clock, axis, sign) that :func:`jaxskill.io.load` attaches (imported sources only).

    Clock:
        clock: the stream (role) whose median rate sets the main clock; None: the fastest measured
            stream other than sEMG and command (C3D: the markers).
        fs: the main clock rate in Hz, overriding ``clock``'s; for a CSV without a time column it also
            dates the rows (row i at i / fs).
        emg_clock: ``"own"`` (sEMG on its own uniform clock, so 2 kHz sEMG is not aliased by
            interpolation down to 200 Hz) or ``"main"``.
        emg_fs: the sEMG rate in Hz (default: its median rate); bags with ``emg_layout="block"`` need it.
        align: ``"stamps"`` (all stamps on one clock) or ``"first"`` (shift every stream so its first
            stamp meets the clock stream's: unsynchronized devices that started together).
        offsets: stream (role, or topic for bags) -> s that device's clock runs ahead; subtracted from
            its stamps before anything else (``report.streams[...].correction``).
        gap_factor: a step longer than this many median periods is reported as a gap (> 1).

    Bad data:
        on_nan: ``"raise"`` on NaN samples, or ``"interpolate"``: bridge them linearly and count them.
        missing: ``"raise"`` when ``position`` or ``force`` has no source, or ``"nan"``: fill with NaN.

    Units:
        units: CSV-export role (``time``, ``position``, ``force``, ``joint_angles``, ``emg``) -> the unit
            of its columns, from :data:`jaxskill.io.UNITS` (defaults s, m, N, rad, V).
        force_unit: the unit of C3D analog force channels (``"N"``, ``"kN"``, ``"mN"``).
        protocol: stored as ``Recording.protocol``: ``"sin2"`` (Zhang et al. 2025's sin^2 position
            perturbations), ``"pulses"`` (Srivastava 2025's force pulses) or ``""``.

    ROS bags:
        stamps: ``"header"`` (``header.stamp``, the acquisition time; a stream whose stamps are all
            zero falls back to receive times, noted in the report) or ``"bag"`` (receive times).
        emg_layout: ``"sample"`` (a message is one sample of all channels) or ``"block"`` (a message is
            a row-major ``(samples, channels)`` block; needs ``emg_fs``).
        emg_channels: channels per block when ``layout.dim[1]`` is not set.
        emg_block_stamp: the block sample a message stamp belongs to, ``"last"`` or ``"first"``.

    CSV exports:
        delimiter: one character (default: sniffed from the header: ``,``, ``;`` or tab).
        skiprows: preamble lines before the header row.
    """

    sources: Mapping[str, str | Sequence[str]] | None = None  # sequences are stored as tuples
    events: str | os.PathLike | None = None
    clock: str | None = None
    fs: float | None = None
    emg_clock: EmgClock = "own"
    emg_fs: float | None = None
    align: Align = "stamps"
    offsets: Mapping[str, float] | None = None
    gap_factor: float = 3.0
    on_nan: OnNan = "raise"
    missing: Missing = "raise"
    units: Mapping[str, str] | None = None
    force_unit: str = "N"
    protocol: Protocol = ""
    stamps: Stamps = "header"
    emg_layout: EmgLayout = "sample"
    emg_channels: int | None = None
    emg_block_stamp: BlockStamp = "last"
    delimiter: str | None = None
    skiprows: int = 0

    def __post_init__(self):
        for name, kind in _CHOICES.items():
            allowed = get_args(kind)
            if getattr(self, name) not in allowed:
                _fail(name, " or ".join(map(repr, allowed)), getattr(self, name))
        for name in ("fs", "emg_fs"):
            value = getattr(self, name)
            if value is not None:
                self._set(name, _positive(name, value))
        gap = self.gap_factor
        if not (_real(gap) and math.isfinite(gap) and gap > 1):
            _fail("gap_factor", "a finite number > 1 (median periods)", gap)
        self._set("gap_factor", float(gap))
        if self.emg_layout == "block" and self.emg_fs is None:
            raise ValueError("ImportOptions.emg_layout='block' needs emg_fs, the rate inside a block in Hz; "
                             "got emg_fs=None.")
        if self.emg_channels is not None and not (_integer(self.emg_channels) and self.emg_channels >= 1):
            _fail("emg_channels", "a channel count >= 1 or None", self.emg_channels)
        if not (_integer(self.skiprows) and self.skiprows >= 0):
            _fail("skiprows", "a line count >= 0", self.skiprows)
        if self.delimiter is not None and not (isinstance(self.delimiter, str) and len(self.delimiter) == 1):
            _fail("delimiter", "one character or None", self.delimiter)
        if self.clock is not None and not (isinstance(self.clock, str) and self.clock):
            _fail("clock", "a stream name or None", self.clock)
        if not isinstance(self.force_unit, str) or self.force_unit not in UNITS["force"]:
            _fail("force_unit", f"a force unit, one of {list(UNITS['force'])}", self.force_unit)
        if self.events is not None and not isinstance(self.events, (str, os.PathLike)):
            _fail("events", "the path of an events CSV file or None", self.events)
        self._set("sources", _sources(self.sources))
        self._set("offsets", _offsets(self.offsets))
        self._set("units", _units(self.units))

    def _set(self, name, value):
        object.__setattr__(self, name, value)  # normalizing a frozen field in __post_init__

    def replace(self, **changes) -> ImportOptions:
        """A copy with ``changes`` (field names) applied and validated; TypeError naming unknown fields."""
        if not changes:
            return self
        fields = [f.name for f in dataclasses.fields(self)]
        bad = sorted(k for k in changes if k not in fields)
        if bad:
            raise TypeError(f"unknown import option(s) {bad}; ImportOptions has {fields}.")
        return dataclasses.replace(self, **changes)


def _resolve(options: ImportOptions | None, overrides: dict) -> ImportOptions:
    """``options`` (default ``ImportOptions()``) with an importer's keyword ``overrides`` applied."""
    if options is None:
        options = ImportOptions()
    elif not isinstance(options, ImportOptions):
        raise TypeError(f"options must be an ImportOptions, got {type(options).__name__}.")
    return options.replace(**overrides)


def _fail(name: str, expected: str, got) -> None:
    raise ValueError(f"ImportOptions.{name} must be {expected}, got {got!r}.")


def _real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _integer(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _positive(name: str, value) -> float:
    if not (_real(value) and math.isfinite(value) and value > 0):
        _fail(name, "a positive rate in Hz or None", value)
    return float(value)


def _sources(sources) -> dict[str, str | tuple[str, ...]] | None:
    if sources is None:
        return None
    if not isinstance(sources, Mapping):
        _fail("sources", "a mapping role -> source name(s) or None", sources)
    out: dict[str, str | tuple[str, ...]] = {}
    for role, src in sources.items():
        if not (isinstance(role, str) and role):
            _fail("sources", "a mapping with role names (str) as keys", role)
        if isinstance(src, str) and src:
            out[role] = src
        elif isinstance(src, (list, tuple)) and src and all(isinstance(s, str) and s for s in src):
            out[role] = tuple(src)
        else:
            _fail(f"sources[{role!r}]", "a source name or a non-empty sequence of names", src)
    return out or None


def _offsets(offsets) -> dict[str, float] | None:
    if offsets is None:
        return None
    if not isinstance(offsets, Mapping):
        _fail("offsets", "a mapping stream -> seconds or None", offsets)
    for k, d in offsets.items():
        if not (_real(d) and math.isfinite(d)):
            _fail(f"offsets[{k!r}]", "a finite number of seconds", d)
    return {str(k): float(d) for k, d in offsets.items()} or None


def _units(units) -> dict[str, str] | None:
    if units is None:
        return None
    if not isinstance(units, Mapping):
        _fail("units", "a mapping role -> unit or None", units)
    for role, u in units.items():
        q = UNIT_ROLES.get(role)
        if q is None:
            raise ValueError(f"ImportOptions.units: unknown role {role!r}; expected some of {list(UNIT_ROLES)}.")
        if not isinstance(u, str) or u not in UNITS[q]:
            raise ValueError(f"ImportOptions.units[{role!r}] must be a {q} unit; known {q} units are "
                             f"{list(UNITS[q])}, got {u!r}.")
    return dict(units) or None
