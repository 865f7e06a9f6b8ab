"""Robot simulation in MuJoCo MJX: arms, the controlled step, and the source documents' tasks.

:mod:`~jaxskill.sim.arms` (UR5 and iiwa 7 MJCF from published parameters), :mod:`~jaxskill.sim.engine`
(loading, observation, the step1/step2 control step as one ``lax.scan``, IK), :mod:`~jaxskill.sim.servo`
(the inner position loop of a position-commanded arm), and one module per task:
:mod:`~jaxskill.sim.band` (Zhang et al. 2025, admittance), :mod:`~jaxskill.sim.pushing` (the multimodal HSMM
paper, joint impedance) and :mod:`~jaxskill.sim.lifting` (the adaptive-skills paper). Reference paths through
waypoints are in :mod:`jaxskill.paths`. The perturbation rig, where a synthetic human's hand is coupled to the
arm, belongs to the synthetic world (:mod:`jaxskill.synth.rig`).

On the CPU, MJX needs XLA's ``--xla_cpu_use_fusion_emitters=false`` (set by
:func:`jaxskill.platform.use_fast_cpu_flags` before JAX starts; the project's entry points do it):
without it a 6-link chain steps ~100x slower. :func:`~jaxskill.sim.engine.load` warns once when it is
missing.
"""

import contextlib
import io

# mujoco.mjx prints "Failed to import warp" on import when its optional Warp backend is absent; the JAX
# backend is what the project uses, so that line is noise for our users.
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx as _mjx  # noqa: F401

from . import arms as arms
from . import band as band
from . import engine as engine
from . import lifting as lifting
from . import pushing as pushing
from . import servo as servo
from .engine import Arm as Arm
from .engine import load as load
from .engine import simulate as simulate
