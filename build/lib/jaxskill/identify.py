"""Endpoint-impedance identification from perturbation experiments, and the wrist tools.

* :func:`fit_impedance`: batched weighted ordinary least squares of one axis,
  ``f = M a + B v + K e (+ offset)`` (Srivastava 2025 eq. 4, Zhang et al. 2025 eq. 6), or ``f = B v + K e`` (Zhang et
  al. 2025
  eq. 7), or ``f = K e``, with fit quality, conditioning and flags for windows that cannot be solved.
* :func:`qc_gates`: Srivastava's quality gates (non-positive parameters, peak force < 0.8 N, peak
  displacement < 2 mm).
* :func:`detect_onsets`, :func:`extract_windows`, :func:`perturbation_windows`: the windowing of
  both protocols (Srivastava 2025: 15 ms guard, 260 ms window, 25 ms pre-onset baseline, projection on the
  signed axis, 200 Hz; Zhang et al. 2025: the first 200 ms of each cycle).
* :func:`identify`: all of it for one recording, with a per-axis summary.
* :func:`fit_emg_stiffness`: ``K = T_K S + K0`` per axis (Zhang et al. 2025 eq. 8).
* Wrist (the wrist-stiffness paper): :func:`wrist_angles` (eq. 1), :func:`wrench_to_wrist` (eq. 2-3),
  :func:`fit_joint_impedance` (eq. 6-7) with a per-period mean torque.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from . import signals
from ._checks import as_float_array, check_choice, check_finite, check_positive, is_concrete

__all__ = [
    "ImpedanceFit",
    "fit_impedance",
    "qc_gates",
    "detect_onsets",
    "extract_windows",
    "Windows",
    "perturbation_windows",
    "TrialImpedance",
    "identify",
    "EmgStiffnessMap",
    "fit_emg_stiffness",
    "wrist_angles",
    "wrench_to_wrist",
    "JointImpedanceFit",
    "fit_joint_impedance",
    "PROTOCOLS",
    "CoupledImpedance",
    "identify_coupled",
]

_MODELS = {"mbk": ("M", "B", "K"), "bk": ("B", "K"), "k": ("K",)}


# --------------------------------------------------------------------------- least squares core


def _wls(cols, y, w, max_cond):
    """Batched weighted least squares with regressor columns ``cols`` (``p <= 4`` arrays ``(..., T)``).

    ``y`` is ``(..., T)``; ``w`` ``(..., T)`` weights, or None for all ones. Columns are scaled to unit
    weighted norm, so the normal matrix ``G`` has a unit diagonal; it is formed entry by entry and
    solved by a Cholesky factorization unrolled over the static ``p``, all elementwise over the batch
    (on CPU this is an order of magnitude faster than stacking the regressors and calling a batched
    matmul/LAPACK routine per window). A pivot below ``1 / max_cond^2`` (or ~100 eps) marks the window
    rank deficient; the pivot is floored so the returned parameters stay finite and the window is
    flagged. ``cond`` is the Frobenius condition number of the scaled regressors,
    ``sqrt(||G||_F ||G^-1||_F)``, within a factor ``sqrt(p)`` of the 2-norm one.
    """
    p = len(cols)
    dtype = y.dtype
    wsum = (lambda x: jnp.sum(x, axis=-1)) if w is None else (lambda x: jnp.sum(w * x, axis=-1))
    raw = [jnp.sqrt(wsum(c * c)) for c in cols]
    scale = [jnp.where(sc > 0, sc, 1.0) for sc in raw]
    G = [[None] * p for _ in range(p)]
    for i in range(p):
        G[i][i] = (raw[i] > 0).astype(dtype)  # 1 after scaling; 0 for an all-zero column
        for j in range(i):
            G[i][j] = G[j][i] = wsum(cols[i] * cols[j]) / (scale[i] * scale[j])
    rhs = [wsum(cols[i] * y) / scale[i] for i in range(p)]
    floor = max(1.0 / max_cond**2, 100 * float(jnp.finfo(dtype).eps))
    L = [[None] * p for _ in range(p)]
    ok = jnp.ones(y.shape[:-1], bool)
    for j in range(p):
        d = G[j][j] - sum((L[j][k] ** 2 for k in range(j)), jnp.zeros_like(G[j][j]))
        ok = ok & (d > floor)
        L[j][j] = jnp.sqrt(jnp.maximum(d, floor))
        for i in range(j + 1, p):
            L[i][j] = (G[i][j] - sum((L[i][k] * L[j][k] for k in range(j)), jnp.zeros_like(G[i][j]))) / L[j][j]
    z = []
    for i in range(p):
        z.append((rhs[i] - sum((L[i][k] * z[k] for k in range(i)), jnp.zeros_like(rhs[i]))) / L[i][i])
    b = [None] * p
    for i in reversed(range(p)):
        b[i] = (z[i] - sum((L[k][i] * b[k] for k in range(i + 1, p)), jnp.zeros_like(z[i]))) / L[i][i]
    beta = [b[i] / scale[i] for i in range(p)]
    # ||G^-1||_F through L^-1 (lower triangular), G^-1 = L^-T L^-1.
    linv = [[None] * p for _ in range(p)]
    for i in range(p):
        linv[i][i] = 1.0 / L[i][i]
        for j in range(i):
            linv[i][j] = -sum(L[i][k] * linv[k][j] for k in range(j, i)) / L[i][i]
    ginv_f2 = 0.0
    for i in range(p):
        for j in range(p):
            gij = sum(linv[k][i] * linv[k][j] for k in range(max(i, j), p))
            ginv_f2 = ginv_f2 + gij * gij
    g_f2 = sum(G[i][j] ** 2 for i in range(p) for j in range(p))
    cond = jnp.sqrt(jnp.sqrt(g_f2 * ginv_f2))
    # Residual sums from the moments already formed (no further pass over the samples):
    # ss_res = y'Wy - 2 beta'X'Wy + beta'X'WX beta, in the scaled coordinates b.
    n = jnp.full(y.shape[:-1], y.shape[-1], dtype) if w is None else jnp.sum(w, axis=-1)
    nn = jnp.maximum(n, 1.0)
    sum_y = wsum(y)
    yy = wsum(y * y)
    bgb = sum(b[i] * G[i][j] * b[j] for i in range(p) for j in range(p))
    ss_res = jnp.maximum(yy - 2 * sum(b[i] * rhs[i] for i in range(p)) + bgb, 0.0)
    ss_tot = jnp.maximum(yy - sum_y**2 / nn, 0.0)
    sum_r = sum_y - sum(beta[i] * wsum(cols[i]) for i in range(p))
    var_r = jnp.maximum(ss_res - sum_r**2 / nn, 0.0)
    safe_tot = jnp.where(ss_tot > 0, ss_tot, 1.0)
    r2 = jnp.where(ss_tot > 0, 1.0 - ss_res / safe_tot, jnp.nan)
    vaf = jnp.where(ss_tot > 0, 1.0 - var_r / safe_tot, jnp.nan)
    beta = jnp.stack(beta, axis=-1)
    ok = ok & (n >= p) & (cond < max_cond) & jnp.all(jnp.isfinite(beta), axis=-1)
    return beta, r2, vaf, cond, n, ok


class ImpedanceFit(eqx.Module):
    """Result of :func:`fit_impedance`; every field has the batch shape ``(...)``.

    ``M`` (kg), ``B`` (N s/m), ``K`` (N/m), ``offset`` (N; 0 unless fitted); parameters outside the
    model are 0. ``r2`` and ``vaf`` are the coefficient of determination and variance accounted for
    (fractions); ``cond`` the condition number of the column-scaled regressors; ``n`` the samples used;
    ``well_posed`` is False for windows with too few samples, rank deficiency (``cond > max_cond``, or
    beyond what the floating-point precision resolves) or non-finite results.
    """

    M: Float[Array, "..."]
    B: Float[Array, "..."]
    K: Float[Array, "..."]
    offset: Float[Array, "..."]
    r2: Float[Array, "..."]
    vaf: Float[Array, "..."]
    cond: Float[Array, "..."]
    n: Float[Array, "..."]
    well_posed: Bool[Array, "..."]


def fit_impedance(force, acc, vel, disp, *, model: str = "mbk", mask=None, fit_offset: bool = False,
                  max_cond: float = 1e6) -> ImpedanceFit:
    """Batched one-axis impedance regression ``f = M a + B v + K e (+ c)``.

    Args:
        force: ``(..., T)`` force along the perturbation axis, N.
        acc, vel, disp: ``(..., T)`` acceleration (m/s^2), velocity (m/s) and displacement (m) along it.
        model: ``"mbk"`` (Srivastava 2025 eq. 4 / Zhang et al. 2025 eq. 6), ``"bk"`` (Zhang et al. 2025
            eq. 7) or ``"k"``.
        mask: optional ``(..., T)`` boolean; False samples are ignored (padding, gaps).
        fit_offset: also fit a constant force ``c`` (use when the baseline was not removed).
        max_cond: condition number above which a window is flagged as not well posed.

    Returns:
        :class:`ImpedanceFit` with batch shape ``(...)``.

    Raises:
        ValueError: mismatched shapes, an unknown model, fewer samples than parameters, or NaN/inf
            in a sample that the mask keeps.
    """
    check_choice("model", model, set(_MODELS))
    check_positive("max_cond", max_cond)
    arrays = {name: as_float_array(name, a, min_ndim=1)
              for name, a in (("force", force), ("acc", acc), ("vel", vel), ("disp", disp))}
    shape = arrays["force"].shape
    for name, a in arrays.items():
        if a.shape != shape:
            raise ValueError(f"{name} must have the shape of force {shape}, got {a.shape}.")
    n_params = len(_MODELS[model]) + int(fit_offset)
    if shape[-1] < n_params:
        raise ValueError(
            f"force has {shape[-1]} samples per window, fewer than the {n_params} parameters of "
            f"model {model!r}{' with offset' if fit_offset else ''}."
        )
    dtype = jnp.result_type(*arrays.values())
    cols = {"M": "acc", "B": "vel", "K": "disp"}
    used = [cols[p] for p in _MODELS[model]]
    if mask is None:
        if all(is_concrete(arrays[name]) for name in ["force"] + used):
            for name in ["force"] + used:
                check_finite(name, arrays[name])
        else:  # under jit: one pass (NaN and inf survive the sum); the message names all candidates
            check_finite("force/acc/vel/disp", sum(arrays[name] for name in ["force"] + used))
        X = [arrays[c].astype(dtype) for c in used]
        y = arrays["force"].astype(dtype)
        w = None
    else:
        try:
            keep = jnp.broadcast_to(jnp.asarray(mask), shape).astype(bool)
        except ValueError:
            raise ValueError(f"mask must have (or broadcast to) the shape of force {shape}, "
                             f"got {jnp.shape(mask)}.") from None
        for name in ["force"] + used:
            check_finite(name, arrays[name], keep)
        # Masked-out samples may hold NaN (padding, gaps): zero them so they cannot leak.
        X = [jnp.where(keep, arrays[c], 0.0).astype(dtype) for c in used]
        y = jnp.where(keep, arrays["force"], 0.0).astype(dtype)
        w = keep.astype(dtype)
    if fit_offset:
        X.append(jnp.ones(shape, dtype) if w is None else w)
    beta, r2, vaf, cond, n, ok = _wls(X, y, w, max_cond)
    zero = jnp.zeros(shape[:-1], dtype)
    params = {p: beta[..., i] for i, p in enumerate(_MODELS[model])}
    return ImpedanceFit(
        M=params.get("M", zero), B=params.get("B", zero), K=params.get("K", zero),
        offset=beta[..., -1] if fit_offset else zero,
        r2=r2, vaf=vaf, cond=cond, n=n, well_posed=ok,
    )


def qc_gates(fit: ImpedanceFit, force, disp, *, model: str = "mbk", mask=None,
             min_peak_force: float = 0.8, min_peak_disp: float = 0.002) -> Bool[Array, "..."]:
    """Srivastava's quality gates as a boolean mask of accepted windows ``(...)``.

    A window passes when it is well posed, every fitted parameter of ``model`` is positive, the peak
    ``|force|`` reaches ``min_peak_force`` N and the peak ``|disp|`` reaches ``min_peak_disp`` m.
    """
    check_choice("model", model, set(_MODELS))
    force = as_float_array("force", force, min_ndim=1)
    disp = as_float_array("disp", disp, min_ndim=1)
    keep = jnp.ones(force.shape, bool) if mask is None else jnp.asarray(mask, bool)
    peak_f = jnp.max(jnp.where(keep, jnp.abs(force), 0.0), axis=-1)
    peak_e = jnp.max(jnp.where(keep, jnp.abs(disp), 0.0), axis=-1)
    positive = jnp.ones(fit.K.shape, bool)
    for p in _MODELS[model]:
        positive = positive & (getattr(fit, p) > 0)
    return fit.well_posed & positive & (peak_f >= min_peak_force) & (peak_e >= min_peak_disp)


# --------------------------------------------------------------------------- windowing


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
    if x.ndim == 2:
        x = x - jnp.mean(x[: max(1, int(baseline * fs))], axis=0)
    nb = max(1, int(round(baseline * fs)))
    csum = jnp.concatenate([jnp.zeros((1,) + x.shape[1:], x.dtype), jnp.cumsum(x, axis=0)])
    idx = jnp.arange(x.shape[0])
    lo = jnp.maximum(idx - nb, 0)
    base = (csum[idx] - csum[lo]) / jnp.maximum(idx - lo, 1).reshape((-1,) + (1,) * (x.ndim - 1))
    base = jnp.where((idx > 0).reshape((-1,) + (1,) * (x.ndim - 1)), base, x[:1])
    dev = x - base
    mag = jnp.linalg.norm(dev, axis=-1) if x.ndim == 2 else jnp.abs(dev)
    above = mag >= threshold
    rising = above & ~jnp.concatenate([jnp.zeros(1, bool), above[:-1]])
    gap = int(round(min_gap * fs))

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
    x = jnp.asarray(x)
    onset = jnp.asarray(onset)
    first = onset + start
    inside = (first >= 0) & (first + length <= x.shape[0])
    safe = jnp.clip(first, 0, x.shape[0] - length)

    def one(s):
        return jax.lax.dynamic_slice_in_dim(x, s, length, axis=0)

    return jax.vmap(one)(safe), inside


class Windows(eqx.Module):
    """Perturbation windows projected on their signed axis: ``(n, L)`` force (N), acc (m/s^2),
    vel (m/s), disp (m); ``axis``, ``sign`` ``(n,)``; ``valid`` ``(n,)`` windows inside the record
    and after the discarded lead-in; ``fs`` the window rate (Hz)."""

    force: Float[Array, "n L"]
    acc: Float[Array, "n L"]
    vel: Float[Array, "n L"]
    disp: Float[Array, "n L"]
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
        win, inside = extract_windows(x, onset, start, length)
        base, base_in = extract_windows(x, onset, -nb, nb)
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


class TrialImpedance(eqx.Module):
    """Identification of one recording.

    ``fits``: per-window :class:`ImpedanceFit` ``(n,)``; ``accepted``: ``(n,)`` windows inside the
    record that pass :func:`qc_gates`; ``axis``: ``(n,)``; ``M``, ``B``, ``K``: ``(3,)`` per-axis means over
    accepted windows (NaN for an axis with none); ``count``: ``(3,)`` accepted windows per axis.
    """

    fits: ImpedanceFit
    accepted: Bool[Array, " n"]
    axis: Int[Array, " n"]
    M: Float[Array, " 3"]
    B: Float[Array, " 3"]
    K: Float[Array, " 3"]
    count: Int[Array, " 3"]


def identify(rec, *, protocol: str | None = None, model: str = "mbk", discard: float = 0.0,
             min_peak_force: float = 0.8, min_peak_disp: float = 0.002, **window_options) -> TrialImpedance:
    """Window, fit and QC-gate one recording, and average per axis.

    Args:
        rec: recording with events (see :func:`perturbation_windows`).
        protocol: ``"sin2"`` (Zhang et al. 2025) or ``"pulses"`` (Srivastava 2025); default ``rec.protocol``.
        model: ``"mbk"``, ``"bk"`` or ``"k"``.
        discard: ignore onsets before this time, s.
        min_peak_force, min_peak_disp: QC gates (N, m).
        **window_options: overrides for :data:`PROTOCOLS`.
    """
    win = perturbation_windows(rec, protocol=protocol, discard=discard, **window_options)
    fit = fit_impedance(win.force, win.acc, win.vel, win.disp, model=model)
    ok = win.valid & qc_gates(fit, win.force, win.disp, model=model, min_peak_force=min_peak_force,
                              min_peak_disp=min_peak_disp)
    onehot = jax.nn.one_hot(win.axis, 3, dtype=fit.K.dtype) * ok[:, None]
    count = jnp.sum(onehot, axis=0)

    def mean(p):
        total = jnp.sum(jnp.where(ok[:, None], p[:, None], 0.0) * onehot, axis=0)
        return jnp.where(count > 0, total / jnp.maximum(count, 1), jnp.nan)

    return TrialImpedance(fit, ok, win.axis, mean(fit.M), mean(fit.B), mean(fit.K),
                          count.astype(jnp.int32))


# --------------------------------------------------------------------------- sEMG -> stiffness


class CoupledImpedance(eqx.Module):
    """Full endpoint impedance ``M, B, K`` ``(3, 3)`` (kg, N·s/m, N/m) from all windows together, the
    fit's ``r2`` ``(3,)`` per force axis and the number of windows used."""

    M: Float[Array, "3 3"]
    B: Float[Array, "3 3"]
    K: Float[Array, "3 3"]
    r2: Float[Array, " 3"]
    n_windows: Int[Array, ""]


