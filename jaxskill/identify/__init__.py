"""Endpoint-impedance identification from perturbation experiments, and the wrist tools.

* :func:`fit_impedance`: batched weighted ordinary least squares of one axis,
  ``f = M a + B v + K e (+ offset)`` (Srivastava 2025 eq. 4, Zhang et al. 2025 eq. 6), or ``f = B v + K e``
  (Zhang et al. 2025 eq. 7), or ``f = K e``, with fit quality, conditioning and flags for windows that cannot be
  solved.
* :func:`qc_gates`: Srivastava's quality gates (non-positive parameters, peak force < 0.8 N, peak
  displacement < 2 mm).
* :func:`detect_onsets`, :func:`extract_windows`, :func:`perturbation_windows`: the windowing of
  both protocols (Srivastava 2025: 15 ms guard, 260 ms window, 25 ms pre-onset baseline, projection on the
  signed axis, 200 Hz; Zhang et al. 2025: the first 200 ms of each cycle).
* :func:`identify`: all of it for one recording, with a per-axis summary.
* :func:`fit_emg_stiffness`: ``K = T_K S + K0`` per axis (Zhang et al. 2025 eq. 8).
* Wrist (the wrist-stiffness paper): :func:`wrist_angles` (eq. 1), :func:`wrench_to_wrist` (eq. 2-3),
  :func:`fit_joint_impedance` (eq. 6-7) with a per-period mean torque.

The papers: Zhang, Peng and Cai 2025 (perturbation experiments on a position servo, the sEMG-to-stiffness map;
"Zhang et al. 2025" below); Srivastava 2025, "Physics-Informed Multimodal Framework for Estimating Human Arm
Endpoint Impedance During Physical Human-Robot Interaction" (MSc thesis, TU Delft; force pulses through a
compliant robot); the wrist-stiffness paper, "Estimating Human Wrist Stiffness during a Tooling Task" (MDPI).

Modules, one idea each:

* :mod:`~jaxskill.identify.ols`: ``fit_impedance``, ``ImpedanceFit``, ``qc_gates`` (the weighted least-squares
  core);
* :mod:`~jaxskill.identify.windows`: ``detect_onsets``, ``extract_windows``, ``perturbation_windows``,
  ``Windows``, ``PROTOCOLS``;
* :mod:`~jaxskill.identify.trial`: ``identify``, ``TrialImpedance``, ``identify_coupled``, ``CoupledImpedance``;
* :mod:`~jaxskill.identify.emg_map`: ``fit_emg_stiffness``, ``EmgStiffnessMap``;
* :mod:`~jaxskill.identify.wrist`: ``wrist_angles``, ``wrench_to_wrist``, ``fit_joint_impedance``,
  ``JointImpedanceFit``.
"""

from .emg_map import EmgStiffnessMap as EmgStiffnessMap
from .emg_map import fit_emg_stiffness as fit_emg_stiffness
from .ols import ImpedanceFit as ImpedanceFit
from .ols import fit_impedance as fit_impedance
from .ols import qc_gates as qc_gates
from .trial import CoupledImpedance as CoupledImpedance
from .trial import TrialImpedance as TrialImpedance
from .trial import identify as identify
from .trial import identify_coupled as identify_coupled
from .windows import PROTOCOLS as PROTOCOLS
from .windows import Windows as Windows
from .windows import detect_onsets as detect_onsets
from .windows import extract_windows as extract_windows
from .windows import perturbation_windows as perturbation_windows
from .wrist import JointImpedanceFit as JointImpedanceFit
from .wrist import fit_joint_impedance as fit_joint_impedance
from .wrist import wrench_to_wrist as wrench_to_wrist
from .wrist import wrist_angles as wrist_angles

__all__ = [
    "ImpedanceFit",
    "fit_impedance",
    "qc_gates",
    "detect_onsets",
    "extract_windows",
    "Windows",
    "perturbation_windows",
    "TrialImpedance",
    "identify",
    "EmgStiffnessMap",
    "fit_emg_stiffness",
    "wrist_angles",
    "wrench_to_wrist",
    "JointImpedanceFit",
    "fit_joint_impedance",
    "PROTOCOLS",
    "CoupledImpedance",
    "identify_coupled",
]
