"""Zhang et al. 2025 end to end on a synthetic human: identification -> sEMG map -> demonstration -> DMP -> robot.

:func:`run` chains the library's pieces:

1. the perturbation experiment and endpoint-impedance identification
   (:func:`jaxskill.synth.protocols.zhang2025_protocol`: sin^2 perturbations at 10/30/50 % activation, B and K per
   axis by least squares);
2. the sEMG-to-stiffness map ``K = T_K S + K0`` fitted on those trials (eq. 8);
3. an elastic-band demonstration (:func:`jaxskill.synth.band.demonstration`): a noisy camera hand path and
   sEMG, turned into stiffness by the *identified* map;
4. one DMP of motion and stiffness (:func:`jaxskill.sim.band.learn_skill`);
5. reproduction on the UR5 in MJX with the 10 lb band (admittance, robot stiffness twice the human's);
6. generalization to a heavier band (default 20 lb) with the original, doubled (the paper's rule) and
   gradient-tuned (:mod:`jaxskill.tune`) stiffness profiles (:func:`jaxskill.sim.band.band_generalization`).

It writes ``OUT/report.md`` (tables and figures), ``OUT/results.json`` (atomically) and the figures, then
``OUT/report.html`` (:func:`html_report`: one self-contained page with the tables, the figures, stiffness
ellipsoids of the identified and true K and along the reproduction, and ``OUT/reproduction.gif``, the
10 lb reproduction rendered by :mod:`jaxskill.render`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Sizes", "SIZES", "run", "report_markdown", "PLOTS", "html_report", "HTML_PLOTS"]

PLOTS = {"emg_stiffness.png": "sEMG-to-stiffness map (Zhang et al. 2025 Fig. 7 analog)",
         "fig10_reproduction.png": "reproduction with the 10 lb band (Zhang et al. 2025 Fig. 10 analog)",
         "fig11_generalization.png": "generalization: original, doubled and tuned stiffness (Fig. 11 analog)",
         "tuning_loss.png": "tuning loss per Adam step"}
# the extra figures of report.html (report.md keeps PLOTS)
HTML_PLOTS = {"stiffness_identified.png": "endpoint stiffness ellipsoids: identified (per-axis K) vs the true 3x3 K "
                                          "at each activation level (Srivastava 2025 Fig. 2 style)",
              "stiffness_trajectory.png": "the robot's admittance stiffness ellipsoids along the 10 lb reproduction"}
ANIMATION = "reproduction.gif"


class Sizes(NamedTuple):
    """Problem sizes: identification trials per level and their length (s), band variations per task,
    tuning training variations and Adam steps."""

    n_trials: int
    duration: float
    n_test: int
    n_train: int
    steps: int


SIZES = {"default": Sizes(3, 30.0, 32, 8, 20), "quick": Sizes(1, 15.0, 8, 2, 4)}


def _progress(step, total, msg, t_start):
    print(f"[{step}/{total}] {msg} (t = {time.perf_counter() - t_start:.0f} s)", flush=True)


def run(out, *, seed: int = 0, band_lb: float = 20.0, quick: bool = False, sizes: Sizes | None = None,
        subject=None) -> dict:
    """Run the whole pipeline on ``subject`` (default: the built-in human) and write ``out``.

    Returns the results dict (also in ``OUT/results.json``).
    """
    from . import io, plot, tune
    from .sim import band
    from .synth import band as band_demo
    from .synth import human, protocols

    if not band_lb > 0:
        raise ValueError(f"--band must be a positive rating in pounds, got {band_lb!r}.")
    sizes = sizes or SIZES["quick" if quick else "default"]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    timings = {}
    total = 6
    arm = human.default_subject() if subject is None else subject
    key = jax.random.PRNGKey(seed)
    k_id, k_demo, k_var, k_gen = jax.random.split(key, 4)

    _progress(1, total, f"perturbation experiment + identification: 3 levels x {sizes.n_trials} trials x "
                        f"{sizes.duration:g} s (compiling + simulating)", t_start)
    t0 = time.perf_counter()
    res = jax.jit(lambda k: protocols.zhang2025_protocol(k, arm, n_trials=sizes.n_trials,
                                                         duration=sizes.duration))(k_id)
    res = jax.tree.map(np.asarray, res)
    timings["identification"] = time.perf_counter() - t0
    ok = np.isfinite(res.K)
    K = np.where(ok, res.K, 0).sum(1) / np.maximum(ok.sum(1), 1)
    B = np.where(ok, res.B, 0).sum(1) / np.maximum(ok.sum(1), 1)
    K[ok.sum(1) == 0] = np.nan
    B[ok.sum(1) == 0] = np.nan
    levels = [0.1, 0.3, 0.5]
    ident = {"levels": levels, "K": K.tolist(), "B": B.tolist(), "true_K": res.true_K.tolist(),
             "true_B": res.true_B.tolist(), "accepted_windows": res.count.sum(1).tolist(),
             "K_max_rel_error": float(np.nanmax(np.abs(K / res.true_K - 1))),
             "B_max_rel_error": float(np.nanmax(np.abs(B / res.true_B - 1)))}

    _progress(2, total, "sEMG-to-stiffness map K = T_K S + K0", t_start)
    emg = {"T_K": res.emg_map.T_K.tolist(), "K0": res.emg_map.K0.tolist(), "r2": res.emg_map.r2.tolist(),
           "true_T_K": res.true_T_K.tolist(), "true_K0": res.true_K0.tolist(), "S": res.S.mean(1).tolist()}
    plot.emg_stiffness(res, path=out / "emg_stiffness.png")

    _progress(3, total, "elastic-band demonstration (camera + sEMG, identified map) -> motion + stiffness DMP",
              t_start)
    t0 = time.perf_counter()
    geometry = band.BandGeometry()
    demo = band_demo.demonstration(k_demo, geometry, arm=arm, emg_map=res.emg_map)
    skill = band.learn_skill(demo)
    est, true = np.asarray(demo.stiffness[0]), np.asarray(demo.true_stiffness[0])
    emg["demo_stiffness_rmse_N_per_m"] = np.sqrt(np.mean((est - true) ** 2, axis=0)).tolist()
    emg["demo_stiffness_rel_rmse"] = float(np.sqrt(np.mean((est - true) ** 2)) / np.mean(true))
    # the same sEMG level through the true map: what the sEMG alone costs, without the identification
    s_level = (est - res.emg_map.K0) / res.emg_map.T_K
    via_true = s_level * res.true_T_K + res.true_K0
    emg["demo_stiffness_rel_rmse_true_map"] = float(np.sqrt(np.mean((via_true - true) ** 2)) / np.mean(true))
    skill_fit = {"dmp_position_rmse_mm": band.position_rmse_mm(skill, geometry),
                 "n_basis": int(skill.model.n_basis),
                 "duration_s": float(skill.model.tau), "demo_samples": int(demo.position.shape[1])}
    timings["demonstration_dmp"] = time.perf_counter() - t0

    _progress(4, total, f"reproduction in MJX, 10 lb band, {sizes.n_test} variations (compiling + simulating)",
              t_start)
    t0 = time.perf_counter()
    runner = band.BandRunner(skill, geometry)
    test = tune.sample_variations(k_var, sizes.n_test, geometry)
    repro, repro_run = runner.run(10.0, band.stiffness_trajectory(skill, band.ROBOT_GAIN), test)
    timings["reproduction"] = time.perf_counter() - t0

    _progress(5, total, f"generalization to the {band_lb:g} lb band: tuning ({sizes.steps} Adam steps x "
                        f"{sizes.n_train} variations), then original / doubled / tuned on {sizes.n_test}", t_start)
    t0 = time.perf_counter()
    rows, gen_runs, tuning = band.band_generalization(runner, k_gen, pounds=band_lb, n_train=sizes.n_train,
                                                 n_test=sizes.n_test, steps=sizes.steps)
    timings["generalization"] = time.perf_counter() - t0

    _progress(6, total, "figures, report.md, results.json", t_start)
    t = np.arange(skill.reference.shape[0]) * skill.dt
    demo_t = np.arange(demo.position.shape[1]) * demo.dt
    plot.admittance_tracking(t, skill.path, {"reproduction (10 lb, x2)": repro_run},
                             demo=(demo_t, demo.position[0], band.ROBOT_GAIN * demo.stiffness[0]),
                             path=out / "fig10_reproduction.png")
    plot.admittance_tracking(t, skill.path, gen_runs, path=out / "fig11_generalization.png")
    _plot_loss(out / "tuning_loss.png", tuning["loss_history"])
    tasks = {"reproduction (10 lb, x1)": repro, **{f"{k}, {band_lb:g} lb": v for k, v in rows.items()}}
    timings["total"] = time.perf_counter() - t_start
    results = {"seed": seed, "band_lb": band_lb, "quick": quick, "sizes": sizes._asdict(),
               "identification": ident, "emg_map": emg, "skill": skill_fit, "tasks": tasks, "tuning": tuning,
               "seconds": {k: round(v, 1) for k, v in timings.items()}, "plots": list(PLOTS)}
    io.atomic_write(out / "report.md", lambda tmp: Path(tmp).write_text(report_markdown(results)))
    io.atomic_write(out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(results, indent=2)))
    frames = html_report(out, results, subject=arm, scene=runner.arm, target=np.asarray(skill.path),
                         run=repro_run, dt=skill.dt)
    print(f"report.html written (rollout animation: {len(frames.frames)} frames, backend {frames.backend}"
          + (f"; skipped {frames.skipped}" if frames.skipped else "") + ")", flush=True)
    return results


def _identification_ellipsoids(results: dict, subject, path):
    """Identified per-axis K (diagonal) against the subject's true 3x3 endpoint K at each activation level,
    side by side (the level's ellipsoids are placed 0.25 m apart along x for display)."""
    from . import plot
    from .synth import human

    idn = results["identification"]
    q = jnp.asarray(human.POSTURE_ZHANG2025, subject.k_gain.dtype)
    k_true = np.asarray(jax.jit(jax.vmap(lambda c: human.endpoint_impedance(subject, q, c).K))(
        jnp.asarray(idn["levels"], subject.k_gain.dtype)), dtype=float)
    k_id, centers = [], []
    for i in range(len(idn["levels"])):
        diag = np.asarray(idn["K"][i], dtype=float)
        centers.append([0.25 * i, 0.0, 0.0])
        k_id.append(np.diag(diag) if np.all(np.isfinite(diag) & (diag > 0)) else None)
    ok = [i for i, k in enumerate(k_id) if k is not None]
    centers = np.asarray(centers)
    groups = {"identified (per-axis K)": (np.stack([k_id[i] for i in ok]), centers[ok])} if ok else {}
    groups["true endpoint K (3x3)"] = (k_true, centers)
    title = "levels " + ", ".join(f"{v:.0%}" for v in idn["levels"]) + " (left to right)"
    fig = plot.stiffness_ellipsoids(groups, projections=("xy", "xz"), title=title, path=path)
    return fig


def _trajectory_ellipsoids(pos, stiffness, path, n: int = 14):
    """The robot's diagonal admittance stiffness ``(T, 3)`` as ellipsoids at ``n`` points of the tool path."""
    from . import plot

    pos, stiffness = np.asarray(pos, dtype=float), np.asarray(stiffness, dtype=float)
    # evenly spaced along the path (the holds at its ends would crowd index-spaced samples)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    idx = np.unique(np.searchsorted(arc, np.linspace(0, arc[-1], n)).clip(0, len(pos) - 1))
    k = np.stack([np.diag(np.maximum(s, 1e-6)) for s in stiffness[idx]])
    return plot.stiffness_ellipsoids({"robot stiffness (x2 human)": (k, pos[idx])}, trajectory=pos,
                                     projections=("xz",), title="along the reproduction", path=path)


def _html_tables(r: dict) -> dict:
    idn, emg, tasks = r["identification"], r["emg_map"], r["tasks"]
    ident = []
    for i, lv in enumerate(idn["levels"]):
        for src, kk, bb in (("identified", idn["K"][i], idn["B"][i]), ("truth", idn["true_K"][i], idn["true_B"][i])):
            ident.append({"level": f"{lv:.0%}", "source": src, **{f"K_{a} (N/m)": kk[j] for j, a in enumerate("xyz")},
                          **{f"B_{a} (N s/m)": bb[j] for j, a in enumerate("xyz")},
                          "accepted windows": sum(idn["accepted_windows"][i]) if src == "identified" else ""})
    emg_rows = [{"axis": a, "T_K fit": emg["T_K"][j], "T_K true": emg["true_T_K"][j], "K0 fit": emg["K0"][j],
                 "K0 true": emg["true_K0"][j], "R^2": emg["r2"][j],
                 "demo stiffness RMSE (N/m)": emg["demo_stiffness_rmse_N_per_m"][j]} for j, a in enumerate("XYZ")]
    task_rows = [{"task": name, "success": f"{t['success_rate']:.0%}", "margin mm mean": t["margin_mm_mean"],
                  "margin mm min": t["margin_mm_min"], "peak band force N": t["peak_band_force_N"],
                  "mean stiffness N/m": t["mean_stiffness_N_per_m"],
                  "max tracking error mm": t["max_tracking_error_mm"],
                  "damping ratio": t["damping_ratio"]} for name, t in tasks.items()]
    tun = r["tuning"]
    tuning = [{"train variations": tun["train_variations"], "held-out variations": tun["held_out_variations"],
               "Adam steps": tun["steps"], "learning rate": tun["learning_rate"], "rollouts": tun["rollouts"],
               "seconds": tun["seconds"], "loss first": tun["loss_history"][0] if tun["loss_history"] else float("nan"),
               "loss last": tun["loss_history"][-1] if tun["loss_history"] else float("nan"),
               "train success": tun["train_success_rate"], "gradients finite": tun["grad_all_finite"]}]
    sk = r["skill"]
    return {"Identification vs truth": (ident, f"max relative error K {idn['K_max_rel_error']:.1%}, "
                                               f"B {idn['B_max_rel_error']:.1%}"),
            "sEMG-to-stiffness map K = T_K S + K0": (emg_rows, "demonstration stiffness relative RMSE "
                                                     f"{emg['demo_stiffness_rel_rmse']:.1%} (through the true map "
                                                     f"{emg['demo_stiffness_rel_rmse_true_map']:.1%})"),
            "Skill (DMP of motion and stiffness)": [{"kernels": sk["n_basis"], "duration s": sk["duration_s"],
                                                     "path RMSE mm": sk["dmp_position_rmse_mm"],
                                                     "demo samples": sk["demo_samples"]}],
            "Band tasks": task_rows, "Tuning": tuning,
            "Wall time (s)": [dict(r["seconds"].items())]}


def html_report(out, results: dict, *, subject, scene, target, run: dict, dt: float, frames: int = 60,
                width: int = 320, height: int = 240, backend: str = "auto"):
    """Write ``OUT/report.html`` from a finished run: the :func:`run` tables, its figures (:data:`PLOTS`),
    the stiffness ellipsoids (:data:`HTML_PLOTS`) and ``OUT/reproduction.gif``, the nominal reproduction
    ``run`` (``pos``, ``stiffness`` ``(T, 3)`` at ``dt``) of the band ``scene`` rendered at ``frames``
    frames (:func:`jaxskill.render.animate_tool_path`: joint angles from the tool path by IK).
    Returns the :class:`jaxskill.render.Frames` (which backend drew them)."""
    from . import render, report

    out = Path(out)
    _identification_ellipsoids(results, subject, out / "stiffness_identified.png")
    _trajectory_ellipsoids(run["pos"], run["stiffness"], out / "stiffness_trajectory.png")
    anim = render.animate_tool_path(out / ANIMATION, scene, run["pos"], dt, fps=1.0 / dt, max_frames=frames,
                                    backend=backend, width=width, height=height, target=target)
    shown = anim.frames
    caption = (f"10 lb reproduction (nominal), {len(shown.frames)} frames at {shown.fps:.1f} fps, drawn by "
               f"'{shown.backend}'" + (f" (skipped: {shown.skipped})" if shown.skipped else "")
               + f"; tool path -> joint angles by IK, max residual {1e3 * float(anim.ik_error.max()):.2f} mm/mrad. "
               "Dark line: DMP reference; blue: the tool's path; red: the band.")
    images = {caption_: out / name for name, caption_ in {**PLOTS, **HTML_PLOTS}.items() if (out / name).exists()}
    title = f"jaxskill pipeline (seed {results['seed']}{', quick' if results['quick'] else ''})"
    intro = ("Built-in synthetic human -> perturbation experiment -> endpoint impedance -> sEMG-to-stiffness map "
             f"-> elastic-band demonstration -> DMP -> UR5 in MJX (10 lb band) -> {results['band_lb']:g} lb band.")
    report.write_html(out, results, images=images, tables=_html_tables(results), animation=(out / ANIMATION, caption),
                      title=title, intro=intro)
    return shown


def _plot_loss(path, loss):
    from .plot import pyplot, save

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(np.arange(len(loss)), loss, "o-")
    ax.set_xlabel("Adam step")
    ax.set_ylabel("training loss")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)