def identify_coupled(rec, *, protocol: str | None = None, discard: float = 0.0, **window_options) -> CoupledImpedance:
    """The coupled model ``f = M a + B v + K x`` with full 3x3 matrices, fitted by least squares over the
    samples of every valid window at once (all perturbation directions excite all axes).

    Zhang et al. 2025 (section 2.2) decouples the axes because a coupled fit needs more data; pooling the
    windows of a whole trial provides it. Use it when the robot lets the hand move off the perturbed
    axis (force pulses through a compliant controller), where per-axis fits mix in the coupling.
    """
    win = perturbation_windows(rec, protocol=protocol, discard=discard, project=False, **window_options)
    w = win.valid.astype(win.force.dtype)[:, None]  # (n, 1) zero weight on invalid windows
    reg = jnp.concatenate([win.acc, win.vel, win.disp], axis=-1).reshape(-1, 9)  # (n L, 9)
    y = win.force.reshape(-1, 3)
    wt = jnp.broadcast_to(w, win.force.shape[:2]).reshape(-1, 1)
    scale = jnp.sqrt(jnp.sum(wt * reg**2, axis=0)) + 1e-30  # column scaling for conditioning
    theta, *_ = jnp.linalg.lstsq(wt * reg / scale, wt * y)
    theta = theta / scale[:, None]  # (9, 3): rows a, v, x; columns force axes
    resid = wt * (y - reg @ theta)
    y0 = wt * (y - jnp.sum(wt * y, 0) / jnp.maximum(jnp.sum(wt), 1.0))
    r2 = 1.0 - jnp.sum(resid**2, 0) / jnp.sum(y0**2, 0)
    mat = lambda k: theta[3 * k: 3 * k + 3].T  # noqa: E731  (force axis i, motion axis j)
    return CoupledImpedance(M=mat(0), B=mat(1), K=mat(2), r2=r2, n_windows=jnp.sum(win.valid))


