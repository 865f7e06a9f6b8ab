"""Perturbation windows. :func:`detect_onsets` finds rising crossings of ``|x - baseline| >= threshold`` (the
baseline is the mean over the preceding ``baseline`` s), at least ``min_gap`` s apart; :func:`extract_windows`
gathers ``x[onset + start : onset + start + length]`` per onset with static shapes; :func:`perturbation_windows`
cuts a recording the way both protocols do, with their settings in :data:`PROTOCOLS` (Srivastava 2025: 200 Hz,
15 ms guard, 260 ms window, 25 ms pre-onset baseline, 18 Hz low-pass; Zhang et al. 2025: the first 200 ms of
each cycle): resampling, zero-phase low-pass, Savitzky-Golay position, velocity and acceleration, the pre-onset
mean subtracted, and the projection ``x . (sign e_axis)`` on the signed perturbation axis (:class:`Windows`).

Each function checks its options on the host and runs one jitted kernel (sample counts static; thresholds and
the discard time traced; a protocol's settings static, since they fix filters and window lengths).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .. import signals
from .._checks import as_float_array, check_choice, to_device

__all__ = ["detect_onsets", "extract_windows", "Windows", "PROTOCOLS", "perturbation_windows"]


def detect_onsets(signal, fs: float, *, threshold: float, min_gap: float, max_events: int,
                  baseline: float = 0.025):
    """Rising threshold crossings of ``|signal - local baseline|``, at least ``min_gap`` s apart.

    Args:
        signal: ``(T,)`` or ``(T, D)`` (its Euclidean norm over D is used), e.g. the commanded or the
            measured force.
        fs: sample rate in Hz.
        threshold: crossing level in the signal's units.
        min_gap: refractory period in seconds.
        max_events: fixed number of output slots (static shapes).
        baseline: the baseline is the mean over this many seconds before each sample.

    Returns:
        ``(onset, valid)``: ``(max_events,)`` sample indices and a mask of the slots filled.
    """
    x = as_float_array("signal", signal, min_ndim=1)
    if x.ndim > 2:
        raise ValueError(f"signal must be (T,) or (T, D), got shape {x.shape}.")
    if not isinstance(max_events, (int, np.integer)) or max_events < 1:
        raise ValueError(f"max_events must be a positive integer, got {max_events!r}.")
    return _onsets_kernel(x, threshold, n_mean=max(1, int(baseline * fs)), nb=max(1, int(round(baseline * fs))),
                          gap=int(round(min_gap * fs)), max_events=int(max_events))


@functools.partial(jax.jit, static_argnames=("n_mean", "nb", "gap", "max_events"))
def _onsets_kernel(x, threshold, *, n_mean: int, nb: int, gap: int, max_events: int):
    if x.ndim == 2:
        x = x - jnp.mean(x[:n_mean], axis=0)
    csum = jnp.concatenate([jnp.zeros((1,) + x.shape[1:], x.dtype), jnp.cumsum(x, axis=0)])
    idx = jnp.arange(x.shape[0])
    lo = jnp.maximum(idx - nb, 0)
    base = (csum[idx] - csum[lo]) / jnp.maximum(idx - lo, 1).reshape((-1,) + (1,) * (x.ndim - 1))
    base = jnp.where((idx > 0).reshape((-1,) + (1,) * (x.ndim - 1)), base, x[:1])
    dev = x - base
    mag = jnp.linalg.norm(dev, axis=-1) if x.ndim == 2 else jnp.abs(dev)
    above = mag >= threshold
    rising = above & ~jnp.concatenate([jnp.zeros(1, bool), above[:-1]])

    def step(last, inp):
        i, r = inp
        accept = r & (i - last >= gap)
        return jnp.where(accept, i, last), accept

    _, accepted = jax.lax.scan(step, jnp.asarray(-(gap + 1)), (idx, rising))
    onset = jnp.nonzero(accepted, size=max_events, fill_value=-1)[0]
    return onset, onset >= 0


def extract_windows(x, onset, start: int, length: int):
    """Gather ``x[onset + start : onset + start + length]`` for each onset.

    Args:
        x: ``(T, ...)`` signal.
        onset: ``(n,)`` integer sample indices.
        start: offset of the window start from the onset, samples (negative for pre-onset baselines).
        length: window length, samples.

    Returns:
        ``(windows, inside)``: ``(n, length, ...)`` and ``(n,)`` True where the window lies in ``x``
        (windows that do not are filled from the clamped position and must be discarded).
    """
    if np.ndim(x) < 1 or np.ndim(onset) != 1:
        raise ValueError(f"x must have a time axis and onset be 1-D, got shapes {np.shape(x)} and {np.shape(onset)}.")
    if not isinstance(length, (int, np.integer)) or not 1 <= length <= np.shape(x)[0]:
        raise ValueError(f"length must be an integer in [1, {np.shape(x)[0]}], got {length!r}.")
    return _extract_kernel(to_device(x), to_device(onset), start, length=int(length))


@functools.partial(jax.jit, static_argnames=("length",))
def _extract_kernel(x, onset, start, *, length: int):
    return _extract_windows(x, onset, start, length)


def _extract_windows(x, onset, start, length: int):
    first = onset + start
    inside = (first >= 0) & (first + length <= x.shape[0])
    safe = jnp.clip(first, 0, x.shape[0] - length)

    def one(s):
        return jax.lax.dynamic_slice_in_dim(x, s, length, axis=0)

    return jax.vmap(one)(safe), inside


class Windows(eqx.Module):
    """Perturbation windows projected on their signed axis: ``(n, L)`` force (N), acc (m/s^2), vel (m/s),
    disp (m) (``(n, L, 3)`` unprojected); ``axis``, ``sign`` ``(n,)``; ``valid`` ``(n,)`` windows inside the record
    and after the discarded lead-in; ``fs`` the window rate (Hz)."""

    force: Float[Array, "n L *xyz"]
    acc: Float[Array, "n L *xyz"]
    vel: Float[Array, "n L *xyz"]
    disp: Float[Array, "n L *xyz"]
    axis: Int[Array, " n"]
    sign: Int[Array, " n"]
    valid: Bool[Array, " n"]
    fs: float = eqx.field(static=True)


# Per-protocol defaults: analysis rate, window start after onset and length, baseline, filters.
PROTOCOLS = {
    # Zhang et al. 2025: first 200 ms of each 1 s cycle at the native rate; moving-average smoothing of force and
    # position (a Savitzky-Golay fit of the same span, which also gives velocity and acceleration).
    # eq. 11 starts with a step in acceleration, which any smoothing filter smears over half its
    # span, so the window starts half a filter span (8 ms) after the onset and ends at 200 ms. The 15 ms
    # span balances the filter's curvature bias (longer) against acceleration noise (shorter); both
    # bias the regression (measured on synthetic trials with known impedance).
    "sin2": dict(rate=None, guard=0.008, window=0.192, baseline=0.025, lowpass=None, savgol=0.015),
    # Srivastava 2025: 200 Hz, 15 ms guard, 260 ms window, 25 ms baseline, 4th-order 18 Hz low-pass, 3rd-order
    # Savitzky-Golay derivatives.
    "pulses": dict(rate=200.0, guard=0.015, window=0.26, baseline=0.025, lowpass=18.0, savgol=0.045),
}


def perturbation_windows(rec, *, protocol: str | None = None, discard: float = 0.0, project: bool = True,
                         **overrides) -> Windows:
    """Cut a recording into baseline-corrected, axis-projected windows (Zhang et al. 2025 / Srivastava 2025).

    Steps: optional resampling to the protocol rate; zero-phase low-pass of force and position with the
    same filter (so both carry identical filtering and the regression stays unbiased); Savitzky-Golay
    (cubic) position, velocity and acceleration; windows from ``onset + guard`` of length ``window``;
    the mean over ``baseline`` s before the onset is subtracted from force, velocity, acceleration and
    position; projection on the signed perturbation axis.

    Args:
        rec: a :class:`jaxskill.io.Recording` with events (``event_time``, ``event_axis``, ``event_sign``).
        protocol: ``"sin2"`` or ``"pulses"`` (default: ``rec.protocol``).
        discard: windows whose onset is before this time (s) are marked invalid (Zhang et al. 2025 drops 5 s).
        project: False keeps all three axes: the window arrays are then ``(n, L, 3)`` (for
            :func:`identify_coupled`).
        **overrides: any of ``rate``, ``guard``, ``window``, ``baseline``, ``lowpass``, ``savgol``.
    """
    cfg = _window_config(rec, protocol, overrides)
    return _windows_kernel(rec, _finite_discard(discard), cfg, bool(project))


def _finite_discard(discard):
    """``discard`` as a float array; a concrete NaN or inf is refused (NaN compares False with every onset, so
    it would silently keep all windows)."""
    d = as_float_array("discard", discard)
    try:
        concrete = np.asarray(d)
    except jax.errors.TracerArrayConversionError:  # traced (under jit or vmap): checked by the caller's caller
        return d
    if not np.all(np.isfinite(concrete)):
        raise ValueError(f"discard must be a finite time in s, got {discard!r}.")
    return d


def _window_config(rec, protocol: str | None, overrides: dict) -> tuple:
    """The checked settings of :func:`perturbation_windows` as a sorted tuple of items (a static argument)."""
    protocol = protocol or rec.protocol
    check_choice("protocol", protocol, set(PROTOCOLS))
    cfg = dict(PROTOCOLS[protocol])
    for k in overrides:
        if k not in cfg:
            raise ValueError(f"unknown option {k!r}; expected some of {sorted(cfg)}.")
    cfg.update(overrides)
    if rec.event_time is None:
        raise ValueError("rec has no perturbation events (event_time/axis/sign); detect them with "
                         "detect_onsets and attach them, or pass a recording with events.")
    # Python floats: static under filter_jit (a numpy scalar would be traced)
    return tuple(sorted((k, None if v is None else float(v)) for k, v in cfg.items()))


def _windows(rec, discard, cfg_items: tuple, project: bool) -> Windows:
    """The body of :func:`perturbation_windows` (jitted by :data:`_windows_kernel`)."""
    cfg = dict(cfg_items)
    fs_in = rec.fs
    force, pos = rec.force, rec.position
    fs = fs_in
    if cfg["rate"] is not None and abs(cfg["rate"] - fs_in) > 1e-9:
        fs = float(cfg["rate"])
        force = signals.resample(force, fs_in, fs)
        pos = signals.resample(pos, fs_in, fs)
    if cfg["lowpass"] is not None:
        sos = signals.butter(4, cfg["lowpass"], fs)
        force = signals.sosfiltfilt(sos, force)
        pos = signals.sosfiltfilt(sos, pos)
    w = int(round(cfg["savgol"] * fs)) // 2 * 2 + 1
    w = max(w, 5)
    dt = 1.0 / fs
    force = signals.savgol(force, w, 3, 0, dt)
    vel = signals.savgol(pos, w, 3, 1, dt)
    acc = signals.savgol(pos, w, 3, 2, dt)
    pos = signals.savgol(pos, w, 3, 0, dt)

    onset = jnp.round((jnp.asarray(rec.event_time) - rec.time[0]) * fs).astype(jnp.int32)
    nb = max(1, int(round(cfg["baseline"] * fs)))
    start = int(round(cfg["guard"] * fs))
    length = int(round(cfg["window"] * fs))
    axis = jnp.asarray(rec.event_axis, jnp.int32)
    sign = jnp.asarray(rec.event_sign, jnp.int32)
    direction = jax.nn.one_hot(axis, 3, dtype=force.dtype) * sign[:, None]

    def cut(x):
        win, inside = _extract_windows(x, onset, start, length)
        base, base_in = _extract_windows(x, onset, -nb, nb)
        win = win - jnp.mean(base, axis=1, keepdims=True)
        if not project:
            return win, inside & base_in
        return jnp.einsum("nld,nd->nl", win, direction), inside & base_in

    f_w, ok = cut(force)
    a_w, _ = cut(acc)
    v_w, _ = cut(vel)
    e_w, _ = cut(pos)
    valid = ok & (jnp.asarray(rec.event_time) >= discard)
    return Windows(f_w, a_w, v_w, e_w, axis, sign, valid, fs)


# the protocol settings and rec.fs are static (they set the filters and the window lengths); the recording's
# arrays and discard are traced
_windows_kernel = eqx.filter_jit(_windows)
