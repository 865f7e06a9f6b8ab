"""The :class:`Recording` container, its validation and the units it accepts.

A :class:`Recording` holds one trial: the robot/hand clock with endpoint position and interaction
force, optional sEMG on its own clock, optional joint angles and commanded perturbation, the
perturbation events (onset time, axis, sign) and, for synthetic humans, the ground truth. Everything
is in SI units; :data:`UNITS` lists the units the file formats accept and their factor to SI.
:func:`validate` checks a recording and names the offending field (and the file) in its error.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["Recording", "validate", "UNITS"]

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
        t0: the absolute instant of ``time == 0`` on the source's clock, s (float64 on the host, static):
            ``time`` and the event onsets count from it, so that float32 keeps their resolution when the
            source's stamps are large (a clock started at 1000 s, UNIX epoch seconds ~1.7e9: float32 steps
            there are 6e-5 s and 128 s). Static, so a recording of another ``t0`` compiles its own programs;
            imported sources (bags, C3D, CSV exports) keep 0 here and give their start in ``ImportReport.t0``.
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
    t0: float = eqx.field(static=True, default=0.0)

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


# --------------------------------------------------------------------------- shared by the file formats

# Array fields in the order the formats write them.
_ARRAY_FIELDS = ("time", "position", "force", "emg", "emg_time", "joint_angles", "command", "activation",
                 "event_time", "event_axis", "event_sign", "truth_M", "truth_B", "truth_K")


def _si_unit(field: str) -> str | None:
    """The SI unit a field is stored in (``"m"``, ``"N"``, ...), None for unitless fields."""
    if field not in _FIELDS or _FIELDS[field][0] is None:
        return None
    return next(iter(UNITS[_FIELDS[field][0]]))


def _factor(path, field: str, unit: str) -> float:
    """The factor from ``unit`` to SI for ``field``; ValueError naming the file for an unknown unit."""
    quantity = _FIELDS.get(field, (None,))[0]
    if quantity is None:
        return 1.0
    table = UNITS[quantity]
    if unit not in table:
        raise ValueError(f"{path}: field '{field}' has unit '{unit}'; known {quantity} units are {list(table)}.")
    return table[unit]


def _rate(t: np.ndarray) -> float:
    """Mean sample rate (Hz) of a time axis ``(T,)`` s; NaN for fewer than 2 samples."""
    t = np.asarray(t, dtype=np.float64)
    return float((t.size - 1) / (t[-1] - t[0])) if t.size > 1 and t[-1] > t[0] else float("nan")


def _to_recording(fields: dict, protocol: str, *, t0: float = 0.0, source: str = "recording") -> Recording:
    """A Recording from SI numpy arrays by field name; the rates follow from the time axes.

    The clocks are shifted to start at 0 in float64 on the host, before the cast to JAX's float (float32): the
    first sample's time is added to ``t0``. Event axes and signs are checked to be integers before their cast,
    so that an axis of 1.7 is an error and not axis 1.
    """
    fields = dict(fields)
    t = np.asarray(fields["time"], np.float64)
    start = float(t[0]) if t.ndim == 1 and t.size and np.isfinite(t[0]) else 0.0
    for k in ("time", "emg_time", "event_time"):
        if k in fields:
            fields[k] = np.asarray(fields[k], np.float64) - start
    for k, allowed in (("event_axis", "0, 1 or 2 (X, Y, Z)"), ("event_sign", "+1 or -1")):
        if k in fields:
            v = np.asarray(fields[k])
            if v.dtype.kind not in "iub" and (v.dtype.kind != "f" or not np.all(np.isfinite(v))
                                              or not np.all(v == np.round(v))):
                bad = v.ravel()[:5].tolist() if v.dtype.kind == "f" else v.dtype
                raise ValueError(f"{source}: field '{k}' must hold the integers {allowed}, got {bad}.")
    conv: dict[str, Any] = {"fs": _rate(fields["time"])}
    if "emg_time" in fields:
        conv["emg_fs"] = _rate(fields["emg_time"])
    for k, v in fields.items():
        conv[k] = to_device(v, np.int32 if k in ("event_axis", "event_sign") else jnp.result_type(float))
    return Recording(**conv, protocol=protocol, t0=float(t0) + start)


def to_device(a, dtype) -> jax.Array:
    """Host data as a JAX array of ``dtype``, cast on the host: ``jnp.asarray(a, dtype)`` of a NumPy array of
    another dtype compiles a conversion program per shape, a matching one none."""
    a = np.asarray(a, dtype)
    return jnp.asarray(a, a.dtype)
