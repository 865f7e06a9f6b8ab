"""The synthetic world: data with known ground truth, to prove the methods on.

Nothing in jaxskill's methods imports this package; a user with real recordings never needs it.

* :mod:`~jaxskill.synth.human`: a population of 5-DOF human arms whose endpoint impedance depends on
  posture and co-contraction, and their sEMG;
* :mod:`~jaxskill.synth.perturb`: perturbation schedules (random sin^2 position perturbations of Zhang,
  Peng and Cai 2025; 8 N / 80 ms force pulses of Srivastava 2025);
* :mod:`~jaxskill.synth.trials`: perturbation trials of a subject holding a robot handle, with the truth;
* :mod:`~jaxskill.synth.protocols`: Zhang et al.'s whole identification protocol on one subject;
* :mod:`~jaxskill.synth.rig`: the same experiments with the hand coupled to a simulated arm in MJX;
* :mod:`~jaxskill.synth.pinn_windows`: the estimators' training windows by Srivastava's protocol;
* task demonstrations: :mod:`~jaxskill.synth.band` (Zhang et al.'s elastic band),
  :mod:`~jaxskill.synth.pushing` (the push-push task of "Encoding Multiple Sensor Data for Robotic Learning
  Skills From Multimodal Demonstration", IEEE Access) and :mod:`~jaxskill.synth.water` (the water lifting of
  "A Learning Framework of Adaptive Manipulative Skills From Human to Robot", IEEE Transactions).

:mod:`~jaxskill.synth.rig`, :mod:`~jaxskill.synth.band` (MuJoCo MJX) and :mod:`~jaxskill.synth.pinn_windows`
are imported on first use.
"""

import importlib

_EAGER = ("human", "perturb", "protocols", "pushing", "trials", "water")
_ON_DEMAND = ("band", "pinn_windows", "rig")  # MuJoCo MJX / the estimators' package
# one list of the public modules; pyright cannot follow a computed __all__ (a warning, not an error)
__all__ = sorted(_EAGER + _ON_DEMAND)  # pyright: ignore[reportUnsupportedDunderAll]

for _name in _EAGER:
    importlib.import_module(f".{_name}", __name__)


def __getattr__(name: str):
    if name in _ON_DEMAND:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'jaxskill.synth' has no attribute {name!r}")
