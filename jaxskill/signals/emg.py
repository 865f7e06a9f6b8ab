"""The two published sEMG envelope pipelines (Zhang et al. 2025 section 3.1; Srivastava 2025 section II-A.3)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import as_float_array, check_choice, check_positive, is_concrete
from .filters import _checked_padlen, _sosfiltfilt, _time_axis, butter, notch
from .smoothing import _check_mvic, _coeffs, _detrend, _moving_average, _window_samples

# --------------------------------------------------------------------------- published pipelines


def emg_envelope(emg, fs: float, *, pipeline: str = "srivastava2025", mvic=None, rest=None,
                 mains: float | None = 50.0, axis: int | None = None):
    """sEMG envelope by one of the two published pipelines.

    ``"zhang2025"`` (Zhang et al. 2025, section 3.1), returns ``(..., T)``:
        1. average the channels; 2. linear denoising: remove the linear trend and notch out the mains
        hum (``mains`` Hz, ``None`` to skip); 3. full-wave rectification; 4. 4th-order Butterworth
        band-pass 30-100 Hz; 5. 100 ms moving average; 6. [0, 1] normalization between ``rest`` and
        ``mvic`` (envelope levels of a rest and an MVIC recording through steps 1-5, see
        :func:`emg_envelope_levels`), or between the signal's own min and max if they are not given.

        With ``rest`` and ``mvic``, the rest level (electrode noise) is removed in power,
        ``S = sqrt(env^2 - rest^2) / sqrt(mvic^2 - rest^2)``: the rectified mean of Gaussian-like sEMG is
        proportional to its standard deviation and independent noise adds in variance, so subtracting
        the rest level linearly would under-read low activations (by 3 % at 10 % MVIC with the default
        subject) and bias the intercept K0 of the sEMG-to-stiffness map. Values below rest map to 0.

        Deviation, on purpose: the paper lists the band-pass after rectification, but a band-pass with a
        30 Hz lower edge removes the envelope (the rectified signal's low-frequency content), so steps 3
        and 4 are applied in the order band-pass, then rectify, as every sEMG envelope pipeline does.

    ``"srivastava2025"`` (Srivastava 2025, section II-A.3), returns ``(..., T, C)``:
        band-pass 20-450 Hz (4th order, zero phase; the upper edge is lowered to 0.45 ``fs`` when
        ``fs`` is below 1 kHz), full-wave rectification, 50 ms moving RMS, division by ``mvic``
        (``(C,)``, the MVIC envelope per channel) when given.

    Args:
        emg: raw sEMG ``(..., T, C)`` in volts.
        fs: sample rate in Hz.
        pipeline: ``"zhang2025"`` or ``"srivastava2025"``.
        mvic, rest: normalization references (see above).
        mains: mains frequency in Hz for the notch of ``"zhang2025"``.
        axis: time axis (default -2).
    """
    check_choice("pipeline", pipeline, {"zhang2025", "srivastava2025"})
    check_positive("fs", fs)
    emg = as_float_array("emg", emg, min_ndim=2)
    ax = _time_axis(emg, axis)
    n = emg.shape[ax]
    if pipeline == "zhang2025":
        notch_sos, band_sos, window, pads = _zhang_design(fs, mains, n)
        notch_sos, band_sos = _coeffs(notch_sos, emg), _coeffs(band_sos, emg)
        if mvic is None and rest is None:
            return _zhang_kernel(emg, notch_sos, band_sos, None, None, ax=ax, window=window, pads=pads)
        if mvic is None or rest is None:
            raise ValueError("pipeline 'zhang2025' needs both rest and mvic levels, or neither.")
        rest, mvic = as_float_array("rest", rest), as_float_array("mvic", mvic)
        if is_concrete(rest) and is_concrete(mvic) and not bool(np.all(np.asarray(mvic) > np.asarray(rest))):
            raise ValueError(f"mvic ({np.asarray(mvic)}) must exceed rest ({np.asarray(rest)}).")
        return _zhang_kernel(emg, notch_sos, band_sos, rest, mvic, ax=ax, window=window, pads=pads)
    high = min(450.0, 0.45 * fs)
    sos = butter(4, (20.0, high), fs, "bandpass")
    padlen = _checked_padlen(sos, None, n)
    window = _window_samples("rms window", 0.05, fs)
    if window > n:
        raise ValueError(f"window = {window} samples exceeds the signal length {n}.")
    if mvic is not None:
        mvic = _check_mvic(mvic, emg.shape[-1] if ax != emg.ndim - 1 else emg.shape[-2])
    return _srivastava_kernel(emg, _coeffs(sos, emg), mvic, ax=ax, window=window, padlen=padlen)


@functools.partial(jax.jit, static_argnames=("ax", "window", "padlen"))
def _srivastava_kernel(emg: jax.Array, sos: jax.Array, mvic: jax.Array | None, *, ax: int, window: int,
                       padlen: int) -> jax.Array:
    emg = jnp.moveaxis(emg, ax, -2)
    filtered = _sosfiltfilt(sos.astype(emg.dtype), emg, emg.ndim - 2, padlen)
    env = jnp.sqrt(_moving_average(filtered * filtered, window, emg.ndim - 2))
    return env if mvic is None else env / mvic


def _zhang_design(fs: float, mains: float | None, n: int):
    """Host-side design of the ``"zhang2025"`` steps 2-5: notch (or None), band-pass, window, pad lengths."""
    notch_sos = notch(mains, fs) if mains is not None and mains < fs / 2 else None
    band_sos = butter(4, (30.0, 100.0), fs, "bandpass")
    pads = (0 if notch_sos is None else _checked_padlen(notch_sos, None, n), _checked_padlen(band_sos, None, n))
    window = _window_samples("moving-average window", 0.1, fs)
    if window > n:
        raise ValueError(f"window = {window} samples exceeds the signal length {n}.")
    return notch_sos, band_sos, window, pads


@functools.partial(jax.jit, static_argnames=("ax", "window", "pads"))
def _zhang_kernel(emg: jax.Array, notch_sos: jax.Array | None, band_sos: jax.Array, rest: jax.Array | None,
                  mvic: jax.Array | None, *, ax: int, window: int, pads: tuple[int, int]) -> jax.Array:
    env = _zhang_raw_envelope(jnp.moveaxis(emg, ax, -2), notch_sos, band_sos, window, pads)
    if rest is None or mvic is None:
        x = env  # [0, 1] between the signal's own min and max over time
        lo, hi = jnp.min(x, axis=-1, keepdims=True), jnp.max(x, axis=-1, keepdims=True)
        span = hi - lo
        return (x - lo) / jnp.where(span > 0, span, jnp.ones_like(span))
    rest, mvic = rest.astype(env.dtype), mvic.astype(env.dtype)
    power = jnp.maximum(env**2 - rest[..., None] ** 2, 0.0)
    return jnp.sqrt(power / (mvic**2 - rest**2)[..., None])


def _zhang_raw_envelope(emg: jax.Array, notch_sos, band_sos, window: int, pads: tuple[int, int]) -> jax.Array:
    """Steps 1-5 of ``"zhang2025"`` on ``(..., T, C)`` (jnp work; designs from :func:`_zhang_design`)."""
    x = jnp.mean(emg, axis=-1)
    ax = x.ndim - 1
    x = _detrend(x, ax)
    if notch_sos is not None:
        x = _sosfiltfilt(notch_sos.astype(x.dtype), x, ax, pads[0])
    x = _sosfiltfilt(band_sos.astype(x.dtype), x, ax, pads[1])
    x = jnp.abs(x)
    return _moving_average(x, window, ax)



def emg_envelope_levels(emg, fs: float, *, mains: float | None = 50.0, axis: int | None = None):
    """Mean un-normalized ``"zhang2025"`` envelope of a reference recording (rest or MVIC), ``(...)``."""
    check_positive("fs", fs)
    emg = as_float_array("emg", emg, min_ndim=2)
    ax = _time_axis(emg, axis)
    notch_sos, band_sos, window, pads = _zhang_design(fs, mains, emg.shape[ax])
    return _zhang_levels_kernel(emg, _coeffs(notch_sos, emg), _coeffs(band_sos, emg), ax=ax, window=window,
                                pads=pads)


@functools.partial(jax.jit, static_argnames=("ax", "window", "pads"))
def _zhang_levels_kernel(emg: jax.Array, notch_sos: jax.Array | None, band_sos: jax.Array, *, ax: int,
                         window: int, pads: tuple[int, int]) -> jax.Array:
    return jnp.mean(_zhang_raw_envelope(jnp.moveaxis(emg, ax, -2), notch_sos, band_sos, window, pads), axis=-1)
