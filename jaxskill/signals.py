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
"""

from __future__ import annotations

import functools
import math
from typing import Literal, cast, overload

import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal as sps

from ._checks import as_float_array, check_choice, check_positive, is_concrete, to_device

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


def _time_axis(x: jax.Array, axis: int | None) -> int:
    if axis is None:
        axis = 0 if x.ndim == 1 else x.ndim - 2
    if not -x.ndim <= axis < x.ndim:
        raise ValueError(f"axis {axis} is out of range for an array of shape {x.shape}.")
    return axis % x.ndim


# --------------------------------------------------------------------------- filter design


def butter(order: int, cutoff, fs: float, btype: str = "lowpass") -> np.ndarray:
    """Digital Butterworth filter as second-order sections.

    Args:
        order: filter order (a band-pass or band-stop of order N has 2N poles, as in scipy).
        cutoff: cutoff frequency in Hz, or ``(low, high)`` for band filters.
        fs: sample rate in Hz.
        btype: ``"lowpass"``, ``"highpass"``, ``"bandpass"`` or ``"bandstop"``.

    Returns:
        ``(n_sections, 6)`` float64 numpy array, usable by :func:`sosfilt` / :func:`sosfiltfilt`.
    """
    check_choice("btype", btype, {"lowpass", "highpass", "bandpass", "bandstop"})
    check_positive("fs", fs)
    if not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}.")
    edges = np.atleast_1d(np.asarray(cutoff, dtype=float))
    want = 2 if btype in ("bandpass", "bandstop") else 1
    if edges.size != want:
        raise ValueError(f"cutoff for a {btype} filter needs {want} frequency(ies), got {cutoff!r}.")
    if np.any(edges <= 0) or np.any(edges >= fs / 2):
        raise ValueError(f"cutoff must lie strictly between 0 and fs/2 = {fs / 2} Hz, got {cutoff!r}.")
    if want == 2 and edges[0] >= edges[1]:
        raise ValueError(f"cutoff (low, high) must have low < high, got {cutoff!r}.")
    return cast(np.ndarray, sps.butter(order, edges if want == 2 else edges[0], btype=btype, fs=fs, output="sos"))


def notch(freq: float, fs: float, quality: float = 30.0) -> np.ndarray:
    """Second-order IIR notch at `freq` Hz (mains hum removal) as one SOS row ``(1, 6)``."""
    check_positive("fs", fs)
    if not 0 < freq < fs / 2:
        raise ValueError(f"freq must lie strictly between 0 and fs/2 = {fs / 2} Hz, got {freq!r}.")
    b, a = sps.iirnotch(freq, quality, fs=fs)
    return np.concatenate([b, a])[None, :]


def _check_sos(sos) -> jax.Array:
    sos = as_float_array("sos", sos)
    if sos.ndim != 2 or sos.shape[1] != 6:
        raise ValueError(f"sos must have shape (n_sections, 6), got {sos.shape}.")
    return sos


# --------------------------------------------------------------------------- IIR filtering


def sosfilt_zi(sos) -> jax.Array:
    """Steady-state initial conditions per section for a unit step, ``(n_sections, 2)``.

    Same quantity as ``scipy.signal.sosfilt_zi``: for each section the state of the transposed
    direct form II after an infinitely long constant input, scaled by the gain of the preceding sections.
    """
    return _sosfilt_zi_kernel(_check_sos(sos))


@jax.jit
def _sosfilt_zi_kernel(sos: jax.Array) -> jax.Array:
    return _sosfilt_zi(sos)


def _sosfilt_zi(sos: jax.Array) -> jax.Array:
    b, a = sos[:, :3] / sos[:, 3:4], sos[:, 3:] / sos[:, 3:4]

    def one(b, a):
        # lfilter_zi: (I - companion(a).T) zi = b[1:] - a[1:] * b[0]
        companion_t = jnp.array([[-a[1], 1.0], [-a[2], 0.0]], dtype=a.dtype)
        lhs = jnp.eye(2, dtype=a.dtype) - companion_t
        rhs = b[1:] - a[1:] * b[0]
        return jnp.linalg.solve(lhs, rhs)

    zi = jax.vmap(one)(b, a)
    gains = jnp.sum(b, axis=1) / jnp.sum(a, axis=1)
    scale = jnp.concatenate([jnp.ones((1,), gains.dtype), jnp.cumprod(gains)[:-1]])
    return zi * scale[:, None]


def _sosfilt_time_first(sos: jax.Array, x: jax.Array, zi: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Filter ``x`` of shape ``(T, ...)`` with state ``zi`` of shape ``(n_sections, 2, ...)``."""
    b = sos[:, :3] / sos[:, 3:4]
    a = sos[:, 3:] / sos[:, 3:4]
    extra = (1,) * (x.ndim - 1)
    b = b.reshape(b.shape + extra)
    a = a.reshape(a.shape + extra)

    def step(z, xt):
        def section(carry, params):
            u, = carry
            bs, as_, zs = params
            y = bs[0] * u + zs[0]
            z0 = bs[1] * u - as_[1] * y + zs[1]
            z1 = bs[2] * u - as_[2] * y
            return (y,), jnp.stack([z0, z1])

        (y,), znew = jax.lax.scan(section, (xt,), (b, a, z))
        return znew, y

    zf, y = jax.lax.scan(step, zi, x)
    return y, zf


