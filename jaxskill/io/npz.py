"""The native ``.npz`` recording format: one compressed archive of the array fields (SI) plus a
``__meta__`` JSON entry (protocol, the unit of each field, ``"format": "jaxskill.recording/1"``)."""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .atomic import atomic_write
from .recording import _ARRAY_FIELDS, Recording, _factor, _si_unit, _to_recording, validate

__all__ = ["save_npz", "load_npz"]


def save_npz(rec: Recording, path: str | os.PathLike) -> Path:
    """Save a recording (SI units) to ``path`` (``.npz``), atomically."""
    validate(rec, source=str(path))
    arrays = {k: np.asarray(getattr(rec, k)) for k in _ARRAY_FIELDS if getattr(rec, k) is not None}
    units = {k: _si_unit(k) for k in arrays if _si_unit(k)}
    # time is stored from 0 (as the Recording holds it) and its absolute start in float64 beside it
    meta = json.dumps({"protocol": rec.protocol, "units": units, "format": "jaxskill.recording/1",
                       "t0": float(rec.t0)})

    def write(tmp):
        with open(tmp, "wb") as fh:
            # the keys are Recording field names; numpy's stub matches **arrays against allow_pickle
            np.savez_compressed(fh, __meta__=np.array(meta), **arrays)  # pyright: ignore[reportArgumentType]

    return atomic_write(path, write)


def load_npz(path: str | os.PathLike) -> Recording:
    """Load and validate a ``.npz`` recording; units other than SI are converted."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"recording file not found: {path}")
    # our own handle: numpy leaves the file open when a truncated zip fails to parse
    with open(path, "rb") as fh:
        _check_zip_header(path, fh)
        try:
            data = np.load(fh, allow_pickle=False)
        except Exception as err:  # zip errors, truncated files
            raise ValueError(f"{path}: not a readable .npz recording ({err}).") from err
        with data:
            if "__meta__" not in data:
                raise ValueError(f"{path}: missing '__meta__' entry; not a jaxskill recording.")
            try:  # members are read (and decompressed, CRC-checked) only here: a corrupt one fails here
                meta = json.loads(str(data["__meta__"]))
                fields = {k: np.asarray(data[k]) for k in data.files if k != "__meta__"}
            except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error) as err:
                raise ValueError(f"{path}: a corrupt or truncated .npz recording ({type(err).__name__}: "
                                 f"{err}).") from err
    if not isinstance(meta, dict) or not isinstance(meta.get("units", {}), dict):
        raise ValueError(f"{path}: '__meta__' must be a JSON object with a 'units' object, got "
                         f"{type(meta).__name__}.")
    unknown = [k for k in fields if k not in _ARRAY_FIELDS]
    if unknown:
        raise ValueError(f"{path}: unknown field '{unknown[0]}'; expected some of {list(_ARRAY_FIELDS)}.")
    t0 = meta.get("t0", 0.0)
    if isinstance(t0, bool) or not isinstance(t0, (int, float)) or not np.isfinite(t0):
        raise ValueError(f"{path}: '__meta__' field 't0' must be a finite number of seconds, got {t0!r}.")
    for k, unit in meta.get("units", {}).items():
        if k in fields:
            fields[k] = fields[k] * _factor(path, k, unit)
    for required in ("time", "position", "force"):
        if required not in fields:
            raise ValueError(f"{path}: required field '{required}' is missing.")
    rec = _to_recording(fields, str(meta.get("protocol", "")), t0=float(t0), source=str(path))
    return validate(rec, source=str(path))


def _check_zip_header(path, fh) -> None:
    """An .npz is a zip archive: anything else is refused here, since np.load would read it as a pickle and
    answer with advice on loading it unsafely."""
    head = fh.read(4)
    fh.seek(0)
    if head[:2] != b"PK":
        raise ValueError(f"{path}: not an .npz file (expected a zip archive, got {len(head)} bytes {head!r}...).")
