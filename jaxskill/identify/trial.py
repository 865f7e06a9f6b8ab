"""Identification of one recording. :func:`identify` windows it
(:func:`~jaxskill.identify.windows.perturbation_windows`), fits ``f = M a + B v + K e`` per window
(:func:`~jaxskill.identify.ols.fit_impedance`), keeps the windows inside the record that pass
:func:`~jaxskill.identify.ols.qc_gates` and averages ``M``, ``B``, ``K`` over them per axis
(:class:`TrialImpedance`). :func:`identify_coupled` fits the coupled model ``f = M a + B v + K x`` with full 3x3
matrices instead, by least squares over the samples of all valid windows at once (:class:`CoupledImpedance`).

Both run as one jitted program per recording shapes and options (the QC thresholds and discard time traced).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .._checks import as_float_array, check_choice
from .ols import _MODELS, ImpedanceFit, _qc_kernel, fit_impedance
from .windows import _finite_discard, _window_config, _windows

__all__ = ["TrialImpedance", "identify", "CoupledImpedance", "identify_coupled"]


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
    check_choice("model", model, set(_MODELS))
    return _identify_kernel(rec, _window_config(rec, protocol, window_options), model,
                            _finite_discard(discard), as_float_array("min_peak_force", min_peak_force),
                            as_float_array("min_peak_disp", min_peak_disp))


@eqx.filter_jit
def _identify_kernel(rec, cfg: tuple, model: str, discard, min_peak_force, min_peak_disp) -> TrialImpedance:
    win = _windows(rec, discard, cfg, True)
    fit = fit_impedance(win.force, win.acc, win.vel, win.disp, model=model)
    # qc_gates' kernel: the thresholds are traced here (qc_gates itself takes Python floats)
    ok = win.valid & _qc_kernel(fit, win.force, win.disp, None, min_peak_force, min_peak_disp, model=model)
    onehot = jax.nn.one_hot(win.axis, 3, dtype=fit.K.dtype) * ok[:, None]
    count = jnp.sum(onehot, axis=0)

    def mean(p):
        total = jnp.sum(jnp.where(ok[:, None], p[:, None], 0.0) * onehot, axis=0)
        return jnp.where(count > 0, total / jnp.maximum(count, 1), jnp.nan)

    return TrialImpedance(fit, ok, win.axis, mean(fit.M), mean(fit.B), mean(fit.K),
                          count.astype(jnp.int32))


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
    return _coupled_kernel(rec, _window_config(rec, protocol, window_options), _finite_discard(discard))


@eqx.filter_jit
def _coupled_kernel(rec, cfg: tuple, discard) -> CoupledImpedance:
    win = _windows(rec, discard, cfg, False)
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
