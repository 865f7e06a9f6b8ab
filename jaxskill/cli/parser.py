"""The ``jaxskill`` argument parser (:func:`build_parser`): one subparser per command with its flags and help text,
each added by its own ``_add_<command>``, and the import flags that ``identify`` and ``fit-dmp`` share (``--map``,
``--units``, ``--offsets``, ``--events``, ``--fs``, ``--on-nan``) with their help. A subparser's ``func`` is the
command's implementation in :mod:`~jaxskill.cli.recordings`, :mod:`~jaxskill.cli.skills`,
:mod:`~jaxskill.cli.estimators` or :mod:`~jaxskill.cli.runs`.
"""

from __future__ import annotations

import argparse
import textwrap

from .argtypes import SEED_MAX, Parser, integer, real
from .estimators import _train_pinn
from .recordings import _identify, _simulate
from .runs import _bench, _experiments, _pipeline
from .skills import _fit_dmp, _tune

__all__ = ["build_parser"]


_IMPORT_HELP = """\
RECORDING may be:
  a jaxskill recording   .npz, or .csv in the jaxskill.io layout (events and protocol in <stem>.json)
  a ROS 1 / ROS 2 bag    a .bag file, a rosbag2 directory (or its .db3/.mcap file): WrenchStamped -> force,
                         PoseStamped -> position, JointState -> joint angles, Float32MultiArray -> sEMG,
                         Vector3Stamped command and events (one per onset, vector = signed direction).
                         Default topics: those `jaxskill simulate --bag` writes (/ft/wrench, /tool/pose,
                         /joint_states, /emg, /perturbation/command, /perturbation/events) where present,
                         else the bag's only topic of each type.
  a C3D file             .c3d: the endpoint marker (default: the only one) and analog force Fx, Fy, Fz
  a CSV export           .csv with --map naming its columns (and --units)

--map ROLE=SOURCE[+SOURCE...],...  (also --topics / --columns) says where each stream comes from:
  bag:  --map force=/ft,position=/tool_pose,emg=/emg,events=/perturbation/events
  C3D:  --map position=hand,force=Fx+Fy+Fz,emg=EMG1+EMG2
  CSV:  --map "time=Time [ms],force=Fx+Fy+Fz,position=X (mm)+Y (mm)+Z (mm)" --units time=ms,position=mm
  or a JSON object / .json file: --map '{"time": "t", "force": ["Fx", "Fy", "Fz"]}'
Roles: force, position, joint_angles, emg, command (and events for bags; time for CSV).
--offsets SOURCE=SECONDS,... corrects a device clock known to run ahead (e.g. --offsets /emg=0.05).
--events FILE attaches perturbation onsets (CSV: onset [s] on the source clock, axis X/Y/Z, sign +-1).
An import report (rates, offsets, gaps, duplicates, out-of-order stamps, NaN) is printed and written as
import.json beside the outputs. In Python: jaxskill.io.load(RECORDING, jaxskill.io.ImportOptions(sources=...)).
"""


def _add_import_options(p, events: bool = True):
    g = p.add_argument_group("import (ROS bags, C3D, CSV exports; see above)")
    g.add_argument("--map", "--topics", "--columns", dest="map", default=None, metavar="ROLE=SRC[+SRC],...",
                   help="where each stream comes from: bag topics, C3D marker/analog labels, CSV columns")
    g.add_argument("--units", default=None, metavar="ROLE=UNIT,...", help="CSV units, e.g. time=ms,position=mm,emg=mV")
    g.add_argument("--offsets", default=None, metavar="SRC=SECONDS,...",
                   help="known clock offsets to subtract (the device's clock runs ahead by SECONDS)")
    if events:
        g.add_argument("--events", default=None, metavar="FILE",
                       help="perturbation events CSV (onset [s] on the source clock, axis, sign)")
    g.add_argument("--fs", type=_RATE, default=None, help="main clock rate, Hz, > 0 (default: the fastest stream's)")
    g.add_argument("--on-nan", choices=["raise", "interpolate"], default="raise",
                   help="NaN samples (occluded markers): fail, or bridge linearly and report")


def _add_force(p, what: str) -> None:
    """``--force``: the one flag that lets a command replace an existing output, and only its own earlier one."""
    p.add_argument("--force", action="store_true",
                   help=f"replace {what} if it is this command's own earlier output; without it an existing output "
                        f"is refused, and anything else there (a file or folder jaxskill did not write) or an "
                        f"output that is an input is refused even with it")


