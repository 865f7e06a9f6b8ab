"""Strong and weak scaling of the sharded entry points over 1, 2, 4, ... N devices (issue 10).

For each benchmark (``mjx``: the UR5 rollout; ``population``: perturbation simulation + identification;
``pinn``: the data-parallel TCN-PINN train step) and each device count k, one child process of
``benchmarks/gpu.py`` times one batch with k devices visible (``CUDA_VISIBLE_DEVICES=0..k-1`` on GPUs, k
emulated XLA:CPU devices with ``--cpu``), through the same :mod:`jaxskill.scale` code path as every other run:

* **strong scaling**: a fixed total batch B; speedup ``T_1 / T_k``, efficiency ``T_1 / (k T_k)``;
* **weak scaling**: a fixed batch b per device, total ``k b``; efficiency ``T_1 / T_k``.

``T`` is the median time of one call after warm-up (gpu.py's ``measure``). Writes ``DIR/scaling.json``
(after every point, so a killed run keeps what it measured), prints a Markdown table and draws
``DIR/devices.png`` (speedup and weak-scaling efficiency against the device count), or skips the plot where
matplotlib is missing (``--replot DIR`` draws it from the JSON).

With ``--cpu`` the devices are emulated on 2 cores, so the figures check the code path and the sharding
overheads, not the speed of more hardware: k devices share the same 2 cores.

    python benchmarks/scaling.py                     # every GPU the host has (none: as --cpu)
    python benchmarks/scaling.py --devices 4 --cpu --out runs/scaling_cpu
    python benchmarks/scaling.py --replot runs/scaling --out runs/scaling_plot
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import gpu  # noqa: E402  (the child measurements and their budget helpers)

BENCHES = ("mjx", "population", "pinn")
# (strong total batch, weak batch per device): on GPUs, and on emulated CPU devices
SIZES = {
    "mjx": ((16384, 4096), (256, 64)),
    "population": ((4096, 1024), (16, 4)),
    "pinn": ((4096, 1024), (256, 64)),
}


def device_counts(n: int) -> list[int]:
    """1, 2, 4, ... up to ``n``, and ``n`` itself."""
    counts, k = [], 1
    while k < n:
        counts.append(k)
        k *= 2
    return counts + [n]


def measure_point(args, bench, k, batch, limit, workdir):
    """One child of gpu.py: ``bench`` at ``batch`` with ``k`` devices; returns its row or a note."""
    side = "cpu" if args.cpu else "acc"
    cmd = [sys.executable, "-X", "faulthandler", str(ROOT / "benchmarks" / "gpu.py"), "--side", side,
           "--out", str(workdir), "--only", bench, "--batches", f"{bench}={batch}", "--time-limit", f"{limit:.0f}"]
    env = gpu._child_env(side)
    pin = None
    if args.cpu:
        cmd += ["--host-devices", str(k)]
        pin = set(sorted(os.sched_getaffinity(0))[: gpu.CPU_CORES])
    else:
        env["CUDA_VISIBLE_DEVICES"] = ",".join(str(i) for i in range(k))
    got, why = gpu.run_child(cmd, env, pin, Path(workdir) / f"{side}-part.json", limit + 30.0)
    status = f"stopped at its time limit ({limit:.0f} s)" if why == "timeout" else (why or "no rows")
    rows = (got or {}).get("rows", [])
    if got and rows:
        row = rows[0]
        row["n_devices"], row["device_kind"] = got["n_devices"], got["device_kind"]
        return row, None
    said = "; ".join((got or {}).get("notes", []) + list((got or {}).get("errors", {}).values()))
    return None, f"{bench} k={k} batch {batch}: no figure ({said or status})"


def efficiencies(points):
    """Add speedup / efficiency to each point against the same benchmark and mode at one device."""
    base = {(p["bench"], p["mode"]): p["median_s"] for p in points if p["devices"] == 1}
    for p in points:
        t1 = base.get((p["bench"], p["mode"]))
        if t1 is None:
            p["speedup"] = p["efficiency"] = None
        elif p["mode"] == "strong":
            p["speedup"] = t1 / p["median_s"]
            p["efficiency"] = p["speedup"] / p["devices"]
        else:
            p["speedup"] = p["devices"] * t1 / p["median_s"]  # throughput against one device
            p["efficiency"] = t1 / p["median_s"]
    return points


def table(points):
    lines = ["| benchmark | scaling | devices | total batch | median ms | throughput | speedup | efficiency |",
             "|---|---|---|---|---|---|---|---|"]
    for p in sorted(points, key=lambda p: (BENCHES.index(p["bench"]), p["mode"], p["devices"])):
        eff = "-" if p["efficiency"] is None else f"{100 * p['efficiency']:.0f} %"
        spd = "-" if p["speedup"] is None else f"{p['speedup']:.2f}x"
        lines.append(f"| {p['bench']} | {p['mode']} | {p['devices']} | {p['batch']} | {p['median_s'] * 1e3:.3g} | "
                     f"{p['throughput']:.3g} {p['unit']} | {spd} | {eff} |")
    return "\n".join(lines)


def plot(summary, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxskill import io

    points = summary["points"]
    counts = sorted({p["devices"] for p in points}) or [1]
    fig, (ax_s, ax_w) = plt.subplots(1, 2, figsize=(10, 4))
    for bench, marker in zip(BENCHES, "os^"):
        for ax, mode in ((ax_s, "strong"), (ax_w, "weak")):
            pts = sorted((p for p in points if p["bench"] == bench and p["mode"] == mode and p["speedup"]),
                         key=lambda p: p["devices"])
            if pts:
                y = [p["speedup"] if mode == "strong" else 100 * p["efficiency"] for p in pts]
                ax.plot([p["devices"] for p in pts], y, marker + "-", label=f"{bench} (batch "
                        f"{pts[0]['batch'] if mode == 'strong' else pts[0]['batch'] // pts[0]['devices']}"
                        f"{'' if mode == 'strong' else ' per device'})")
    ax_s.plot(counts, counts, "k:", label="ideal")
    ax_w.axhline(100, color="k", ls=":", label="ideal")
    ax_w.axhline(85, color="r", ls="--", lw=0.8, label="85 % target")
    ax_s.set(xlabel="devices", ylabel="speedup T1 / Tk", title="strong scaling (fixed total batch)")
    ax_w.set(xlabel="devices", ylabel="efficiency T1 / Tk (%)", title="weak scaling (fixed batch per device)")
    for ax in (ax_s, ax_w):
        ax.set_xticks(counts)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{summary['device_kind']} ({'emulated on 2 CPU cores' if summary['cpu'] else 'GPUs'}), "
                 f"commit {summary['commit']}", fontsize=9)
    fig.tight_layout()
    io.atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--devices", type=int, default=None,
                   help="largest device count (default: every GPU the host has; 4 with --cpu)")
    p.add_argument("--cpu", action="store_true", help="emulated XLA:CPU devices on 2 cores instead of GPUs")
    p.add_argument("--only", default=",".join(BENCHES), help=f"comma-separated subset of {','.join(BENCHES)}")
    p.add_argument("--modes", default="strong,weak", help="strong, weak or both (comma-separated)")
    p.add_argument("--batch", action="append", default=[], metavar="NAME=STRONG,WEAK",
                   help="the total batch of strong scaling and the per-device batch of weak scaling of one "
                        "benchmark (repeatable), e.g. mjx=16384,4096")
    p.add_argument("--out", default="runs/scaling", help="output folder")
    p.add_argument("--time-limit", type=float, default=540.0, help="seconds for the whole run")
    p.add_argument("--replot", default=None, metavar="DIR", help="only draw DIR/scaling.json's plot into --out")
    args = p.parse_args(argv)
    out = Path(args.out)
    if args.replot is not None:
        src = Path(args.replot) / "scaling.json"
        if not src.is_file():
            p.error(f"--replot: expected a folder holding scaling.json, got {args.replot!r}")
        out.mkdir(parents=True, exist_ok=True)
        plot(json.loads(src.read_text()), out / "devices.png")
        print(f"wrote {out / 'devices.png'}")
        return 0
    benches = [s.strip() for s in args.only.split(",") if s.strip()]
    modes = [s.strip() for s in args.modes.split(",") if s.strip()]
    if set(benches) - set(BENCHES) or not benches:
        p.error(f"--only: expected a subset of {list(BENCHES)}, got {args.only!r}")
    if set(modes) - {"strong", "weak"} or not modes:
        p.error(f"--modes: expected strong, weak or both, got {args.modes!r}")
    given = {}
    for item in args.batch:
        name, _, vals = item.partition("=")
        try:
            strong, weak = (int(v) for v in vals.split(","))
        except ValueError:
            p.error(f"--batch: expected NAME=STRONG,WEAK with two integers, got {item!r}")
        if name not in BENCHES or min(strong, weak) < 1:
            p.error(f"--batch: expected NAME in {list(BENCHES)} and batches >= 1, got {item!r}")
        given[name] = (strong, weak)
    if args.devices is not None and args.devices < 1:
        p.error(f"--devices must be >= 1, got {args.devices}")
    backend, count = ("cpu", 0) if args.cpu else gpu.accelerator()
    gpus = count if backend == "gpu" else 0
    if not args.cpu and gpus == 0:
        print("no GPU found: emulating the devices on 2 CPU cores (as --cpu)", flush=True)
        args.cpu = True
    n = args.devices if args.devices is not None else (4 if args.cpu else gpus)
    if args.time_limit <= 0:
        p.error(f"--time-limit must be positive, got {args.time_limit}")
    sizes = {b: given.get(b, SIZES[b][1 if args.cpu else 0]) for b in BENCHES}

    from jaxskill import io

    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    runs = [(b, m, k) for b in benches for m in modes for k in device_counts(n)]
    summary = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
               "commit": gpu._git_commit(), "cpu": args.cpu, "max_devices": n, "device_kind": None,
               "sizes": {b: sizes[b] for b in benches}, "points": [], "notes": []}
    print(f"{len(runs)} points: {', '.join(benches)} x {', '.join(modes)} x devices {device_counts(n)}", flush=True)
    for i, (bench, mode, k) in enumerate(runs):
        left = t_start + args.time_limit - 15.0 - time.perf_counter()
        # an even share of what is left, but enough for a compilation: the points run in order, so a
        # baseline (k = 1) is never skipped for a later point
        share = max(left / (len(runs) - i), min(left, gpu.MIN_SECONDS[bench] / 2))
        batch = sizes[bench][0] if mode == "strong" else sizes[bench][1] * k
        if left < gpu.MIN_SECONDS[bench] / 2:
            summary["notes"].append(f"{bench} {mode} k={k}: skipped ({left:.0f} s left for {len(runs) - i} points)")
            print(summary["notes"][-1], flush=True)
            continue
        print(f"[{i + 1}/{len(runs)}] {bench} {mode}: {k} device(s), total batch {batch}, {share:.0f} s", flush=True)
        row, note = measure_point(args, bench, k, batch, share, out)
        if row is None:  # then note says why
            summary["notes"].append(note)
            print(note, flush=True)
        else:
            if row["n_devices"] != k:  # e.g. CUDA_VISIBLE_DEVICES not honoured: the figure would mislead
                summary["notes"].append(f"{bench} k={k}: the child saw {row['n_devices']} devices; dropped")
                print(summary["notes"][-1], flush=True)
                continue
            summary["device_kind"] = row["device_kind"]
            summary["points"].append({"bench": bench, "mode": mode, "devices": k, "batch": batch,
                                      "unit": row["unit"], "median_s": row["median_s"],
                                      "compile_s": row["compile_s"], "throughput": row["throughput"],
                                      "times_s": row["times_s"]})
        efficiencies(summary["points"])
        text = json.dumps(summary, indent=1)
        io.atomic_write(out / "scaling.json", lambda tmp, text=text: Path(tmp).write_text(text))
    summary["table_markdown"] = table(summary["points"])
    summary["wall_s"] = time.perf_counter() - t_start
    io.atomic_write(out / "scaling.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=1)))
    print(f"\n{summary['device_kind']}, up to {n} device(s)" + (" emulated on 2 CPU cores" if args.cpu else ""))
    print(summary["table_markdown"])
    for note in summary["notes"]:
        print(f"note: {note}")
    weak = [p for p in summary["points"] if p["mode"] == "weak" and p["devices"] == n and p["efficiency"]]
    for p in weak:
        print(f"weak-scaling efficiency at {n} devices, {p['bench']}: {100 * p['efficiency']:.0f} % (target >= 85 %)")
    try:
        plot(summary, out / "devices.png")
        print(f"wrote {out / 'scaling.json'} and {out / 'devices.png'}")
    except ImportError as err:
        print(f"wrote {out / 'scaling.json'}; no plot ({err}): draw it with --replot {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
