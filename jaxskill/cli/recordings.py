"""The recording commands: ``simulate`` (a synthetic perturbation trial of the built-in or a sampled human, as .npz
or .csv, and as a ROS 2 bag with ``--bag``) and ``identify`` (per-axis endpoint impedance of a recording, jaxskill
or imported: windows.csv, axes.csv, k_windows.png, fits.png and import.json, written only once all is computed,
into a temporary sibling folder renamed into place). Both refuse an output that is an input or is not their own
earlier output, and replace their own only under --force (:func:`jaxskill.io.outputs.check_output`).
"""

from __future__ import annotations

from pathlib import Path

from .common import _default_out, _import_options, _kv_list, own_recording


def _simulate(args) -> int:
    import jax
    import jax.numpy as jnp

    from jaxskill import io
    from jaxskill.io.csv_native import csv_set
    from jaxskill.synth import human, perturb, trials

    out = Path(args.out)
    csv_out = out.suffix.lower() == ".csv"
    io.check_output(out, kind="recording", force=args.force, own=own_recording,
                    members=csv_set(out)[1:] if csv_out else (), what="OUT")
    if args.bag:
        io.check_output(args.bag, kind="rosbag", force=args.force, what="--bag")
        if Path(args.bag).resolve() in (out.resolve(), *out.resolve().parents):
            raise ValueError(f"{args.bag}: --bag would hold OUT {out}; choose another folder.")
    key = jax.random.PRNGKey(args.seed)
    k_subj, k_sched, k_trial = jax.random.split(key, 3)
    arm = human.default_subject() if args.subject is None else jax.tree.map(
        lambda x: x[args.subject], human.sample_population(k_subj, args.subject + 1))
    if args.protocol == "sin2":
        sched = perturb.sin2_schedule(k_sched, args.duration, args.fs)
    else:
        sched = perturb.force_pulse_schedule(k_sched, args.duration, args.fs)
    bag_rates: dict[str, float] = {}  # filled (DEVICE_RATES at least) with --bag
    bag_offsets: dict[str, float] = {}
    if args.bag:
        from jaxskill.io import DEVICE_RATES

        bag_rates = {**DEVICE_RATES, **{k: float(v) for k, v in _kv_list(args.bag_rates or "", "bag-rates").items()}}
        bag_offsets = {k: float(v) for k, v in _kv_list(args.bag_offsets or "", "bag-offsets").items()}
    emg_fs = bag_rates["emg"] if bag_rates and bag_rates["emg"] != args.fs else None
    rec = trials.simulate_perturbation_trial(k_trial, arm, jnp.asarray(human.POSTURE_ZHANG2025),
                                             args.cocontraction, sched, emg_fs=emg_fs)
    if args.bag:
        from jaxskill.io import to_rosbag

        to_rosbag(rec, args.bag, rates=bag_rates, offsets=bag_offsets, overwrite=args.force)
        print(f"wrote ROS 2 bag {args.bag}: " + ", ".join(f"{k} {v:g} Hz" for k, v in bag_rates.items())
              + "".join(f"; {k} clock {v * 1e3:+g} ms" for k, v in bag_offsets.items()))
    (io.save_csv if csv_out else io.save_npz)(rec, out)
    assert rec.truth_K is not None  # a simulated trial carries its ground truth
    print(f"wrote {out} ({args.protocol}, {args.duration:g} s at {args.fs:g} Hz, co-contraction "
          f"{args.cocontraction:g}); true diag K = {[round(float(k), 1) for k in rec.truth_K.diagonal()]} N/m")
    return 0


def _report_json(rep) -> str:
    import json

    return json.dumps(rep.to_dict(), indent=1, default=float)


