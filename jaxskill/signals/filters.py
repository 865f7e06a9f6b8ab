"""Filter design (scipy, a design-time constant) and IIR filtering by ``lax.scan``: ``sosfilt``, ``sosfiltfilt``."""

from __future__ import annotations

import functools
from typing import Literal, cast, overload

import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal as sps

from .._checks import as_float_array, check_choice, check_positive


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
