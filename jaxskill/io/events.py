"""Perturbation events (onset, axis, sign): read them from a CSV file and attach them to a recording."""

from __future__ import annotations

import csv
import dataclasses

import jax.numpy as jnp
import numpy as np

from .clock import _check_exists
from .import_report import ImportReport
from .recording import Recording, to_device

__all__ = ["read_events", "with_events"]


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
            # compared as floats before any cast: int() would make an axis of 1.7 axis 1 and a sign of 0.5 zero
            a.append(float("XYZ".index(ax)) if ax in ("X", "Y", "Z") else float(ax))
            sg.append(float(r[isg]))
        except (ValueError, IndexError) as err:
            raise ValueError(f"{path}: event row {j} ({r}) is not 'onset, axis, sign' ({err}).") from None
        if not np.isfinite(t[-1]):
            raise ValueError(f"{path}: event row {j}: expected a finite onset, got {r[it]!r}.")
        if a[-1] not in (0.0, 1.0, 2.0) or sg[-1] not in (-1.0, 1.0):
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
    for name, v, allowed in (("axis", np.asarray(axis), (0, 1, 2)), ("sign", np.asarray(sign), (-1, 1))):
        # checked before the int32 cast: an axis of 1.7 must not become 1
        if v.shape != et.shape or not np.all(np.isin(v, allowed)):
            raise ValueError(f"{source}: event {name}s must be {allowed}, one per onset ({et.shape}), got "
                             f"{v.ravel()[:5].tolist()} of shape {v.shape}.")
    if not np.all(np.isfinite(et)):
        raise ValueError(f"{source}: event onsets must be finite, got {et[~np.isfinite(et)][:3].tolist()}.")
    t = np.asarray(rec.time, np.float64)
    inside = (et >= t[0]) & (et <= t[-1])
    if not inside.any():
        raise ValueError(f"{source}: none of the {et.size} event(s) lies in the recording {report.source} "
                         f"([0, {t[-1]:.6g}] s after t0 = {report.t0:.6f} s; first onsets relative to t0: "
                         f"{[round(float(x), 4) for x in et[:5]]}). Onsets must be on the source's clock.")
    report.events = {"source": str(source), "n": int(inside.sum()), "dropped": [float(x) for x in et[~inside]]}
    dtype = jnp.result_type(float)
    rec = eqx.tree_at(lambda r: (r.event_time, r.event_axis, r.event_sign), rec,
                      (to_device(et[inside], dtype), to_device(np.asarray(axis)[inside], np.int32),
                       to_device(np.asarray(sign)[inside], np.int32)), is_leaf=lambda x: x is None)
    if protocol is not None and protocol != rec.protocol:
        rec = Recording(**{f.name: getattr(rec, f.name) for f in dataclasses.fields(rec) if f.name != "protocol"},
                        protocol=protocol)
    return rec
