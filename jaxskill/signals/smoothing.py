"""Envelopes, normalization, detrending, Savitzky-Golay smoothing and resampling."""

from __future__ import annotations

import functools
import math
from typing import cast

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import as_float_array, check_positive, is_concrete, to_device
from .filters import _checked_padlen, _sosfiltfilt, _time_axis, butter

# --------------------------------------------------------------------------- envelopes


def rectify(x):
    """Full-wave rectification, ``|x|``."""
    return jnp.abs(as_float_array("x", x))


def _window_samples(name: str, window: float, fs: float) -> int:
    check_positive(name, window)
    check_positive("fs", fs)
    n = int(round(window * fs))
    if n < 1:
        raise ValueError(f"{name} = {window} s is shorter than one sample at fs = {fs} Hz.")
    return n


def moving_average(x, window: int, *, axis: int | None = None):
    """Centred moving average over ``window`` samples; the window shrinks at the edges.

    Near the ends the mean is taken over the samples that exist (no zero padding bias).
    """
    x = as_float_array("x", x, min_ndim=1)
    ax = _check_window(x, window, axis)
    return _moving_average_kernel(x, window=int(window), ax=ax)


def _check_window(x: jax.Array, window: int, axis: int | None) -> int:
    if not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window must be a positive integer number of samples, got {window!r}.")
    ax = _time_axis(x, axis)
    if window > x.shape[ax]:
        raise ValueError(f"window = {window} samples exceeds the signal length {x.shape[ax]}.")
    return ax


@functools.partial(jax.jit, static_argnames=("window", "ax"))
def _moving_average_kernel(x: jax.Array, *, window: int, ax: int) -> jax.Array:
    return _moving_average(x, window, ax)


def _moving_average(x: jax.Array, window: int, ax: int) -> jax.Array:
    dims = [1] * x.ndim
    dims[ax] = window
    left, right = (window - 1) // 2, window // 2
    pad = [(0, 0)] * x.ndim
    pad[ax] = (left, right)
    total = jax.lax.reduce_window(x, 0.0, jax.lax.add, dims, [1] * x.ndim, pad)
    # Samples inside the window at each position, in closed form (a reduce_window over ones would be
    # constant-folded by XLA at compile time, which takes seconds for long signals).
    n = x.shape[ax]
    idx = np.arange(n)
    count = (np.minimum(idx + right, n - 1) - np.maximum(idx - left, 0) + 1).astype(float)
    shape = [1] * x.ndim
    shape[ax] = n
    count = jnp.asarray(count.reshape(shape), x.dtype)
    return total / count


def moving_rms(x, window: int, *, axis: int | None = None):
    """Centred moving root-mean-square over ``window`` samples (``sqrt`` of the moving mean of ``x**2``)."""
    x = as_float_array("x", x, min_ndim=1)
    ax = _check_window(x, window, axis)
    return _moving_rms_kernel(x, window=int(window), ax=ax)


@functools.partial(jax.jit, static_argnames=("window", "ax"))
def _moving_rms_kernel(x: jax.Array, *, window: int, ax: int) -> jax.Array:
    return jnp.sqrt(_moving_average(x * x, window, ax))


def mvic_normalize(envelope, mvic):
    """Normalize an envelope by the maximum voluntary isometric contraction (Srivastava 2025 eq. 2).

    Args:
        envelope: ``(..., T, C)`` envelopes.
        mvic: ``(C,)`` MVIC envelope values, in the envelope's units; must be positive.
    """
    envelope = as_float_array("envelope", envelope, min_ndim=1)
    return envelope / _check_mvic(mvic, envelope.shape[-1])