def build_parser() -> argparse.ArgumentParser:
    from . import __doc__ as commands  # the package docstring: the command list

    p = Parser(prog="jaxskill", description=commands,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    for add in (_add_simulate, _add_identify, _add_train_pinn, _add_pipeline, _add_fit_dmp, _add_tune,
                _add_experiments, _add_bench):
        add(sub)
    return p


# Numeric option types (argtypes): checked for finiteness, range and integrality before any cast.
_SEED = integer(0, SEED_MAX)
_RATE = real(0.0, lo_open=True, unit="Hz")
_COUNT = integer(1)


def _add_simulate(sub):
    s = sub.add_parser("simulate", help="write a synthetic perturbation recording",
                       description="Simulate one perturbation trial of a synthetic human holding the robot "
                                   "handle and write it as .npz or .csv (by the extension of OUT).")
    s.add_argument("out", help="output file, .npz or .csv")
    s.add_argument("--protocol", choices=["sin2", "pulses"], default="sin2",
                   help="sin2: Zhang et al.'s position perturbations; pulses: Srivastava's 8 N force pulses")
    s.add_argument("--duration", type=real(0.0, lo_open=True, unit="s"), default=30.0,
                   help="trial length in s, > 0 (default 30)")
    s.add_argument("--fs", type=_RATE, default=1000.0, help="sample rate in Hz, > 0 (default 1000)")
    s.add_argument("--cocontraction", type=real(0.0, 1.0), default=0.3, help="held activation level in [0, 1]")
    s.add_argument("--subject", type=integer(0), default=None,
                   help="index (>= 0) of a sampled subject (default: the built-in mean subject)")
    s.add_argument("--seed", type=_SEED, default=0, help="PRNG seed, an integer in [0, 2**63)")
    s.add_argument("--bag", default=None, metavar="DIR",
                   help="also write the trial as a ROS 2 bag directory, each device at its own rate "
                        "(jaxskill.io.to_rosbag; read it back with `jaxskill identify DIR`)")
    s.add_argument("--bag-rates", default=None, metavar="ROLE=HZ,...",
                   help="device rates (default force=1000,position=240,joint_angles=200,emg=2000,command=200)")
    s.add_argument("--bag-offsets", default=None, metavar="ROLE=S,...",
                   help="devices whose clock runs ahead, e.g. emg=0.05 (correct with identify --offsets /emg=0.05)")
    _add_force(s, "OUT (a jaxskill .npz recording, or a .csv set with its .json and .emg.csv) and the --bag "
                  "folder (a bag written by jaxskill simulate)")
    s.set_defaults(func=_simulate)


def _add_identify(sub):
    i = sub.add_parser("identify", help="identify endpoint impedance from a recording",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=textwrap.fill(
                                   "Window a perturbation recording (the protocol of Zhang et al. 2025 or Srivastava "
                                   "2025), fit "
                                   "f = M a + B v + K e per window, apply the QC gates and average per axis. "
                                   "Writes into OUT/: windows.csv (per window: onset, axis, sign, M, B, K, r2, "
                                   "cond, accepted), axes.csv (per axis: accepted windows, M, B, K, and the true "
                                   "values when the recording has them), k_windows.png (K per window, accepted "
                                   "and rejected), fits.png (measured force vs the fitted model, one window per "
                                   "axis) and, for imported sources, import.json (the import report). On an "
                                   "error nothing is written.", 100) + "\n\n" + _IMPORT_HELP)
    i.add_argument("recording", help="a recording: .npz/.csv (jaxskill), a ROS bag, a .c3d or a CSV export")
    i.add_argument("--protocol", choices=["sin2", "pulses"], default=None,
                   help="default: the protocol stored in the recording")
    i.add_argument("--model", choices=["mbk", "bk", "k"], default="mbk")
    i.add_argument("--discard", type=real(0.0, unit="s"), default=5.0,
                   help="ignore onsets before this time, s, >= 0 (default 5)")
    i.add_argument("--out", default=None,
                   help="output folder (default RECORDING.identify beside it: the whole name but its last suffix)")
    _add_force(i, "the output folder (one an earlier identify wrote)")
    _add_import_options(i)
    i.set_defaults(func=_identify)


def _add_train_pinn(sub):
    t = sub.add_parser("train-pinn", help="train a TCN-PINN / TCN-MLP impedance estimator (Srivastava 2025)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description="Train Srivastava's estimator of endpoint M, D, K from 245 ms windows of sEMG and "
                                   "kinematics after a force pulse: on a window set (jaxskill.pinn.dataset.save "
                                   "format) or on windows made from synthetic subjects by the thesis's protocol. "
                                   "QC-passed windows are split 80/10/10; every few epochs a checkpoint is written "
                                   "to OUT/checkpoints, and running the same command again resumes from it. Writes "
                                   "OUT/estimator (orbax; jaxskill.pinn.load_estimator), OUT/metrics.json and "
                                   "OUT/loss_curves.png.")
    t.add_argument("out", help="output folder")
    t.add_argument("--windows", default=None, help="a window set (.npz); default: make one from synthetic subjects")
    t.add_argument("--subjects", type=_COUNT, default=4, help="synthetic subjects to make windows from, >= 1")
    t.add_argument("--small", action="store_true",
                   help="a small protocol (2 poses x 5 trials + 2 dynamic per subject) instead of Srivastava's")
    t.add_argument("--kind", choices=["pinn", "mlp"], default="pinn", help="TCN-PINN (37 inputs) or TCN-MLP (25)")
    t.add_argument("--lam", type=real(0.0), default=0.4,
                   help="final physics-loss weight lambda (eq. 6), >= 0; pinn only")
    t.add_argument("--physics", choices=["axis", "row"], default="axis",
                   help="eq. 8 along the pulse axis (Srivastava 2025) or its row form from the 3-D motion (the "
                        "one that beat lambda = 0 at full size on true targets); pinn only")
    t.add_argument("--targets", choices=["true", "ols"], default="true",
                   help="train on the true impedance or on the per-window OLS estimates")
    t.add_argument("--no-dynamic", dest="dynamic", action="store_false", help="static trials only")
    t.add_argument("--epochs", type=_COUNT, default=300, help="maximum epochs, >= 1")
    t.add_argument("--patience", type=_COUNT, default=30, help="early-stopping patience, epochs, >= 1")
    t.add_argument("--batch-size", type=_COUNT, default=64, help="windows per batch, >= 1")
    t.add_argument("--seed", type=_SEED, default=0, help="PRNG seed, an integer in [0, 2**63)")
    t.add_argument("--restart", action="store_true",
                   help="start over: delete the checkpoints in OUT/checkpoints first (only the program's own step "
                        "folders) instead of resuming; needed when the windows or settings differ from the "
                        "checkpoint's, which a resume refuses")
    t.set_defaults(func=_train_pinn)


def _add_pipeline(sub):
    pl = sub.add_parser("pipeline", help="Zhang et al. 2025 end to end on the built-in synthetic human",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                        description="Perturbation experiment -> endpoint impedance identification -> sEMG-to-"
                                    "stiffness map -> elastic-band demonstration (noisy camera path + sEMG) -> "
                                    "DMP of motion and stiffness -> reproduction on the UR5 in MJX with the 10 lb "
                                    "band -> generalization to a heavier band with the original, doubled and "
                                    "gradient-tuned stiffness. Writes OUT/report.md, OUT/results.json and the "
                                    "figures (jaxskill.pipeline).")
    pl.add_argument("--seed", type=_SEED, default=0, help="PRNG seed of every random draw")
    pl.add_argument("--band", type=real(0.0, lo_open=True, unit="lb"), default=20.0,
                    help="generalization band rating, pounds, > 0")
    pl.add_argument("--out", default=None, help="output folder (default runs/<timestamp>)")
    pl.add_argument("--quick", action="store_true",
                    help="small sizes: 1 trial of 15 s per level, 8 variations, 4 Adam steps on 2")
    _add_force(pl, "the output folder (one an earlier pipeline wrote)")
    pl.set_defaults(func=_pipeline)


def _add_fit_dmp(sub):
    f = sub.add_parser("fit-dmp", help="fit a DMP to a trajectory and write it as .npz",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description="Fit one DMP (jaxskill.dmp.fit) to a trajectory: a jaxskill recording (.npz or "
                                   ".csv; default channels: the endpoint position), a CSV with a header row "
                                   "('name [unit]', a 'time' column or --dt) or an .npz of named arrays (a 'time' "
                                   "array or --dt), or an imported recording (a ROS bag, a .c3d, a CSV export with "
                                   "--map; the import options are those of `jaxskill identify`, see its --help; "
                                   "channels: position, force, joint_angles, command). Writes the model "
                                   "(jaxskill.dmp.load) with the channel names, dt and the reproduction RMSE, and "
                                   "the reproduction plot (demonstration vs DMP rollout) beside it as OUT.png.")
    f.add_argument("trajectory", help="a .csv or .npz file, a ROS bag, a .c3d")
    f.add_argument("--channels", default=None,
                   help="comma-separated column / array / field names (default: x,y,z or position, else all)")
    f.add_argument("--dt", type=real(0.0, lo_open=True, unit="s"), default=None,
                   help="sample period, s, > 0 (default: from the time column)")
    f.add_argument("--n-basis", type=_COUNT, default=50, help="kernels, >= 1")
    f.add_argument("--formulation", choices=["park", "ijspeert", "movement_primitives"], default="park")
    f.add_argument("--method", choices=["ridge", "lwr"], default="ridge")
    f.add_argument("--reg", type=real(0.0), default=0.0, help="ridge regularization, >= 0")
    f.add_argument("--out", default=None, help="output .npz (default TRAJECTORY.dmp.npz); the plot goes to OUT.png")
    _add_force(f, "the model (a file that loads as a DMP) and its .png beside it")
    _add_import_options(f, events=False)
    f.set_defaults(func=_fit_dmp)


def _add_tune(sub):
    tu = sub.add_parser("tune", help="tune the elastic-band stiffness for a heavier band (MJX, Adam)",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                        description="Learn the band skill from a synthetic demonstration, then tune its stiffness "
                                    "DMP (per-axis scale, goal, forcing weights) and admittance damping by Adam "
                                    "through batched MJX rollouts (jaxskill.tune) on training variations of the "
                                    "heavier band; evaluate the original, doubled and tuned profiles on held-out "
                                    "variations. Writes OUT/results.json and OUT/generalization.png.")
    tu.add_argument("--band", type=real(0.0, lo_open=True, unit="lb"), default=20.0, help="band rating, pounds, > 0")
    tu.add_argument("--train", type=_COUNT, default=8, help="training variations, >= 1")
    tu.add_argument("--test", type=_COUNT, default=32, help="held-out variations, >= 1")
    tu.add_argument("--steps", type=_COUNT, default=20, help="Adam steps, >= 1")
    tu.add_argument("--lr", type=real(0.0, lo_open=True), default=0.1, help="Adam learning rate, > 0")
    tu.add_argument("--seed", type=_SEED, default=0, help="PRNG seed, an integer in [0, 2**63)")
    tu.add_argument("--out", default=None, help="output folder (default runs/<timestamp>)")
    tu.add_argument("--quick", action="store_true", help="2 training, 8 held-out variations, 4 steps")
    _add_force(tu, "the output folder (one an earlier tune wrote)")
    tu.set_defaults(func=_tune)


def _add_experiments(sub):
    e = sub.add_parser("experiments", help="run experiments/*.py and summarize their results.json",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description="Run each experiments/*.py script (or those named by --only) with --out "
                                   "OUT/<name> (and --quick), one after another, then write OUT/summary.md and "
                                   "OUT/summary.json: status, wall time and the first numeric entries of each "
                                   "one's results.json. Needs a source checkout.")
    e.add_argument("--out", default="runs/experiments", help="output folder")
    e.add_argument("--quick", action="store_true", help="pass --quick to every script (CI sizes)")
    e.add_argument("--only", nargs="+", default=None, metavar="NAME", help="run only these (script stems)")
    e.add_argument("--fields", type=integer(0), default=6, help="numeric results shown per experiment, >= 0")
    _add_force(e, "the output folder (one an earlier experiments run wrote)")
    e.set_defaults(func=_experiments)


def _add_bench(sub):
    bn = sub.add_parser("bench", help="run benchmarks/*.py",
                        description="Run each benchmarks/*.py script (or those named by --only) one after "
                                    "another and print a status table; arguments after -- go to every script. "
                                    "benchmarks/pinn.py needs the [bench] extra (PyTorch). Needs a source checkout.")
    bn.add_argument("--only", nargs="+", default=None, metavar="NAME", help="run only these (script stems)")
    bn.add_argument("extra", nargs=argparse.REMAINDER, help="arguments passed to each script (after --)")
    bn.set_defaults(func=_bench)