class EmgStiffnessMap(eqx.Module):
    """``K = T_K S + K0`` per axis (Zhang et al. 2025 eq. 8): ``T_K``, ``K0`` ``(..., 3)`` in N/m, ``r2`` ``(...,
    3)``."""

    T_K: Float[Array, "... 3"]
    K0: Float[Array, "... 3"]
    r2: Float[Array, "... 3"]

    def __call__(self, S):
        """Stiffness ``(..., 3)`` for normalized sEMG ``S`` ``(...)``."""
        return self.T_K * jnp.asarray(S)[..., None] + self.K0


def fit_emg_stiffness(S, K, mask=None) -> EmgStiffnessMap:
    """Least-squares line ``K_axis = T_K S + K0`` for each of the 3 axes (Zhang et al. 2025 eq. 8, Table 2).

    Args:
        S: ``(..., n)`` preprocessed sEMG level of each observation (e.g. per trial or window).
        K: ``(..., n, 3)`` identified stiffness, N/m.
        mask: optional ``(..., n)`` or ``(..., n, 3)`` boolean of observations to use (NaN where False is
            allowed).
    """
    S = as_float_array("S", S, min_ndim=1)
    K = as_float_array("K", K, min_ndim=2)
    if K.shape[-1] != 3 or K.shape[:-1] != S.shape:
        raise ValueError(f"K must have shape {S.shape + (3,)} to match S {S.shape}, got {K.shape}.")
    if S.shape[-1] < 2:
        raise ValueError(f"S needs at least 2 observations to fit a line, got {S.shape[-1]}.")
    keep = jnp.ones(K.shape, bool) if mask is None else jnp.asarray(mask, bool)
    if keep.shape == S.shape:
        keep = jnp.broadcast_to(keep[..., None], K.shape)
    if keep.shape != K.shape:
        raise ValueError(f"mask must have shape {S.shape} or {K.shape}, got {keep.shape}.")
    check_finite("S", S, jnp.any(keep, axis=-1))
    check_finite("K", K, keep)
    Sb = jnp.broadcast_to(S[..., None], K.shape)
    fit = fit_impedance(
        jnp.moveaxis(K, -1, -2), jnp.zeros_like(jnp.moveaxis(K, -1, -2)),
        jnp.zeros_like(jnp.moveaxis(K, -1, -2)), jnp.moveaxis(Sb, -1, -2), model="k",
        mask=jnp.moveaxis(keep, -1, -2), fit_offset=True,
    )
    return EmgStiffnessMap(T_K=fit.K, K0=fit.offset, r2=fit.r2)


