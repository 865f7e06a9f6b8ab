"""Physics-informed impedance estimators (Srivastava 2025 section II-B): TCN-MLP and TCN-PINN.

* :mod:`~jaxskill.pinn.models`: the networks (equinox), the losses of eq. 5-8 and the metrics of eq. 9-11.
* :mod:`~jaxskill.pinn.dataset`: the window sets the networks train on, cut from force-pulse recordings
  (:func:`~jaxskill.pinn.dataset.pulse_windows`; the synthetic population's are made by
  :func:`jaxskill.synth.pinn_windows.make_dataset`).
* :mod:`~jaxskill.pinn.training`: training (:func:`fit`), evaluation, estimator checkpoints and the shipped
  pretrained estimator (:func:`load_pretrained`).
"""

from .dataset import WindowSet as WindowSet
from .dataset import pulse_windows as pulse_windows
from .models import CHANNELS_MLP as CHANNELS_MLP
from .models import CHANNELS_PINN as CHANNELS_PINN
from .models import TARGETS as TARGETS
from .models import TCNMLP as TCNMLP
from .models import TCNPINN as TCNPINN
from .models import WINDOW as WINDOW
from .models import CausalConv as CausalConv
from .models import Metrics as Metrics
from .models import TCNBlock as TCNBlock
from .models import apply as apply
from .models import data_loss as data_loss
from .models import excitation_weights as excitation_weights
from .models import init as init
from .models import metrics as metrics
from .models import physics_loss as physics_loss
from .models import physics_weight as physics_weight
from .models import reconstructed_force as reconstructed_force
from .training import TrainConfig as TrainConfig
from .training import evaluate as evaluate
from .training import fit as fit
from .training import load_estimator as load_estimator
from .training import load_pretrained as load_pretrained
from .training import predict as predict
from .training import save_estimator as save_estimator