@overload
def sosfilt(sos, x, *, axis: int | None = None, zi=None, return_state: Literal[False] = False) -> jax.Array: ...


@overload
def sosfilt(sos, x, *, axis: int | None = None, zi=None,
            return_state: Literal[True]) -> tuple[jax.Array, jax.Array]: ...


@overload
def sosfilt(sos, x, *, axis: int | None = None, zi=None,
            return_state: bool) -> jax.Array | tuple[jax.Array, jax.Array]: ...


def sosfilt(sos, x, *, axis: int | None = None, zi=None,
            return_state: bool = False) -> jax.Array | tuple[jax.Array, jax.Array]:
    """Causal IIR filtering with cascaded second-order sections (transposed direct form II).

    Matches ``scipy.signal.sosfilt`` sample by sample.

    Args:
        sos: ``(n_sections, 6)`` coefficients, e.g. from :func:`butter`.
        x: signal ``(..., T, D)`` or ``(T,)``.
        axis: time axis (default: -2, or 0 for 1-D input).
        zi: optional initial state ``(n_sections, 2)`` broadcast over the other axes, or of shape
            ``(n_sections, 2, *other_axes)`` with the time axis removed.
        return_state: also return the final state.

    Returns:
        The filtered signal, same shape as ``x`` (and the final state if requested).
    """
    sos = _check_sos(sos)
    x = as_float_array("x", x, min_ndim=1)
    ax = _time_axis(x, axis)
    if zi is not None:
        zi = as_float_array("zi", zi)
        if zi.shape[:2] != (sos.shape[0], 2):
            raise ValueError(f"zi must start with shape ({sos.shape[0]}, 2), got {zi.shape}.")
        other = tuple(np.delete(np.asarray(x.shape), ax))
        zshape = zi.shape + (1,) * (2 + len(other) - zi.ndim)
        try:
            np.broadcast_shapes(zshape, (sos.shape[0], 2) + other)
        except ValueError:
            raise ValueError(f"zi of shape {zi.shape} does not broadcast to the state shape "
                             f"{(sos.shape[0], 2) + other}.") from None
    y, zf = _sosfilt_kernel(sos, x, zi, ax=ax)
    return (y, zf) if return_state else y


