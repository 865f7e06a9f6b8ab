"""The commands that run whole jobs: ``pipeline`` (:mod:`jaxskill.pipeline` end to end), and ``experiments`` and
``bench``, which run the scripts in ``experiments/`` and ``benchmarks/`` one after another (``experiments`` also
writes summary.md and summary.json from their results.json). Those folders exist only in a source checkout: they
are looked for in the parent of the package directory, and only where it holds ``pyproject.toml``; from an
installed wheel both commands exit 2 saying so. ``pipeline`` and ``experiments`` write their folder beside its
final place and rename it in at the end; an existing folder is replaced only if it is their own earlier output and
--force is given.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .common import _timestamped_out, own_run


def _pipeline(args) -> int:
    from jaxskill import io, pipeline

    out = io.check_output(_timestamped_out(args.out), kind="pipeline", force=args.force, own=own_run("pipeline"),
                          what="--out")
    print(f"jaxskill pipeline: seed {args.seed}, generalization band {args.band:g} lb"
          f"{', quick sizes' if args.quick else ''} -> {out}", flush=True)
    with io.staged_dir(out, "pipeline") as new:
        res = pipeline.run(new, seed=args.seed, band_lb=args.band, quick=args.quick)
    print("\n".join(pipeline.summary_lines(res)))
    print(f"report: {out / 'report.html'} (and report.md); results: {out / 'results.json'}")
    return 0


# the source checkout this package runs from: the folder above the package directory (see _checkout)
_ROOT = Path(__file__).resolve().parents[2]
_COMMAND = {"experiments": "experiments", "benchmarks": "bench"}


def _checkout(folder) -> Path:
    """``folder`` (``experiments`` or ``benchmarks``) of the source checkout: ``_ROOT / folder`` where ``_ROOT``
    holds ``pyproject.toml`` and that folder. An installed package has neither: a FileNotFoundError saying so."""
    d = _ROOT / folder
    if not ((_ROOT / "pyproject.toml").is_file() and d.is_dir()):
        raise FileNotFoundError(f"'jaxskill {_COMMAND[folder]}' runs the scripts in {folder}/ of a source checkout "
                                f"(git clone the jaxskill repository and run it there); this installation has none.")
    return d


def _scripts(folder, only):
    d = _checkout(folder)
    found = sorted(p for p in d.glob("*.py") if not p.name.startswith("_"))
    if not found:
        raise FileNotFoundError(f"no {folder}/*.py scripts found under {_ROOT} (run from a source checkout).")
    if only:
        names = {p.stem: p for p in found}
        bad = [n for n in only if n not in names]
        if bad:
            raise ValueError(f"unknown {folder} script(s) {bad}; available: {sorted(names)}.")
        found = [names[n] for n in only]
    return found


def _run_script(cmd) -> tuple[int, float]:
    import os
    import subprocess
    import time

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, cwd=_ROOT, env=env)
    return rc, time.perf_counter() - t0


def _leaves(d, prefix=""):
    """Numeric scalar leaves of a results dict, depth-first (for the summary table)."""
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            yield f"{prefix}{k}", v


def _experiments(args) -> int:
    from jaxskill import io

    out = Path(args.out).resolve()  # the scripts run from the checkout: the output stays where the user asked
    io.check_output(out, kind="experiments", force=args.force, own=own_run("experiments"), what="--out")
    scripts = _scripts("experiments", args.only)
    with io.staged_dir(out, "experiments") as new:
        rows, table = _run_experiments(args, scripts, new, out)
    print(table)
    print(f"wrote {out / 'summary.md'} and {out / 'summary.json'}")
    return 0 if all(r["rc"] == 0 for r in rows) else 1


def _run_experiments(args, scripts, new: Path, out: Path) -> tuple[list[dict], str]:
    """Run ``scripts`` with ``--out new/<name>`` and write the summary there: (rows, table), naming the files
    where they will be once ``new`` is renamed to ``out``."""
    import json

    from jaxskill import io

    rows = []
    for script in scripts:
        dest = new / script.stem
        cmd = [sys.executable, str(script), "--out", str(dest)] + (["--quick"] if args.quick else [])
        print(f"== {script.stem}: {' '.join(cmd[1:])}", flush=True)
        rc, secs = _run_script(cmd)
        res_file = dest / "results.json"
        summary = {}
        if rc == 0 and res_file.exists():
            try:
                summary = dict(list(_leaves(json.loads(res_file.read_text())))[: args.fields])
            except (ValueError, AttributeError) as err:
                summary = {"unreadable results.json": str(err)}
        final = out / script.stem / "results.json"
        rows.append({"experiment": script.stem, "rc": rc, "seconds": round(secs, 1),
                     "results": str(final) if res_file.exists() else None, "summary": summary})
    lines = ["| experiment | status | wall s | results.json | first numeric results |", "|---|---|---|---|---|"]
    for r in rows:
        first = "; ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in r["summary"].items())
        status = "ok" if r["rc"] == 0 else f"failed (rc {r['rc']})"
        lines.append(f"| {r['experiment']} | {status} | "
                     f"{r['seconds']:.0f} | {r['results'] or '-'} | {first} |")
    table = "\n".join(lines)
    io.atomic_write(new / "summary.md", lambda tmp: Path(tmp).write_text(table + "\n"))
    io.atomic_write(new / "summary.json", lambda tmp: Path(tmp).write_text(json.dumps(rows, indent=2)))
    return rows, table


def _bench(args) -> int:
    rows = []
    extra = list(args.extra)[1:] if list(args.extra)[:1] == ["--"] else list(args.extra)
    for script in _scripts("benchmarks", args.only):
        print(f"== {script.stem} {' '.join(extra)}", flush=True)
        rc, secs = _run_script([sys.executable, str(script)] + extra)
        rows.append((script.stem, rc, secs))
    print(f"{'benchmark':<18}{'status':>10}{'wall s':>8}")
    for name, rc, secs in rows:
        status = "ok" if rc == 0 else f"rc {rc}"
        print(f"{name:<18}{status:>10}{secs:>8.0f}")
    return 0 if all(rc == 0 for _, rc, _ in rows) else 1
