"""Signal processing for sEMG, force and kinematics, in JAX.

Implements the two published sEMG pipelines and the filters they rest on:

* Zhang et al. 2025 (section 3.1): channel averaging, linear denoising, rectification,
  4th-order Butterworth band-pass 30-100 Hz, moving average, [0, 1] normalization;
* Srivastava 2025 (section II-A.3, eq. 2-3): band-pass 20-450 Hz, full-wave rectification,
  50 ms moving RMS, MVIC normalization, and the co-contraction min-rule.

Conventions: a time series is ``(..., T, D)`` (time on axis -2); a 1-D array is a single channel
``(T,)``. Every function takes ``axis`` to override this. Filter coefficients are designed once with
scipy (a design-time constant); the filtering itself is `lax.scan`, jit-able and differentiable.

Each public function validates its inputs on the host (shapes, options, values of concrete inputs) and then
runs one jitted kernel (``_*_kernel``), so a call compiles one program per input shapes and static options
(axis, filter length, window); coefficients and floats that only enter arithmetic are traced arguments.

Modules: :mod:`~jaxskill.signals.filters` (design and IIR filtering), :mod:`~jaxskill.signals.smoothing`
(envelopes, normalization, detrending, Savitzky-Golay, resampling), :mod:`~jaxskill.signals.emg` (the two
published pipelines).
"""

from .emg import emg_envelope, emg_envelope_levels
from .filters import butter, notch, sosfilt, sosfilt_zi, sosfiltfilt
from .smoothing import (
    cocontraction,
    detrend,
    interpolate,
    minmax_normalize,
    moving_average,
    moving_rms,
    mvic_normalize,
    rectify,
    resample,
    savgol,
    savgol_coeffs,
)

__all__ = [
    "butter",
    "notch",
    "sosfilt",
    "sosfilt_zi",
    "sosfiltfilt",
    "rectify",
    "moving_average",
    "moving_rms",
    "mvic_normalize",
    "minmax_normalize",
    "cocontraction",
    "detrend",
    "savgol_coeffs",
    "savgol",
    "interpolate",
    "resample",
    "emg_envelope",
    "emg_envelope_levels",
]
