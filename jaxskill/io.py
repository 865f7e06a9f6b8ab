"""Recordings on disk: the `Recording` container, `.npz` and CSV formats, atomic writes.

A :class:`Recording` holds one trial: the robot/hand clock with endpoint position and interaction
force, optional sEMG on its own clock, optional joint angles and commanded perturbation, the
perturbation events (onset time, axis, sign) and, for synthetic humans, the ground truth.
Loading validates everything (monotonic time, matching lengths, finite values, known units) and
converts to SI; every error names the field (and the file).

CSV layout: ``<stem>.csv`` has a header row of ``name [unit]`` columns on the main clock
(``time``, ``x y z``, ``fx fy fz``, optional ``q1..q5``, ``cmd_x cmd_y cmd_z``, ``activation``, and
``emg1..emgC`` when sEMG shares the clock); sEMG on its own clock goes to ``<stem>.emg.csv``
(``time``, ``emg1..``); events, ground truth and the protocol go to ``<stem>.json``.
"""

from __future__ import annotations

import csv
import json
import os
import re
import tempfile
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["Recording", "validate", "save_npz", "load_npz", "save_csv", "load_csv", "load",
           "atomic_write", "UNITS"]

# Accepted units per quantity and their factor to SI.
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "force": {"N": 1.0, "kN": 1e3, "mN": 1e-3},
    "voltage": {"V": 1.0, "mV": 1e-3, "uV": 1e-6},
    "angle": {"rad": 1.0, "deg": np.pi / 180},
    "ratio": {"1": 1.0, "%": 1e-2},
}

# Field -> (quantity, trailing shape with None for "any").
_FIELDS = {
    "time": ("time", ()),
    "position": ("length", (3,)),
    "force": ("force", (3,)),
    "emg": ("voltage", (None,)),
    "emg_time": ("time", ()),
    "joint_angles": ("angle", (None,)),
    "command": (None, (3,)),
    "activation": ("ratio", ()),
    "event_time": ("time", ()),
}


class Recording(eqx.Module):
    """One trial on a common clock (SI units throughout).

    Attributes:
        time: ``(T,)`` s, strictly increasing and uniformly sampled.
        position: ``(T, 3)`` endpoint position, m.
        force: ``(T, 3)`` interaction force on the hand, N.
        fs: the main clock's sample rate, Hz (static, so kernels can jit over a recording).
        emg: ``(Te, C)`` raw sEMG, V, or None.
        emg_time: ``(Te,)`` s, the sEMG clock (None: same as ``time``).
        joint_angles: ``(T, J)`` rad, or None.
        command: ``(T, 3)`` commanded perturbation (m for position, N for force protocols), or None.
        activation: ``(T,)`` true co-contraction level (synthetic subjects), or None.
        event_time: ``(n,)`` perturbation onsets, s; ``event_axis`` ``(n,)`` 0/1/2 for X/Y/Z;
            ``event_sign`` ``(n,)`` +-1. None when not known.
        truth_M, truth_B, truth_K: ``(3, 3)`` ground-truth endpoint impedance, or None.
        emg_fs: the sEMG rate in Hz when it has its own clock (static).
        protocol: ``"sin2"``, ``"pulses"`` or ``""`` (static).
    """

    time: Float[Array, " T"]
    position: Float[Array, "T 3"]
    force: Float[Array, "T 3"]
    fs: float = eqx.field(static=True)
    emg: Float[Array, "Te C"] | None = None
    emg_time: Float[Array, " Te"] | None = None
    joint_angles: Float[Array, "T J"] | None = None
    command: Float[Array, "T 3"] | None = None
    activation: Float[Array, " T"] | None = None
    event_time: Float[Array, " n"] | None = None
    event_axis: Array | None = None
    event_sign: Array | None = None
    truth_M: Float[Array, "3 3"] | None = None
    truth_B: Float[Array, "3 3"] | None = None
    truth_K: Float[Array, "3 3"] | None = None
    emg_fs: float | None = eqx.field(static=True, default=None)
    protocol: str = eqx.field(static=True, default="")

    @property
    def emg_rate(self) -> float:
        """sEMG sample rate in Hz (the main rate when sEMG shares the clock)."""
        return self.fs if self.emg_fs is None else self.emg_fs

    @property
    def has_truth(self) -> bool:
        return self.truth_K is not None


