"""Preprocessing of demonstrations for the BP-AR-HMM (section IV-B of the adaptive-skills paper).

Gaussian smoothing (which also band-limits before subsampling), subsampling to the model rate (20 Hz),
zero mean and unit variance of the first differences per channel (pooled over demonstrations), and the
VAR regressors the sampler and the prior are built from.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._checks import as_float_array, check_positive


class Preprocessed(NamedTuple):
    """Demonstrations as the sampler sees them.

    ``data`` ``(N, T, D)`` normalized, zero after each demonstration's end; ``mask`` ``(N, T)`` True on
    real samples; ``lengths`` ``(N,)`` samples per demonstration at ``fs`` Hz (the model rate);
    ``mean``, ``scale`` ``(D,)``: ``data = (smoothed - mean) / scale``; ``input_fs`` and ``input_lengths``
    ``(N,)`` describe the input."""

    data: np.ndarray
    mask: np.ndarray
    lengths: np.ndarray
    fs: float
    mean: np.ndarray
    scale: np.ndarray
    input_fs: float
    input_lengths: np.ndarray


def _as_demo_list(demos, lengths):
    """A list of ``(T_i, D)`` float arrays from a list or a padded ``(N, T, D)`` array + ``lengths``."""
    if isinstance(demos, (list, tuple)):
        if lengths is not None:
            raise ValueError("lengths is only used with a padded (N, T, D) array of demos, got a list.")
        if len(demos) == 0:
            raise ValueError("demos must hold at least one demonstration, got an empty list.")
        out = []
        for i, d in enumerate(demos):
            a = np.asarray(as_float_array(f"demos[{i}]", d), dtype=np.float64)
            if a.ndim == 1:
                a = a[:, None]
            if a.ndim != 2:
                raise ValueError(f"demos[{i}] must have shape (T, D), got {a.shape}.")
            out.append(a)
    else:
        arr = np.asarray(as_float_array("demos", demos), dtype=np.float64)
        if arr.ndim != 3:
            raise ValueError(f"demos must be a list of (T_i, D) arrays or a padded (N, T, D) array, got shape "
                             f"{arr.shape}.")
        if lengths is None:
            lengths = np.full(arr.shape[0], arr.shape[1])
        lengths = np.asarray(lengths)
        if lengths.shape != (arr.shape[0],) or not np.issubdtype(lengths.dtype, np.integer):
            raise ValueError(f"lengths must be {arr.shape[0]} integers (one per demo), got {lengths!r}.")
        if np.any(lengths < 1) or np.any(lengths > arr.shape[1]):
            raise ValueError(f"lengths must lie in [1, {arr.shape[1]}], got {lengths.tolist()}.")
        out = [arr[i, : int(n)] for i, n in enumerate(lengths)]
    widths = [a.shape[1] for a in out]
    if len(set(widths)) > 1:
        j = next(i for i, w in enumerate(widths) if w != widths[0])
        raise ValueError(f"all demos must have the same number of channels; demos[0] has {widths[0]}, "
                         f"demos[{j}] has {widths[j]}.")
    for i, a in enumerate(out):
        bad = int(np.sum(~np.isfinite(a)))
        if bad:
            raise ValueError(f"demos[{i}] contains {bad} non-finite value(s) (NaN or inf); clean or trim them.")
    return out


def _gaussian_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along time of ``x`` ``(T, D)``, ``sigma`` in samples; the kernel is renormalized
    near the ends (no zero-padding bias)."""
    if sigma <= 0:
        return x
    r = max(1, int(math.ceil(3.0 * sigma)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    num = np.stack([np.convolve(c, k, mode="same") for c in x.T], axis=1)
    den = np.convolve(np.ones(x.shape[0]), k, mode="same")
    return num / den[:, None]


def preprocess(demos, fs: float, *, lengths=None, target_fs: float = 20.0, smooth: float | None = 0.05,
               ar_order: int = 1) -> Preprocessed:
    """Prepare demonstrations for the BP-AR-HMM as the adaptive-skills paper (section IV-B) and Fox et al. do.

    Steps: Gaussian smoothing of standard deviation ``sqrt(smooth^2 + (0.5 / target_fs)^2)`` s (the second
    term band-limits before subsampling; only ``smooth`` when ``fs <= target_fs``), subsampling to
    ``target_fs`` by linear interpolation at ``t = k / target_fs``, then per channel zero mean and unit
    variance of the first differences, both pooled over all demonstrations. A channel whose first
    differences are all zero keeps scale 1.

    Args:
        demos: a list of ``(T_i, D)`` arrays, or a padded ``(N, T, D)`` array with ``lengths``.
        fs: input sample rate, Hz.
        lengths: ``(N,)`` valid samples per demonstration of a padded array.
        target_fs: model rate, Hz (20 in the adaptive-skills paper); never above ``fs``.
        smooth: smoothing standard deviation in s (``None`` or 0: none beyond the anti-aliasing).
        ar_order: VAR order ``r``; each demonstration must keep at least ``r + 4`` samples.

    Returns:
        :class:`Preprocessed` (numpy, float64: this runs once, on ragged input, outside any jit).
    """
    check_positive("fs", fs)
    check_positive("target_fs", target_fs)
    if smooth is not None and (not np.isfinite(smooth) or smooth < 0):
        raise ValueError(f"smooth must be None or a non-negative number of seconds, got {smooth!r}.")
    if not isinstance(ar_order, (int, np.integer)) or ar_order < 1:
        raise ValueError(f"ar_order must be a positive integer, got {ar_order!r}.")
    raw = _as_demo_list(demos, lengths)
    model_fs = float(min(fs, target_fs))
    sigma_s = math.sqrt((smooth or 0.0) ** 2 + ((0.5 / target_fs) ** 2 if fs > target_fs else 0.0))
    out = []
    for i, a in enumerate(raw):
        n_out = int(math.floor((a.shape[0] - 1) / fs * model_fs + 1e-9)) + 1
        need = ar_order + 4
        if n_out < need:
            raise ValueError(f"demos[{i}] is too short to hold one segment: {a.shape[0]} samples at {fs} Hz give "
                             f"{n_out} at {model_fs} Hz, expected at least {need} (ar_order + 4).")
        x = _gaussian_smooth(a, sigma_s * fs)
        t = np.arange(a.shape[0]) / fs
        t_new = np.minimum(np.arange(n_out) / model_fs, t[-1])
        out.append(np.stack([np.interp(t_new, t, c) for c in x.T], axis=1))
    cat = np.concatenate(out)
    mean = cat.mean(0)
    dif = np.concatenate([np.diff(o, axis=0) for o in out])
    sd = dif.std(0)
    scale = np.where(sd > 0, sd, 1.0)
    n_len = np.array([o.shape[0] for o in out])
    t_max = int(n_len.max())
    data = np.zeros((len(out), t_max, cat.shape[1]))
    mask = np.zeros((len(out), t_max), bool)
    for i, o in enumerate(out):
        data[i, : o.shape[0]] = (o - mean) / scale
        mask[i, : o.shape[0]] = True
    return Preprocessed(data, mask, n_len, model_fs, mean, scale, float(fs), np.array([a.shape[0] for a in raw]))


def _regressors(data, mask, r: int, bias: bool):
    """``(x, y, valid)``: ``y_t = data_{t+r}``, ``x_t = [data_{t+r-1} .. data_t, 1]`` ``(N, T - r, m)``."""
    n, t, d = data.shape
    y = data[:, r:]
    lags = [data[:, r - j : t - j] for j in range(1, r + 1)]
    if bias:
        lags.append(np.ones((n, t - r, 1)))
    return np.concatenate(lags, axis=-1), y, mask[:, r:]