def _identify_figures(rec, res, win, protocol):
    """(per-window K figure, force vs fitted model figure)."""
    import numpy as np

    from jaxskill import plot

    plt = plot.pyplot()
    onset = np.asarray(rec.event_time)
    axis, ok = np.asarray(res.axis), np.asarray(res.accepted)
    k = np.asarray(res.fits.K)
    fig1, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for a, ax in enumerate(axes):
        sel = axis == a
        ax.plot(onset[sel & ok], k[sel & ok], "o", color=f"C{a}", label="accepted")
        ax.plot(onset[sel & ~ok], k[sel & ~ok], "x", color="0.5", label="rejected (QC)")
        if np.isfinite(float(res.K[a])):
            ax.axhline(float(res.K[a]), color=f"C{a}", lw=1, label=f"mean {float(res.K[a]):.0f} N/m")
        if rec.has_truth:
            ax.axhline(float(rec.truth_K[a, a]), color="k", ls="--", lw=1, label="true")
        ax.set_ylabel(f"K{'xyz'[a]} (N/m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_title(f"per-window stiffness ({protocol})")
    axes[-1].set_xlabel("onset (s)")
    fig2, axes = plt.subplots(1, 3, figsize=(10, 3), squeeze=False)
    t = np.arange(win.force.shape[1]) / win.fs
    for a, ax in enumerate(axes[0]):
        idx = np.flatnonzero((axis == a) & ok)
        ax.set_title(f"{'XYZ'[a]}: " + (f"window {idx[0]}" if idx.size else "no accepted window"), fontsize=9)
        if idx.size:
            i = int(idx[0])
            f = res.fits
            model = (float(f.M[i]) * np.asarray(win.acc[i]) + float(f.B[i]) * np.asarray(win.vel[i])
                     + float(f.K[i]) * np.asarray(win.disp[i]) + float(f.offset[i]))
            ax.plot(t, np.asarray(win.force[i]), "k", lw=2, alpha=0.5, label="measured")
            ax.plot(t, model, f"C{a}", label=f"M a + B v + K e (r2 {float(f.r2[i]):.3f})")
            ax.legend(fontsize=7)
        ax.set_xlabel("time after onset + guard (s)")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("force along the perturbation (N)")
    return fig1, fig2


def _identify(args) -> int:
    import csv
    import io as _io

    import numpy as np

    from jaxskill import identify, io, plot

    out = Path(args.out) if args.out else _default_out(args.recording, ".identify")
    io.check_output(out, kind="identify", inputs=[args.recording, args.events], force=args.force, what="--out")
    rec, rep = io.load_with_report(args.recording, _import_options(args))
    if rep is not None:
        print(rep.summary())
    protocol = args.protocol or rec.protocol
    if protocol not in identify.PROTOCOLS:
        raise ValueError(f"{args.recording}: no protocol recorded; pass --protocol sin2 or pulses.")
    if rec.event_time is None:
        raise ValueError(f"{args.recording}: no perturbation events; give an events topic (--map events=TOPIC, "
                         f"geometry_msgs/Vector3Stamped per onset) or --events FILE.")
    assert rec.event_sign is not None  # validate and the importers give event_time, _axis and _sign together
    res = identify.identify(rec, protocol=protocol, model=args.model, discard=args.discard)
    win = identify.perturbation_windows(rec, protocol=protocol, discard=args.discard)
    fits = res.fits

    def table(header, rows):
        buf = _io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
        return buf.getvalue()

    windows = table(["window", "onset [s]", "axis", "sign", "M [kg]", "B [N s/m]", "K [N/m]", "r2", "cond",
                     "accepted"],
                    [[i, float(rec.event_time[i]), "XYZ"[int(res.axis[i])], int(rec.event_sign[i]), float(fits.M[i]),
                      float(fits.B[i]), float(fits.K[i]), float(fits.r2[i]), float(fits.cond[i]), bool(res.accepted[i])]
                     for i in range(len(res.axis))])
    # a column per ground truth the recording holds (each of truth_M, truth_B, truth_K is optional on its own)
    truth = [(f"true {name}", m) for name, m in (("M [kg]", rec.truth_M), ("B [N s/m]", rec.truth_B),
                                                  ("K [N/m]", rec.truth_K)) if m is not None]
    n_win = np.bincount(np.asarray(res.axis), minlength=3)
    axes = table(["axis", "n accepted", "n windows", "M [kg]", "B [N s/m]", "K [N/m]"] + [h for h, _ in truth],
                 [["XYZ"[a], int(res.count[a]), int(n_win[a]), float(res.M[a]), float(res.B[a]), float(res.K[a])]
                  + [float(m[a, a]) for _, m in truth] for a in range(3)])
    fig_k, fig_fit = _identify_figures(rec, res, win, protocol)
    # Everything is computed: only now is anything written, into a sibling folder renamed into place at the end.
    written = ["windows.csv", "axes.csv", "k_windows.png", "fits.png"]
    try:
        with io.staged_dir(out, "identify") as new:
            (new / "windows.csv").write_text(windows)
            (new / "axes.csv").write_text(axes)
            plot.save(fig_k, new / "k_windows.png")
            plot.save(fig_fit, new / "fits.png")
            if rep is not None:
                (new / "import.json").write_text(_report_json(rep))
                written.append("import.json")
    finally:
        plot.pyplot().close(fig_k)
        plot.pyplot().close(fig_fit)
    print(f"{args.recording}: {protocol} protocol, model {args.model}, "
          f"{int(np.sum(res.accepted))}/{len(res.axis)} windows accepted")
    print(f"{'axis':>5} {'n':>4} {'M [kg]':>9} {'B [N s/m]':>10} {'K [N/m]':>9}" +
          (f" {'true K':>9}" if rec.has_truth else ""))
    for a in range(3):
        line = (f"{'XYZ'[a]:>5} {int(res.count[a]):>4} {float(res.M[a]):9.3f} {float(res.B[a]):10.2f} "
                f"{float(res.K[a]):9.1f}")
        if rec.truth_K is not None:  # rec.has_truth
            line += f" {float(rec.truth_K[a, a]):9.1f}"
        print(line)
    print(f"wrote {out}/: {', '.join(written)}")
    return 0