# --------------------------------------------------------------------------- wrist (the wrist-stiffness paper)


def wrist_angles(R) -> Float[Array, "... 3"]:
    """Wrist angles ``[q_RU, q_FE, q_PS]`` (rad) from the hand rotation ``R`` ``(..., 3, 3)`` (the wrist-stiffness
    paper eq. 1).

    ``q_RU = atan2(R13, R11)``, ``q_FE = arcsin(-R12)``, ``q_PS = atan2(-R32, R22)``: the sequence
    ``R = R_x(-q_PS) R_z(q_FE) R_y(q_RU)`` (PS most proximal, RU most distal).
    """
    R = as_float_array("R", R, min_ndim=2)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (..., 3, 3), got {R.shape}.")
    ru = jnp.arctan2(R[..., 0, 2], R[..., 0, 0])
    fe = jnp.arcsin(jnp.clip(-R[..., 0, 1], -1.0, 1.0))
    ps = jnp.arctan2(-R[..., 2, 1], R[..., 1, 1])
    return jnp.stack([ru, fe, ps], axis=-1)


def _skew(v):
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2)


def wrench_to_wrist(wrench, R, R0, delta) -> Float[Array, "... 6"]:
    """Loadcell wrench ``[F, T]`` ``(..., 6)`` to wrist coordinates (the wrist-stiffness paper eq. 2).

    ``F_W = R R0 F_L`` and ``T_W = R R0 [delta x] F_L + R R0 T_L``, with ``R`` ``(..., 3, 3)`` the hand
    rotation, ``R0`` ``(3, 3)`` the loadcell-to-hand rotation and ``delta`` ``(3,)`` the loadcell-to-hand
    displacement (m). The anatomical joint torques ``[T_RU, T_FE, T_PS]`` are ``out[..., 3:]`` (eq. 3).
    """
    wrench = as_float_array("wrench", wrench, min_ndim=1)
    R = as_float_array("R", R, min_ndim=2)
    R0 = as_float_array("R0", R0, min_ndim=2)
    delta = as_float_array("delta", delta, min_ndim=1)
    if wrench.shape[-1] != 6:
        raise ValueError(f"wrench must have shape (..., 6), got {wrench.shape}.")
    if R.shape[-2:] != (3, 3) or R0.shape[-2:] != (3, 3):
        raise ValueError(f"R and R0 must end in (3, 3), got {R.shape} and {R0.shape}.")
    if delta.shape[-1] != 3:
        raise ValueError(f"delta must have shape (3,), got {delta.shape}.")
    rr0 = R @ R0
    f_l, t_l = wrench[..., :3], wrench[..., 3:]
    f_w = jnp.einsum("...ij,...j->...i", rr0, f_l)
    t_w = jnp.einsum("...ij,...j->...i", rr0, jnp.cross(jnp.broadcast_to(delta, f_l.shape), f_l) + t_l)
    return jnp.concatenate([f_w, t_w], axis=-1)