def validate(rec: Recording, *, source: str = "recording") -> Recording:
    """Check a recording (concrete arrays) and return it; raise ValueError naming the field.

    Checks: 1-D strictly increasing finite time; each field's length matches its clock and its
    trailing shape; finite values; events inside the recording with axis in {0, 1, 2} and sign +-1.
    """
    where = f"{source}: "
    t = np.asarray(rec.time)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"{where}field 'time' must be 1-D with at least 2 samples, got shape {t.shape}.")
    _finite(where, "time", t)
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise ValueError(
            f"{where}field 'time' must be strictly increasing; sample {i + 1} ({t[i + 1]!r} s) does "
            f"not follow sample {i} ({t[i]!r} s)."
        )
    _check_uniform(where, "time", t, rec.fs)
    n = t.size
    for name in ("position", "force", "joint_angles", "command", "activation"):
        arr = getattr(rec, name)
        if arr is None:
            continue
        _check_field(where, name, np.asarray(arr), n, "time")
    if rec.emg is not None:
        if rec.emg_time is None:
            _check_field(where, "emg", np.asarray(rec.emg), n, "time")
        else:
            te = np.asarray(rec.emg_time)
            if te.ndim != 1 or te.size < 2 or np.any(np.diff(te) <= 0):
                raise ValueError(f"{where}field 'emg_time' must be 1-D and strictly increasing.")
            _finite(where, "emg_time", te)
            _check_uniform(where, "emg_time", te, rec.emg_rate)
            _check_field(where, "emg", np.asarray(rec.emg), te.size, "emg_time")
    elif rec.emg_time is not None:
        raise ValueError(f"{where}field 'emg_time' is given but 'emg' is missing.")
    if rec.event_time is not None:
        et = np.asarray(rec.event_time)
        ea = np.asarray(rec.event_axis) if rec.event_axis is not None else None
        es = np.asarray(rec.event_sign) if rec.event_sign is not None else None
        if ea is None or es is None or ea.shape != et.shape or es.shape != et.shape:
            raise ValueError(f"{where}fields 'event_time', 'event_axis', 'event_sign' must all be given "
                             f"with one shape; got {et.shape}, "
                             f"{None if ea is None else ea.shape}, {None if es is None else es.shape}.")
        _finite(where, "event_time", et)
        if np.any((et < t[0]) | (et > t[-1])):
            raise ValueError(f"{where}field 'event_time' has onsets outside [{t[0]}, {t[-1]}] s.")
        if not np.all(np.isin(ea, (0, 1, 2))):
            raise ValueError(f"{where}field 'event_axis' must hold 0, 1 or 2 (X, Y, Z), got {np.unique(ea)}.")
        if not np.all(np.isin(es, (-1, 1))):
            raise ValueError(f"{where}field 'event_sign' must hold +1 or -1, got {np.unique(es)}.")
    for name in ("truth_M", "truth_B", "truth_K"):
        arr = getattr(rec, name)
        if arr is not None:
            arr = np.asarray(arr)
            if arr.shape != (3, 3):
                raise ValueError(f"{where}field '{name}' must have shape (3, 3), got {arr.shape}.")
            _finite(where, name, arr)
    return rec


def _check_uniform(where: str, name: str, t: np.ndarray, fs) -> None:
    if fs is None or not np.isfinite(fs) or fs <= 0:
        raise ValueError(f"{where}the sample rate for '{name}' must be positive, got {fs!r}.")
    dev = np.max(np.abs(np.diff(t) * fs - 1.0))
    if dev > 0.01:  # 1 % of a step: float32 time stamps of long recordings round to ~0.2 %
        raise ValueError(
            f"{where}field '{name}' is not uniformly sampled at {fs} Hz (a step deviates by "
            f"{dev:.1%}); put it on a uniform clock first, e.g. with jaxskill.signals.interpolate."
        )


