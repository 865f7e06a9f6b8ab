"""What several commands share: the import flags turned into :class:`jaxskill.io.ImportOptions` (``KEY=VALUE,...``
lists where ``+`` joins several sources, or a JSON object or file), the default output paths
(``RECORDING.identify`` or ``TRAJECTORY.dmp.npz`` beside the input, the whole input name but its last suffix;
``runs/<timestamp>``), and what counts as a command's own earlier output (:func:`own_recording`, :func:`own_dmp`)
for :func:`jaxskill.io.outputs.check_output`.
"""

from __future__ import annotations

from pathlib import Path


def _kv_list(text: str, what: str) -> dict:
    """``a=b,c=d+e`` (or a JSON object, or a .json file) -> dict; ``+`` joins several sources."""
    import json

    text = text.strip()
    if text.endswith(".json") and Path(text).exists():
        text = Path(text).read_text()
    if text.startswith("{"):
        try:
            d = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"--{what}: not a JSON object ({err}).") from None
        if not isinstance(d, dict):
            raise ValueError(f"--{what}: expected a JSON object, got {type(d).__name__}.")
        return d
    out = {}
    for item in [x for x in text.split(",") if x.strip()]:
        if "=" not in item:
            raise ValueError(f"--{what}: expected KEY=VALUE entries separated by commas, got {item!r}.")
        k, v = item.split("=", 1)
        k, v = k.strip(), v.strip()
        if not k or not v:
            raise ValueError(f"--{what}: empty key or value in {item!r}.")
        out[k] = [p.strip() for p in v.split("+")] if "+" in v else v
    return out


def _import_options(args):
    """The :class:`jaxskill.io.ImportOptions` of the import flags (see parser._IMPORT_HELP)."""
    import math

    from jaxskill import io

    offsets = {}
    for k, v in (_kv_list(args.offsets, "offsets") if args.offsets else {}).items():
        try:
            offsets[k] = float(v)
        except (TypeError, ValueError):
            offsets[k] = math.nan
        if not math.isfinite(offsets[k]):  # NaN would shift a clock to nowhere without an error
            raise ValueError(f"--offsets: expected a finite number of seconds for {k}, got {v!r}.")
    return io.ImportOptions(sources=_kv_list(args.map, "map") if args.map else None, offsets=offsets or None,
                            units=_kv_list(args.units, "units") if args.units else None, fs=args.fs,
                            on_nan=args.on_nan, protocol=getattr(args, "protocol", None) or "",
                            events=getattr(args, "events", None))


# Bytes per simulated sample, generously: the trial's fields, the integrator's states and the filters' buffers
# (float32). Sizes past half the machine's memory are refused before anything is allocated.
_SIM_BYTES_PER_SAMPLE = 4096


def _memory_bytes() -> float:
    import os

    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 16e9


def _check_outputs(args) -> None:
    """Refuse, before any work, what cannot succeed: a simulation too large for the memory, an output folder
    that is an existing file, an output file that is an existing folder."""
    if args.command == "simulate":
        n = args.duration * args.fs
        need, have = n * _SIM_BYTES_PER_SAMPLE, _memory_bytes() / 2
        if need > have:
            raise ValueError(f"--duration/--fs: {args.duration:g} s at {args.fs:g} Hz is {n:.3g} samples, about "
                             f"{need / 1e9:.3g} GB to simulate; expected at most {have / 1e9:.3g} GB (half this "
                             f"machine's memory).")
        if n < 2:
            raise ValueError(f"--duration/--fs: expected at least 2 samples, got {args.duration:g} s at "
                             f"{args.fs:g} Hz.")
        import math

        for flag, text, positive in (("--bag-rates", args.bag_rates, True), ("--bag-offsets", args.bag_offsets, False)):
            for k, v in (_kv_list(text, flag[2:]) if text else {}).items():
                try:
                    x = float(v)
                except (TypeError, ValueError):
                    x = math.nan
                if not math.isfinite(x) or (positive and not x > 0):
                    raise ValueError(f"{flag}: expected a finite number{' > 0 (Hz)' if positive else ' (s)'} for "
                                     f"{k}, got {v!r}.")
    folder = {"identify": "out", "train-pinn": "out", "pipeline": "out", "tune": "out", "experiments": "out"}
    file = {"simulate": ("out", "bag"), "fit-dmp": ("out",)}
    name = folder.get(args.command)
    if name and getattr(args, name, None) and Path(getattr(args, name)).exists() \
            and not Path(getattr(args, name)).is_dir():
        flag = "OUT" if args.command == "train-pinn" else "--out"
        raise ValueError(f"{flag} {getattr(args, name)}: expected a folder, got an existing file.")
    for name in file.get(args.command, ()):
        value = getattr(args, name, None)
        if name == "out" and value and Path(value).is_dir():
            flag = "OUT" if args.command == "simulate" else "--out"
            raise ValueError(f"{flag} {value}: expected a file, got an existing folder.")
        if name == "bag" and value and Path(value).exists() and not Path(value).is_dir():
            raise ValueError(f"--bag {value}: expected a folder, got an existing file.")


def _default_out(path, tag):
    """``trial.v1.npz`` -> ``trial.v1<tag>`` (only the last suffix goes, so ``trial.v1.npz`` and ``trial.v2.csv``
    never share an output); a bag's .db3/.mcap file stands for its folder."""
    path = Path(path)
    base = path.parent if path.is_file() and path.suffix.lower() in (".mcap", ".db3") else path
    return base.with_name(base.stem + tag) if base.suffix else base.with_name(base.name + tag)


def _loads(load, path) -> bool:
    try:
        load(path)
    except (ValueError, TypeError, KeyError, OSError):
        return False
    return True


def own_recording(path: Path) -> bool:
    """``path`` is a recording jaxskill wrote (.npz with its ``__meta__``, or a .csv set with its JSON side file
    in the jaxskill format): one ``simulate`` may replace under --force."""
    import json

    from jaxskill import io

    if not path.is_file():
        return False
    if path.suffix.lower() == ".csv":
        try:
            side = json.loads(path.with_suffix(".json").read_text())
        except (OSError, ValueError):
            return False
        return isinstance(side, dict) and side.get("format") == "jaxskill.recording/1" and _loads(io.load_csv, path)
    return _loads(io.load_npz, path)


def own_dmp(path: Path) -> bool:
    """``path`` is a DMP model file (it loads with :func:`jaxskill.dmp.load`)."""
    from jaxskill import dmp

    return path.is_file() and _loads(dmp.load, path)


def own_run(kind: str, *legacy: str):
    """Recognise a run folder: its marker of ``kind``, or (written before markers) any of the ``legacy`` files."""
    from jaxskill.io.outputs import is_own_dir

    return lambda p: p.is_dir() and (is_own_dir(p, kind) or any((p / f).exists() for f in legacy))


def _timestamped_out(out):
    import time

    return Path(out) if out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