class JointImpedanceFit(eqx.Module):
    """The wrist-stiffness paper eq. 6 / 7 result: ``k`` (N m/rad), ``b`` (N m s/rad; 0 for eq. 7), ``t_avg`` ``(...,
    P)``
    the mean torque of each period (N m), ``r2`` and ``well_posed`` flags (batch shape ``(...)``)."""

    k: Float[Array, "..."]
    b: Float[Array, "..."]
    t_avg: Float[Array, "... periods"]
    r2: Float[Array, "..."]
    well_posed: Bool[Array, "..."]


def fit_joint_impedance(torque, q, qdot=None, *, period: int | None = None) -> JointImpedanceFit:
    """Joint stiffness (and damping) from torque and angle, the wrist-stiffness paper eq. 6 (with ``qdot``) or eq. 7.

    ``T_i = T_avg + k q_i (+ b qdot_i)``, where ``T_avg`` is the mean torque over one period of the
    movement (it absorbs the overlaid torque ``T_0`` and ``k q_0``). With ``period`` (samples), each
    period gets its own ``T_avg`` (signals are de-meaned within each period before the pooled fit),
    which also removes slow drifts of a human's overlaid torque; without, one ``T_avg`` for the trial.

    Args:
        torque: ``(..., T)`` joint torque, N m.
        q: ``(..., T)`` joint angle, rad.
        qdot: optional ``(..., T)`` angular velocity, rad/s (eq. 6); None for the elastic model (eq. 7).
        period: samples per period, or None.
    """
    torque = as_float_array("torque", torque, min_ndim=1)
    q = as_float_array("q", q, min_ndim=1)
    if q.shape != torque.shape:
        raise ValueError(f"q must have the shape of torque {torque.shape}, got {q.shape}.")
    if qdot is not None:
        qdot = as_float_array("qdot", qdot, min_ndim=1)
        if qdot.shape != torque.shape:
            raise ValueError(f"qdot must have the shape of torque {torque.shape}, got {qdot.shape}.")
    n = torque.shape[-1]
    if period is None:
        period = n
    if not isinstance(period, (int, np.integer)) or not 3 <= period <= n:
        raise ValueError(f"period must be an integer number of samples in [3, {n}], got {period!r}.")
    n_periods = math.ceil(n / period)
    seg = jnp.arange(n) // period
    counts = jnp.bincount(seg, length=n_periods).astype(torque.dtype)

    def period_mean(x):
        sums = jnp.einsum("...t,tp->...p", x, jax.nn.one_hot(seg, n_periods, dtype=x.dtype))
        return sums / counts

    def demean(x):
        return x - period_mean(x)[..., seg]

    disp = demean(q)
    vel = demean(qdot) if qdot is not None else jnp.zeros_like(disp)
    fit = fit_impedance(demean(torque), jnp.zeros_like(disp), vel, disp,
                        model="bk" if qdot is not None else "k")
    t_avg = period_mean(torque) - fit.K[..., None] * period_mean(q)
    if qdot is not None:
        t_avg = t_avg - fit.B[..., None] * period_mean(qdot)
    return JointImpedanceFit(k=fit.K, b=fit.B, t_avg=t_avg, r2=fit.r2, well_posed=fit.well_posed)