@functools.partial(jax.jit, static_argnames=("ax",))
def _sosfilt_kernel(sos: jax.Array, x: jax.Array, zi: jax.Array | None, *, ax: int) -> tuple[jax.Array, jax.Array]:
    xt = jnp.moveaxis(x, ax, 0)
    sos = sos.astype(xt.dtype)
    state_shape = (sos.shape[0], 2) + xt.shape[1:]
    if zi is None:
        z = jnp.zeros(state_shape, xt.dtype)
    else:
        z = zi.astype(xt.dtype)
        z = z.reshape(z.shape + (1,) * (len(state_shape) - z.ndim))
        z = jnp.broadcast_to(z, state_shape)
    y, zf = _sosfilt_time_first(sos, xt, z)
    return jnp.moveaxis(y, 0, ax), zf


def _default_padlen(sos: np.ndarray | jax.Array) -> int:
    sos = np.asarray(sos)
    ntaps = 2 * sos.shape[0] + 1
    ntaps -= min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return 3 * ntaps


def sosfiltfilt(sos, x, *, axis: int | None = None, padlen: int | None = None):
    """Zero-phase forward-backward filtering, equal to ``scipy.signal.sosfiltfilt`` (odd padding).

    The signal is extended by odd reflection of ``padlen`` samples at both ends, filtered forward
    and backward from steady-state initial conditions, and trimmed.

    Args:
        sos: ``(n_sections, 6)`` coefficients (concrete; they fix the default ``padlen``).
        x: signal ``(..., T, D)`` or ``(T,)`` with ``T > padlen``.
        axis: time axis (default: -2, or 0 for 1-D input).
        padlen: extension length (default scipy's ``3 * (2 * n_sections + 1 - trailing zeros)``).
    """
    sos_j = _check_sos(sos)
    x = as_float_array("x", x, min_ndim=1)
    ax = _time_axis(x, axis)
    n = _checked_padlen(sos, padlen, x.shape[ax])
    return _sosfiltfilt_kernel(sos_j, x, ax=ax, padlen=n)


def _checked_padlen(sos, padlen: int | None, length: int) -> int:
    n = _default_padlen(sos) if padlen is None else int(padlen)
    if n < 0:
        raise ValueError(f"padlen must be >= 0, got {n}.")
    if length <= n:
        raise ValueError(
            f"x must be longer than padlen = {n} samples along the time axis for sosfiltfilt, "
            f"got {length}."
        )
    return n


@functools.partial(jax.jit, static_argnames=("ax", "padlen"))
def _sosfiltfilt_kernel(sos: jax.Array, x: jax.Array, *, ax: int, padlen: int) -> jax.Array:
    return _sosfiltfilt(sos, x, ax, padlen)


def _sosfiltfilt(sos_j: jax.Array, x: jax.Array, ax: int, n: int) -> jax.Array:
    """The jnp work of :func:`sosfiltfilt` (inputs checked, ``n`` the pad length)."""
    xt = jnp.moveaxis(x, ax, 0)
    if n > 0:
        left = 2 * xt[:1] - xt[n:0:-1]
        right = 2 * xt[-1:] - xt[-2 : -(n + 2) : -1]
        ext = jnp.concatenate([left, xt, right], axis=0)
    else:
        ext = xt
    sos_j = sos_j.astype(ext.dtype)
    zi = _sosfilt_zi(sos_j)
    zi = zi.reshape(zi.shape + (1,) * (ext.ndim - 1))
    y, _ = _sosfilt_time_first(sos_j, ext, zi * ext[:1][None])
    y = y[::-1]
    y, _ = _sosfilt_time_first(sos_j, y, zi * y[:1][None])
    y = y[::-1]
    if n > 0:
        y = y[n:-n]
    return jnp.moveaxis(y, 0, ax)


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


def _check_mvic(mvic, n_channels: int) -> jax.Array:
    mvic = as_float_array("mvic", mvic)
    if mvic.ndim > 1 or (mvic.ndim == 1 and mvic.shape[0] not in (1, n_channels)):
        raise ValueError(f"mvic must be a scalar or have shape ({n_channels},), got {mvic.shape}.")
    if is_concrete(mvic) and not bool(np.all(np.isfinite(mvic) & (np.asarray(mvic) > 0))):
        raise ValueError(f"mvic must be positive and finite, got {np.asarray(mvic)}.")
    return mvic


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