def _f(v, fmt=".1f"):
    return "nan" if v is None or not np.isfinite(v) else format(v, fmt)


def report_markdown(r: dict) -> str:
    """The report: identification vs truth, the sEMG map, the skill fit, the band tasks, the figures."""
    idn, emg = r["identification"], r["emg_map"]
    lines = [f"# jaxskill pipeline (seed {r['seed']}{', quick' if r['quick'] else ''})", "",
             "Built-in synthetic human -> perturbation experiment -> endpoint impedance -> sEMG-to-stiffness map "
             f"-> elastic-band demonstration -> DMP -> UR5 in MJX (10 lb band) -> {r['band_lb']:g} lb band.", "",
             "## Identification vs truth", "",
             f"3 activation levels x {r['sizes']['n_trials']} trials x {r['sizes']['duration']:g} s of sin^2 "
             "perturbations; K in N/m, B in N s/m.", "",
             "| level | source | K_x | K_y | K_z | B_x | B_y | B_z | accepted windows |",
             "|---|---|---|---|---|---|---|---|---|"]
    for i, lv in enumerate(idn["levels"]):
        lines.append(f"| {lv:.0%} | identified | " + " | ".join(_f(v) for v in idn["K"][i] + idn["B"][i])
                     + f" | {sum(idn['accepted_windows'][i])} |")
        lines.append(f"| {lv:.0%} | truth | " + " | ".join(_f(v) for v in idn["true_K"][i] + idn["true_B"][i])
                     + " | |")
    lines += ["", f"Max relative error: K {idn['K_max_rel_error']:.1%}, B {idn['B_max_rel_error']:.1%}.", "",
              "## sEMG-to-stiffness map K = T_K S + K0", "",
              "| axis | T_K fit | T_K true | K0 fit | K0 true | R^2 | demo stiffness RMSE (N/m) |",
              "|---|---|---|---|---|---|---|"]
    for a, ax in enumerate("XYZ"):
        lines.append(f"| {ax} | {_f(emg['T_K'][a])} | {_f(emg['true_T_K'][a])} | {_f(emg['K0'][a])} | "
                     f"{_f(emg['true_K0'][a])} | {_f(emg['r2'][a], '.3f')} | "
                     f"{_f(emg['demo_stiffness_rmse_N_per_m'][a])} |")
    sk = r["skill"]
    lines += ["", f"Demonstration stiffness (sEMG through the identified map) vs the demonstrator's true stiffness: "
                  f"relative RMSE {emg['demo_stiffness_rel_rmse']:.1%} (through the true map: "
                  f"{emg['demo_stiffness_rel_rmse_true_map']:.1%}, the sEMG estimate's own error).", "",
              "## Skill (DMP of motion and stiffness)", "",
              f"{sk['n_basis']} kernels, {sk['duration_s']:.2f} s; DMP reference vs true hand path RMSE "
              f"{sk['dmp_position_rmse_mm']:.1f} mm (the camera sees it with 3 mm noise).", "",
              "## Band tasks", "",
              f"Each on {r['sizes']['n_test']} held-out variations (band stiffness +-8 %, stiffness estimate +-8 %, "
              "pole height +-3 mm). The robot's stiffness is twice the demonstrated human's (Zhang et al. 2025); "
              "x1 / x2 "
              "scale that stiffness DMP: 'original' keeps it, 'doubled' is the paper's rule for the heavier band, "
              "'tuned' is Adam on scale, goal, forcing weights and damping ratio through the MJX "
              f"rollouts ({r['tuning']['steps']} steps on {r['tuning']['train_variations']} training variations).",
              "", "| task | success | margin mm mean (min) | peak band force N | mean stiffness N/m | "
                  "max tracking error mm | damping ratio |", "|---|---|---|---|---|---|---|"]
    for name, t in r["tasks"].items():
        lines.append(f"| {name} | {t['success_rate']:.0%} | {_f(t['margin_mm_mean'])} ({_f(t['margin_mm_min'])}) | "
                     f"{_f(t['peak_band_force_N'])} | {_f(t['mean_stiffness_N_per_m'], '.0f')} | "
                     f"{_f(t['max_tracking_error_mm'])} | {t['damping_ratio']:.2f} |")
    lines += ["", "## Figures", ""]
    for name, caption in PLOTS.items():
        lines += [f"![{caption}]({name})", "", f"*{caption}* (`{name}`)", ""]
    secs = r["seconds"]
    lines += ["## Wall time", "", " | ".join(f"{k} {v:.0f} s" for k, v in secs.items()), ""]
    return "\n".join(lines)


def summary_lines(r: dict) -> list[str]:
    """A short text summary for the terminal."""
    idn, emg = r["identification"], r["emg_map"]
    lines = [f"identification: max rel. error K {idn['K_max_rel_error']:.1%}, B {idn['B_max_rel_error']:.1%}; "
             f"sEMG map T_K {[round(v) for v in emg['T_K']]} (true {[round(v) for v in emg['true_T_K']]}) N/m",
             f"skill: DMP path RMSE {r['skill']['dmp_position_rmse_mm']:.1f} mm; demo stiffness rel. RMSE "
             f"{emg['demo_stiffness_rel_rmse']:.1%} (true map: {emg['demo_stiffness_rel_rmse_true_map']:.1%})",
             f"{'task':<34}{'success':>8}{'min margin mm':>15}{'peak F N':>10}{'mean K N/m':>12}"]
    for name, t in r["tasks"].items():
        lines.append(f"{name:<34}{t['success_rate']:>8.0%}{_f(t['margin_mm_min']):>15}"
                     f"{_f(t['peak_band_force_N']):>10}{_f(t['mean_stiffness_N_per_m'], '.0f'):>12}")
    lines.append(f"total {r['seconds']['total']:.0f} s")
    return lines