def minmax_normalize(x, lo=None, hi=None, *, axis: int | None = None):
    """Scale to [0, 1] between ``lo`` and ``hi`` (default: the signal's own min and max over time).

    Pass the rest and MVIC levels as ``lo`` / ``hi`` to compare recordings on one scale (Zhang et al.'s
    normalization step); values outside ``[lo, hi]`` map outside [0, 1] and are not clipped.
    """
    x = as_float_array("x", x, min_ndim=1)
    ax = _time_axis(x, axis)
    lo = None if lo is None else as_float_array("lo", lo)
    hi = None if hi is None else as_float_array("hi", hi)
    return _minmax_kernel(x, lo, hi, ax=ax)


@functools.partial(jax.jit, static_argnames=("ax",))
def _minmax_kernel(x: jax.Array, lo: jax.Array | None, hi: jax.Array | None, *, ax: int) -> jax.Array:
    lo = jnp.min(x, axis=ax, keepdims=True) if lo is None else jnp.asarray(lo, x.dtype)
    hi = jnp.max(x, axis=ax, keepdims=True) if hi is None else jnp.asarray(hi, x.dtype)
    span = hi - lo
    return (x - lo) / jnp.where(span > 0, span, jnp.ones_like(span))


def cocontraction(p_agonist, p_antagonist):
    """Co-contraction level by the min-rule, ``C(t) = min(P_b(t), P_t(t))`` (Srivastava 2025 eq. 3)."""
    p_agonist = as_float_array("p_agonist", p_agonist)
    p_antagonist = as_float_array("p_antagonist", p_antagonist)
    if p_agonist.shape != p_antagonist.shape:
        raise ValueError(
            f"p_agonist and p_antagonist must have the same shape, got {p_agonist.shape} and "
            f"{p_antagonist.shape}."
        )
    return jnp.minimum(p_agonist, p_antagonist)


def detrend(x, *, axis: int | None = None):
    """Remove the least-squares straight line along time (linear detrending)."""
    x = as_float_array("x", x, min_ndim=1)
    return _detrend_kernel(x, ax=_time_axis(x, axis))


@functools.partial(jax.jit, static_argnames=("ax",))
def _detrend_kernel(x: jax.Array, *, ax: int) -> jax.Array:
    return _detrend(x, ax)


def _detrend(x: jax.Array, ax: int) -> jax.Array:
    xt = jnp.moveaxis(x, ax, 0)
    n = xt.shape[0]
    t = jnp.linspace(-1.0, 1.0, n, dtype=xt.dtype)
    t = t.reshape((n,) + (1,) * (xt.ndim - 1))
    mean = jnp.mean(xt, axis=0, keepdims=True)
    slope = jnp.sum(t * (xt - mean), axis=0, keepdims=True) / jnp.sum(t * t)
    return jnp.moveaxis(xt - mean - slope * t, 0, ax)


# --------------------------------------------------------------------------- Savitzky-Golay


