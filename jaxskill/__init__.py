"""jaxskill: transfer a person's variable-impedance skill to a robot, in JAX.

Modules: :mod:`jaxskill.signals` (sEMG and kinematics processing), :mod:`jaxskill.perturb`
(perturbation schedules), :mod:`jaxskill.human` (synthetic human population and perturbation trials),
:mod:`jaxskill.identify` (endpoint impedance, sEMG-to-stiffness, wrist tools), :mod:`jaxskill.io`
(recordings on disk), :mod:`jaxskill.dmp` (dynamic movement primitives for motion and stiffness),
:mod:`jaxskill.gmm` (GMM by EM, GMR), :mod:`jaxskill.hsmm` (HSMM with Gaussian durations, HSMM-GMR),
:mod:`jaxskill.demos` (synthetic task demonstrations),
:mod:`jaxskill.segment` (BP-AR-HMM segmentation),
:mod:`jaxskill.align` (DTW, soft-DTW, DTW barycenters, generalized time warping),
:mod:`jaxskill.water` (synthetic water-lifting demonstrations),
:mod:`jaxskill.skills` (segment-wise DMPs), :mod:`jaxskill.plot` (figures),
:mod:`jaxskill.control` (admittance, joint and Cartesian impedance, IK), :mod:`jaxskill.sim` (the arm and
the tasks in MuJoCo MJX; imported on demand), :mod:`jaxskill.tune` (stiffness profiles and admittance
gains tuned by gradient through MJX rollouts; imported on demand, as it needs :mod:`jaxskill.sim`),
:mod:`jaxskill.pinn` (TCN-MLP / TCN-PINN estimators), :mod:`jaxskill.render` (rollout animations: MuJoCo's
renderer on EGL / OSMesa, a matplotlib fallback), :mod:`jaxskill.report` (a self-contained HTML page of a run).
"""

from . import align as align
from . import control as control
from . import demos as demos
from . import dmp as dmp
from . import gmm as gmm
from . import hsmm as hsmm
from . import human as human
from . import identify as identify
from . import io as io
from . import perturb as perturb
from . import render as render
from . import report as report
from . import scale as scale
from . import segment as segment
from . import signals as signals
from . import skills as skills
from . import water as water

__version__ = "0.1.0"