def _finite(where: str, name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{where}field '{name}' has a non-finite value (NaN or inf) at index {tuple(bad)}.")


def _check_field(where: str, name: str, arr: np.ndarray, n: int, clock: str) -> None:
    trailing = _FIELDS[name][1]
    if arr.ndim != 1 + len(trailing) or arr.shape[0] != n:
        raise ValueError(
            f"{where}field '{name}' must have {n} samples to match '{clock}' and "
            f"{1 + len(trailing)} dimension(s), got shape {arr.shape}."
        )
    for got, want in zip(arr.shape[1:], trailing):
        if want is not None and got != want:
            raise ValueError(f"{where}field '{name}' must have trailing shape {trailing}, got {arr.shape}.")
    _finite(where, name, arr)


# --------------------------------------------------------------------------- atomic writes


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Write through ``write(tmp_path)`` to a temporary file beside ``path``, then rename over it. The file
    gets the permissions a plain ``open`` would give (``0o666`` less the umask), not mkstemp's ``0o600``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        write(tmp)
        if os.path.isfile(tmp):
            os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


# --------------------------------------------------------------------------- npz


_ARRAY_FIELDS = ("time", "position", "force", "emg", "emg_time", "joint_angles", "command", "activation",
                 "event_time", "event_axis", "event_sign", "truth_M", "truth_B", "truth_K")


def save_npz(rec: Recording, path: str | os.PathLike) -> Path:
    """Save a recording (SI units) to ``path`` (``.npz``), atomically."""
    validate(rec, source=str(path))
    arrays = {k: np.asarray(getattr(rec, k)) for k in _ARRAY_FIELDS if getattr(rec, k) is not None}
    units = {k: _si_unit(k) for k in arrays if _si_unit(k)}
    meta = json.dumps({"protocol": rec.protocol, "units": units, "format": "jaxskill.recording/1"})

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, __meta__=np.array(meta), **arrays)

    return atomic_write(path, write)


def _si_unit(field: str) -> str | None:
    if field not in _FIELDS or _FIELDS[field][0] is None:
        return None
    return next(iter(UNITS[_FIELDS[field][0]]))