def savgol_coeffs(window_length: int, polyorder: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """Savitzky-Golay weights ``h`` with ``y[i] = sum_j h[j] x[i - half + j]`` (float64 numpy).

    The least-squares polynomial of degree ``polyorder`` through ``window_length`` samples is
    differentiated ``deriv`` times at the window centre; ``delta`` is the sample period in seconds.
    """
    _check_savgol(window_length, polyorder, deriv)
    half = window_length // 2
    pos = np.arange(-half, window_length - half, dtype=float)
    vander = pos[:, None] ** np.arange(polyorder + 1)[None, :]
    pinv = np.linalg.pinv(vander)
    return math.factorial(deriv) * pinv[deriv] / delta**deriv


def _check_savgol(window_length: int, polyorder: int, deriv: int) -> None:
    if not isinstance(window_length, (int, np.integer)) or window_length < 1 or window_length % 2 == 0:
        raise ValueError(f"window_length must be a positive odd integer, got {window_length!r}.")
    if not isinstance(polyorder, (int, np.integer)) or not 0 <= polyorder < window_length:
        raise ValueError(f"polyorder must satisfy 0 <= polyorder < window_length, got {polyorder!r}.")
    if not isinstance(deriv, (int, np.integer)) or deriv < 0:
        raise ValueError(f"deriv must be a non-negative integer, got {deriv!r}.")


def _savgol_edge_matrix(window_length: int, polyorder: int, deriv: int, delta: float) -> np.ndarray:
    """``(W, W)`` map from the first W samples to the fitted ``deriv``-th derivative at each of them."""
    pos = np.arange(window_length, dtype=float)
    vander = pos[:, None] ** np.arange(polyorder + 1)[None, :]
    coef = np.linalg.pinv(vander)  # (P+1, W): samples -> polynomial coefficients
    powers = np.arange(polyorder + 1)
    fact = np.array([
        math.factorial(p) / math.factorial(p - deriv) if p >= deriv else 0.0 for p in powers
    ])
    dvander = np.where(powers[None, :] >= deriv, pos[:, None] ** np.maximum(powers - deriv, 0), 0.0)
    return (dvander * fact[None, :]) @ coef / delta**deriv


def savgol(x, window_length: int, polyorder: int, deriv: int = 0, delta: float = 1.0,
           *, axis: int | None = None):
    """Savitzky-Golay smoothing or differentiation, equal to ``scipy.signal.savgol_filter`` (mode "interp").

    Interior samples use the centred least-squares polynomial; the first and last ``window_length // 2``
    samples use the polynomial fitted to the first / last ``window_length`` samples.

    Args:
        x: ``(..., T, D)`` or ``(T,)`` signal.
        window_length: odd window length in samples.
        polyorder: polynomial degree, below ``window_length``.
        deriv: derivative order (0 smooths).
        delta: sample period in seconds (derivatives are per second).
        axis: time axis (default: -2, or 0 for 1-D input).
    """
    x = as_float_array("x", x, min_ndim=1)
    _check_savgol(window_length, polyorder, deriv)
    check_positive("delta", delta)
    ax = _time_axis(x, axis)
    n, w = x.shape[ax], window_length
    if n < w:
        raise ValueError(f"x has {n} samples along time, fewer than window_length = {w}.")
    # the weights depend on delta: computed here (numpy) and traced, so a new delta does not recompile
    h = _coeffs(savgol_coeffs(w, polyorder, deriv, delta), x)
    edge = _coeffs(_savgol_edge_matrix(w, polyorder, deriv, delta), x)
    return _savgol_kernel(x, h, edge, ax=ax)


@functools.partial(jax.jit, static_argnames=("ax",))
def _savgol_kernel(x: jax.Array, h: jax.Array, edge: jax.Array, *, ax: int) -> jax.Array:
    xt = jnp.moveaxis(x, ax, 0)
    n, w = xt.shape[0], h.shape[0]
    half = w // 2
    core = sum(h[j] * xt[j : n - w + 1 + j] for j in range(w))
    head = jnp.tensordot(edge[:half], xt[:w], axes=(1, 0))
    tail = jnp.tensordot(edge[w - half :], xt[n - w :], axes=(1, 0))
    y = jnp.concatenate([head, core, tail], axis=0)
    return jnp.moveaxis(y, 0, ax)


# --------------------------------------------------------------------------- resampling


def interpolate(t_new, t, x, *, axis: int | None = None):
    """Linear interpolation of ``x`` sampled at increasing times ``t`` onto ``t_new`` (seconds).

    Samples of ``t_new`` outside ``[t[0], t[-1]]`` are NaN rather than extrapolated, so a gap in
    coverage is visible downstream.
    """
    x = as_float_array("x", x, min_ndim=1)
    t = as_float_array("t", t, min_ndim=1)
    t_new = as_float_array("t_new", t_new, min_ndim=1)
    ax = _time_axis(x, axis)
    if t.ndim != 1 or t.shape[0] != x.shape[ax]:
        raise ValueError(f"t must be 1-D with {x.shape[ax]} samples to match x, got shape {t.shape}.")
    if t.shape[0] < 2:
        raise ValueError("t must hold at least two samples to interpolate.")
    if is_concrete(t) and not bool(np.all(np.diff(np.asarray(t)) > 0)):
        raise ValueError("t must be strictly increasing (found a repeated or backward time stamp).")
    if t_new.ndim != 1:
        raise ValueError(f"t_new must be 1-D, got shape {t_new.shape}.")
    return _interpolate_kernel(t_new, t, x, ax=ax)


@functools.partial(jax.jit, static_argnames=("ax",))
def _interpolate_kernel(t_new: jax.Array, t: jax.Array, x: jax.Array, *, ax: int) -> jax.Array:
    return _interpolate(t_new, t, x, ax)


def _interpolate(t_new: jax.Array, t: jax.Array, x: jax.Array, ax: int) -> jax.Array:
    xt = jnp.moveaxis(x, ax, 0)
    flat = xt.reshape(xt.shape[0], -1)
    out = jax.vmap(lambda col: jnp.interp(t_new, t, col, left=jnp.nan, right=jnp.nan), 1, 1)(flat)
    out = out.reshape((t_new.shape[0],) + xt.shape[1:])
    return jnp.moveaxis(out, 0, ax)


def resample(x, fs_in: float, fs_out: float, *, axis: int | None = None, antialias: bool = True):
    """Resample a uniformly sampled signal from ``fs_in`` to ``fs_out`` Hz onto ``t = k / fs_out``.

    When downsampling, a zero-phase 8th-order Butterworth low-pass at 0.8 of the new Nyquist
    frequency removes what would alias. The output covers ``[0, (T - 1) / fs_in]``.
    """
    check_positive("fs_in", fs_in)
    check_positive("fs_out", fs_out)
    x = as_float_array("x", x, min_ndim=1)
    ax = _time_axis(x, axis)
    n = x.shape[ax]
    if n < 2:
        raise ValueError("x must hold at least two samples along time to resample.")
    sos, padlen = None, 0
    if antialias and fs_out < fs_in:
        sos = butter(8, 0.4 * fs_out, fs_in)
        padlen = _checked_padlen(sos, None, n)
    n_out = int(math.floor((n - 1) / fs_in * fs_out + 1e-9)) + 1
    return _resample_kernel(x, _coeffs(sos, x), fs_in, fs_out, ax=ax, padlen=padlen, n_out=n_out)


def _coeffs(c: np.ndarray | None, x: jax.Array) -> jax.Array | None:
    """Designed coefficients in the signal's dtype, as a device array (see :func:`jaxskill._checks.to_device`)."""
    return None if c is None else cast(jax.Array, to_device(np.asarray(c, x.dtype)))


@functools.partial(jax.jit, static_argnames=("ax", "padlen", "n_out"))
def _resample_kernel(x: jax.Array, sos: jax.Array | None, fs_in, fs_out, *, ax: int, padlen: int,
                     n_out: int) -> jax.Array:
    if sos is not None:
        x = _sosfiltfilt(sos.astype(x.dtype), x, ax, padlen)
    t = jnp.arange(x.shape[ax], dtype=x.dtype) / fs_in
    # in float32, k / fs_out can land an ulp past (n - 1) / fs_in, which interpolate would mark NaN
    t_new = jnp.minimum(jnp.arange(n_out, dtype=x.dtype) / fs_out, t[-1])
    return _interpolate(t_new, t, x, ax)

def _check_mvic(mvic, n_channels: int) -> jax.Array:
    mvic = as_float_array("mvic", mvic)
    if mvic.ndim > 1 or (mvic.ndim == 1 and mvic.shape[0] not in (1, n_channels)):
        raise ValueError(f"mvic must be a scalar or have shape ({n_channels},), got {mvic.shape}.")
    if is_concrete(mvic) and not bool(np.all(np.isfinite(mvic) & (np.asarray(mvic) > 0))):
        raise ValueError(f"mvic must be positive and finite, got {np.asarray(mvic)}.")
    return mvic
