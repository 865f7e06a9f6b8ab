"""jaxskill: transfer a person's variable-impedance skill to a robot, in JAX.

The public modules, by what they do:

* signals and recordings: :mod:`jaxskill.signals` (sEMG and kinematics processing), :mod:`jaxskill.io`
  (recordings on disk, importers, export);
* impedance: :mod:`jaxskill.identify` (endpoint impedance, sEMG-to-stiffness, wrist tools),
  :mod:`jaxskill.pinn` (TCN-MLP / TCN-PINN estimators);
* skills: :mod:`jaxskill.dmp` (movement primitives for motion and stiffness), :mod:`jaxskill.gmm` (GMM by
  EM, GMR), :mod:`jaxskill.hsmm` (HSMM with Gaussian durations, HSMM-GMR), :mod:`jaxskill.segment`
  (BP-AR-HMM segmentation), :mod:`jaxskill.align` (DTW, soft-DTW, DTW barycenters, generalized time
  warping), :mod:`jaxskill.skills` (segment-wise DMPs);
* the robot: :mod:`jaxskill.paths` (minimum-jerk reference paths), :mod:`jaxskill.control` (admittance, joint and
Cartesian impedance, IK), :mod:`jaxskill.sim`
  (the arms and tasks in MuJoCo MJX), :mod:`jaxskill.tune` (stiffness and admittance gains tuned by gradient
  through MJX rollouts);
* the synthetic world with ground truth: :mod:`jaxskill.synth` (human population, perturbation trials,
  protocols, task demonstrations);
* running and showing: :mod:`jaxskill.pipeline` (the end-to-end job), :mod:`jaxskill.plot`,
  :mod:`jaxskill.render`, :mod:`jaxskill.report`, :mod:`jaxskill.scale` (many devices),
  :mod:`jaxskill.platform` (XLA CPU settings), :mod:`jaxskill.checkpoint`.

:mod:`jaxskill.sim`, :mod:`jaxskill.tune`, :mod:`jaxskill.pipeline` (MuJoCo MJX), :mod:`jaxskill.pinn`,
:mod:`jaxskill.checkpoint` (orbax) and :mod:`jaxskill.plot` (matplotlib) are imported on first use (``jaxskill.sim`` or
``from jaxskill import sim``); the others come with ``import jaxskill``.
"""

import importlib

# imported with ``import jaxskill``
_EAGER = ("align", "control", "dmp", "gmm", "hsmm", "identify", "io", "paths", "platform", "render", "report",
          "scale", "segment", "signals", "skills", "synth")
# imported on first use (MuJoCo MJX, orbax and matplotlib take seconds to load)
_ON_DEMAND = ("checkpoint", "pinn", "pipeline", "plot", "sim", "tune")
# one list of the public modules; pyright cannot follow a computed __all__ (a warning, not an error)
__all__ = sorted(_EAGER + _ON_DEMAND)  # pyright: ignore[reportUnsupportedDunderAll]
__version__ = "0.1.0"

for _name in _EAGER:
    importlib.import_module(f".{_name}", __name__)


def __getattr__(name: str):
    if name in _ON_DEMAND:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'jaxskill' has no attribute {name!r}")