def load_npz(path: str | os.PathLike) -> Recording:
    """Load and validate a ``.npz`` recording; units other than SI are converted."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"recording file not found: {path}")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as err:  # zip errors, truncated files
        raise ValueError(f"{path}: not a readable .npz recording ({err}).") from err
    with data:
        if "__meta__" not in data:
            raise ValueError(f"{path}: missing '__meta__' entry; not a jaxskill recording.")
        meta = json.loads(str(data["__meta__"]))
        fields = {}
        for k in data.files:
            if k == "__meta__":
                continue
            if k not in _ARRAY_FIELDS:
                raise ValueError(f"{path}: unknown field '{k}'; expected some of {list(_ARRAY_FIELDS)}.")
            fields[k] = np.asarray(data[k])
    for k, unit in meta.get("units", {}).items():
        if k in fields:
            fields[k] = fields[k] * _factor(path, k, unit)
    for required in ("time", "position", "force"):
        if required not in fields:
            raise ValueError(f"{path}: required field '{required}' is missing.")
    rec = _to_recording(fields, meta.get("protocol", ""))
    return validate(rec, source=str(path))


def _factor(path, field: str, unit: str) -> float:
    quantity = _FIELDS.get(field, (None,))[0]
    if quantity is None:
        return 1.0
    table = UNITS[quantity]
    if unit not in table:
        raise ValueError(f"{path}: field '{field}' has unit '{unit}'; known {quantity} units are {list(table)}.")
    return table[unit]


def _rate(t: np.ndarray) -> float:
    t = np.asarray(t, dtype=np.float64)
    return float((t.size - 1) / (t[-1] - t[0])) if t.size > 1 and t[-1] > t[0] else float("nan")


def _to_recording(fields: dict, protocol: str) -> Recording:
    conv = {"fs": _rate(np.asarray(fields["time"]))}
    if "emg_time" in fields:
        conv["emg_fs"] = _rate(np.asarray(fields["emg_time"]))
    for k, v in fields.items():
        if k in ("event_axis", "event_sign"):
            conv[k] = jnp.asarray(v.astype(np.int32))
        else:
            conv[k] = jnp.asarray(v, dtype=jnp.result_type(float))
    return Recording(**conv, protocol=protocol)


# --------------------------------------------------------------------------- CSV

_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[\s*([^\]]*)\s*\])?\s*$")


def _columns(rec: Recording, emg_on_main: bool):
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


def _write_csv(path: Path, cols) -> None:
    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([f"{name} [{unit}]" for name, unit, _ in cols])
            w.writerows(np.column_stack([c for _, _, c in cols]).tolist())

    atomic_write(path, write)


def save_csv(rec: Recording, path: str | os.PathLike) -> Path:
    """Save as ``<stem>.csv`` (+ ``<stem>.emg.csv`` for sEMG on its own clock, + ``<stem>.json``)."""
    path = Path(path)
    validate(rec, source=str(path))
    emg_on_main = rec.emg is not None and rec.emg_time is None
    side = {"protocol": rec.protocol, "format": "jaxskill.recording/1"}
    for k in ("event_time", "event_axis", "event_sign", "truth_M", "truth_B", "truth_K"):
        v = getattr(rec, k)
        if v is not None:
            side[k] = np.asarray(v).tolist()
    # Sidecars first, main file last, so a complete main file implies complete sidecars.
    if rec.emg is not None and not emg_on_main:
        cols = [("time", "s", np.asarray(rec.emg_time))] + [
            (f"emg{c + 1}", "V", np.asarray(rec.emg)[:, c]) for c in range(rec.emg.shape[1])
        ]
        _write_csv(path.with_suffix(".emg.csv"), cols)
    atomic_write(path.with_suffix(".json"), lambda tmp: Path(tmp).write_text(json.dumps(side)))
    _write_csv(path, _columns(rec, emg_on_main))
    return path


def _read_csv(path: Path) -> dict[str, tuple[str, np.ndarray]]:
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
    table = UNITS[quantity]
    if unit == "":
        raise ValueError(f"{path}: column '{name}' has no unit; write it as '{name} [{next(iter(table))}]'.")
    if unit not in table:
        raise ValueError(f"{path}: column '{name}' has unit '{unit}'; known {quantity} units are {list(table)}.")
    return values * table[unit]


def load_csv(path: str | os.PathLike) -> Recording:
    """Load and validate a CSV recording written by :func:`save_csv` (or laid out the same way)."""
    path = Path(path)
    cols = _read_csv(path)
    known = {"time", "x", "y", "z", "fx", "fy", "fz", "cmd_x", "cmd_y", "cmd_z", "activation"}
    for name in cols:
        if name not in known and not re.fullmatch(r"(q|emg)\d+", name):
            raise ValueError(f"{path}: unknown column '{name}'; expected {sorted(known)}, qN or emgN.")
    for req in ("time", "x", "y", "z", "fx", "fy", "fz"):
        if req not in cols:
            raise ValueError(f"{path}: required column '{req}' is missing.")
    side_path = path.with_suffix(".json")
    side = json.loads(side_path.read_text()) if side_path.exists() else {}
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
    emg_path = path.with_suffix(".emg.csv")
    if emg_path.exists():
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
    return validate(_to_recording(fields, protocol), source=str(path))


def load(path: str | os.PathLike) -> Recording:
    """Load a recording by extension: ``.npz`` or ``.csv``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return load_npz(path)
    if suffix == ".csv":
        return load_csv(path)
    raise ValueError(f"{path}: unknown recording format '{suffix}'; expected .npz or .csv.")
