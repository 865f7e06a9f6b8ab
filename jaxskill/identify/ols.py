"""The least-squares core of impedance identification. :func:`fit_impedance` regresses the force along one axis
on the motion, ``f = M a + B v + K e (+ c)`` (Srivastava 2025 eq. 4, Zhang et al. 2025 eq. 6), ``f = B v + K e``
(Zhang et al. 2025 eq. 7) or ``f = K e``, for a whole batch of windows at once by weighted least squares: the
normal equations ``G b = X^T W y`` of the unit-scaled columns, solved by a Cholesky factorization unrolled over
the (at most 4) parameters, with ``r2``, the variance accounted for, the condition number ``sqrt(||G||_F
||G^-1||_F)`` and a flag for windows that cannot be solved (:class:`ImpedanceFit`). :func:`qc_gates` applies
Srivastava's quality gates: a well-posed fit, positive parameters, peak force >= 0.8 N, peak displacement >= 2 mm.

Both check their inputs on the host and run one jitted kernel (one compile per shapes, model and options).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from .._checks import as_float_array, check_choice, check_finite, check_positive, is_concrete, to_device

__all__ = ["ImpedanceFit", "fit_impedance", "qc_gates"]

_MODELS = {"mbk": ("M", "B", "K"), "bk": ("B", "K"), "k": ("K",)}


def _wls(cols, y, w, floor, max_cond):
    """Batched weighted least squares with regressor columns ``cols`` (``p <= 4`` arrays ``(..., T)``).

    ``y`` is ``(..., T)``; ``w`` ``(..., T)`` weights, or None for all ones. Columns are scaled to unit
    weighted norm, so the normal matrix ``G`` has a unit diagonal; it is formed entry by entry and
    solved by a Cholesky factorization unrolled over the static ``p``, all elementwise over the batch
    (on CPU this is an order of magnitude faster than stacking the regressors and calling a batched
    matmul/LAPACK routine per window). A pivot below ``1 / max_cond^2`` (or ~100 eps) marks the window
    rank deficient; the pivot is floored so the returned parameters stay finite and the window is
    flagged (``floor`` is that threshold, from the caller). ``cond`` is the Frobenius condition number of
    the scaled regressors, ``sqrt(||G||_F ||G^-1||_F)``, within a factor ``sqrt(p)`` of the 2-norm one.
    """
    p = len(cols)
    dtype = y.dtype
    wsum = (lambda x: jnp.sum(x, axis=-1)) if w is None else (lambda x: jnp.sum(w * x, axis=-1))
    raw = [jnp.sqrt(wsum(c * c)) for c in cols]
    scale = [jnp.where(sc > 0, sc, 1.0) for sc in raw]
    # The matrices are dicts keyed by (row, column), filled entry by entry (only the entries used are formed).
    G: dict[tuple[int, int], Array] = {}
    for i in range(p):
        G[i, i] = (raw[i] > 0).astype(dtype)  # 1 after scaling; 0 for an all-zero column
        for j in range(i):
            G[i, j] = G[j, i] = wsum(cols[i] * cols[j]) / (scale[i] * scale[j])
    rhs = [wsum(cols[i] * y) / scale[i] for i in range(p)]
    L: dict[tuple[int, int], Array] = {}  # lower triangular
    ok = jnp.ones(y.shape[:-1], bool)
    for j in range(p):
        d = G[j, j] - sum((L[j, k] ** 2 for k in range(j)), jnp.zeros_like(G[j, j]))
        ok = ok & (d > floor)
        L[j, j] = jnp.sqrt(jnp.maximum(d, floor))
        for i in range(j + 1, p):
            L[i, j] = (G[i, j] - sum((L[i, k] * L[j, k] for k in range(j)), jnp.zeros_like(G[i, j]))) / L[j, j]
    z: list[Array] = []
    for i in range(p):
        z.append((rhs[i] - sum((L[i, k] * z[k] for k in range(i)), jnp.zeros_like(rhs[i]))) / L[i, i])
    b: dict[int, Array] = {}  # filled from the last entry back
    for i in reversed(range(p)):
        b[i] = (z[i] - sum((L[k, i] * b[k] for k in range(i + 1, p)), jnp.zeros_like(z[i]))) / L[i, i]
    beta = [b[i] / scale[i] for i in range(p)]
    # ||G^-1||_F through L^-1 (lower triangular), G^-1 = L^-T L^-1.
    linv: dict[tuple[int, int], Array] = {}
    for i in range(p):
        linv[i, i] = 1.0 / L[i, i]
        for j in range(i):
            linv[i, j] = -sum(L[i, k] * linv[k, j] for k in range(j, i)) / L[i, i]
    ginv_f2 = 0.0
    for i in range(p):
        for j in range(p):
            gij = sum(linv[k, i] * linv[k, j] for k in range(max(i, j), p))
            ginv_f2 = ginv_f2 + gij * gij
    g_f2 = sum(G[i, j] ** 2 for i in range(p) for j in range(p))
    cond = jnp.sqrt(jnp.sqrt(g_f2 * ginv_f2))
    # Residual sums from the moments already formed (no further pass over the samples):
    # ss_res = y'Wy - 2 beta'X'Wy + beta'X'WX beta, in the scaled coordinates b.
    n = jnp.full(y.shape[:-1], y.shape[-1], dtype) if w is None else jnp.sum(w, axis=-1)
    nn = jnp.maximum(n, 1.0)
    sum_y = wsum(y)
    yy = wsum(y * y)
    bgb = sum(b[i] * G[i, j] * b[j] for i in range(p) for j in range(p))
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
        else:  # under jit: one pass (NaN and inf survive the sum); the message names all candidates. The check
            # is tied to the force the kernel reads, or XLA would drop it as unused
            total = sum((arrays[name] for name in used), arrays["force"])
            arrays["force"] = eqx.error_if(arrays["force"], ~jnp.all(jnp.isfinite(total)),
                                           "force/acc/vel/disp contain non-finite values (NaN or inf).")
        keep = None
    else:
        try:
            if is_concrete(mask):
                keep = np.broadcast_to(np.asarray(mask), shape).astype(bool)
            else:
                keep = jnp.broadcast_to(jnp.asarray(mask), shape).astype(bool)
        except ValueError:
            raise ValueError(f"mask must have (or broadcast to) the shape of force {shape}, "
                             f"got {np.shape(mask)}.") from None
        for name in ["force"] + used:
            arrays[name] = check_finite(name, arrays[name], keep)  # traced: the error travels with the array
    floor = max(1.0 / max_cond**2, 100 * float(jnp.finfo(dtype).eps))
    return _fit_kernel(arrays["force"], arrays["acc"], arrays["vel"], arrays["disp"], to_device(keep), floor, max_cond,
                       model=model, fit_offset=bool(fit_offset))


@functools.partial(jax.jit, static_argnames=("model", "fit_offset"))
def _fit_kernel(force, acc, vel, disp, keep, floor, max_cond, *, model: str, fit_offset: bool) -> ImpedanceFit:
    """The jnp work of :func:`fit_impedance` (inputs checked; ``keep`` the broadcast mask or None)."""
    arrays = {"force": force, "acc": acc, "vel": vel, "disp": disp}
    shape = force.shape
    dtype = jnp.result_type(*arrays.values())
    cols = {"M": "acc", "B": "vel", "K": "disp"}
    used = [cols[p] for p in _MODELS[model]]
    if keep is None:
        X = [arrays[c].astype(dtype) for c in used]
        y = arrays["force"].astype(dtype)
        w = None
    else:
        # Masked-out samples may hold NaN (padding, gaps): zero them so they cannot leak.
        X = [jnp.where(keep, arrays[c], 0.0).astype(dtype) for c in used]
        y = jnp.where(keep, arrays["force"], 0.0).astype(dtype)
        w = keep.astype(dtype)
    if fit_offset:
        X.append(jnp.ones(shape, dtype) if w is None else w)
    beta, r2, vaf, cond, n, ok = _wls(X, y, w, floor, max_cond)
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
    if mask is not None:
        mask = np.asarray(mask, bool) if is_concrete(mask) else jnp.asarray(mask, bool)
    return _qc_kernel(fit, force, disp, to_device(mask), min_peak_force, min_peak_disp, model=model)


@functools.partial(jax.jit, static_argnames=("model",))
def _qc_kernel(fit: ImpedanceFit, force, disp, mask, min_peak_force, min_peak_disp, *, model: str):
    keep = jnp.ones(force.shape, bool) if mask is None else mask
    peak_f = jnp.max(jnp.where(keep, jnp.abs(force), 0.0), axis=-1)
    peak_e = jnp.max(jnp.where(keep, jnp.abs(disp), 0.0), axis=-1)
    positive = jnp.ones(fit.K.shape, bool)
    for p in _MODELS[model]:
        positive = positive & (getattr(fit, p) > 0)
    return fit.well_posed & positive & (peak_f >= min_peak_force) & (peak_e >= min_peak_disp)
