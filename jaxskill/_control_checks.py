"""Input checks of :mod:`jaxskill.control`: shapes at trace time, gain values on the host when concrete and
by ``eqx.error_if`` when traced, and the jitted-kernel pattern of its public laws."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._checks import as_float_array, is_concrete


def _dtype(*arrays) -> jnp.dtype:
    return jnp.result_type(*arrays)


def _shaped(name: str, x, shape: tuple, dtype) -> jax.Array:
    """``x`` as a ``dtype`` array of exactly ``shape`` (ValueError naming both shapes otherwise)."""
    arr = as_float_array(name, x)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}.")
    return arr.astype(dtype)


def _jacobian(jac) -> jax.Array:
    jac = as_float_array("jac", jac)
    if jac.ndim != 2 or 0 in jac.shape:
        raise ValueError(f"jac must be a 2-D (m, n) matrix (task rows, joint columns), got shape {jac.shape}.")
    return jac


def _host(name: str, x):
    """An argument for a kernel: JAX arrays (traced or not), Python scalars and None as they are (a Python
    scalar stays weakly typed), anything else as a NumPy array; TypeError naming ``name`` for non-numbers.
    Converting in the kernel, not with ``jnp.asarray`` here, compiles nothing (``jnp.asarray`` of a NumPy
    array compiles a conversion program per shape)."""
    if x is None or isinstance(x, (jax.Array, int, float)):
        return x
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be numeric, got {type(x).__name__}.") from err
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"{name} must be a real numeric array, got dtype {arr.dtype}.")
    return arr


def _precheck(**gains) -> frozenset:
    """Check the values of the concrete gains ``name=(value, strict)`` on the host, as :func:`_check_sign`
    does (ValueError); returns the names checked, which the kernel then leaves alone. Traced values (and
    ones of a shape the kernel will reject) are left to the kernel (``eqx.error_if`` / its shape errors)."""
    done = []
    for name, (value, strict) in gains.items():
        if value is None or not is_concrete(value):
            continue
        a = np.asarray(value, np.float64)
        if a.ndim > 2 or (a.ndim == 2 and a.shape[0] != a.shape[1]):
            continue
        _check_sign(name, a, strict=strict)
        done.append(name)
    return frozenset(done)


def _check_sign(name: str, g, *, strict: bool, checked: frozenset = frozenset()):
    """Non-negative (``strict``: positive) entries; a 2-D gain needs a PSD (PD) symmetric part.

    Concrete values raise ValueError. Traced ones go through ``eqx.error_if``; for a traced matrix only
    its diagonal is tested (a cheap necessary condition: no eigendecomposition in the control loop).
    Names in ``checked`` were checked on the host already (:func:`_precheck`) and pass unchanged.
    """
    if name in checked:
        return g
    word = "positive" if strict else "non-negative"
    if is_concrete(g):
        a = np.asarray(g, np.float64)
        if a.ndim == 2:
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} must be finite, got {a}.")
            eig = np.linalg.eigvalsh(0.5 * (a + a.T))
            # a PSD matrix built in floating point (e.g. J^T K J) may show eigenvalues of -eps * scale
            tol = 1e-6 * max(1.0, float(np.max(np.abs(eig))))
            ok = eig.min() > 0 if strict else eig.min() >= -tol
            if not ok:
                kind = "positive-definite" if strict else "positive semi-definite"
                raise ValueError(f"{name} must have a {kind} symmetric part, got eigenvalues {eig}.")
        elif not np.all(a > 0 if strict else a >= 0):  # also rejects NaN
            raise ValueError(f"{name} must be {word} and finite, got {a}.")
        return g
    entries = jnp.diagonal(g) if g.ndim == 2 else g
    bad = ~(entries > 0) if strict else ~(entries >= 0)
    return eqx.error_if(g, jnp.any(bad), f"{name} must be {word} (and finite).")


def _scalar(name: str, x, dtype, *, strict: bool, checked: frozenset = frozenset()) -> jax.Array:
    arr = as_float_array(name, x)
    if arr.ndim != 0:
        raise ValueError(f"{name} must be a scalar, got shape {arr.shape}.")
    return _check_sign(name, arr.astype(dtype), strict=strict, checked=checked)


def _gain(name: str, g, d: int, dtype, *, strict: bool = False, checked: frozenset = frozenset()) -> jax.Array:
    """A gain for a ``d``-vector: scalar (isotropic), ``(d,)`` (diagonal) or ``(d, d)`` (full matrix)."""
    arr = as_float_array(name, g)
    if arr.shape not in ((), (d,), (d, d)):
        raise ValueError(f"{name} must have shape (), ({d},) or ({d}, {d}), got {arr.shape}.")
    return _check_sign(name, arr.astype(dtype), strict=strict, checked=checked)


def _diag_gain(name: str, g, m: int, dtype, per: str = "task axis", checked: frozenset = frozenset()) -> jax.Array:
    """A diagonal gain: scalar or ``(m,)`` (one entry per ``per``), non-negative."""
    arr = as_float_array(name, g)
    if arr.shape not in ((), (m,)):
        raise ValueError(f"{name} must have shape () or ({m},) (one entry per {per}), got {arr.shape}.")
    return _check_sign(name, arr.astype(dtype), strict=False, checked=checked)


# Every public law is a thin host-side wrapper over one module-level jitted kernel: called eagerly it is one
# compiled program per argument shapes and dtypes (op by op it compiled ~10-60 small ones); under the
# caller's jit/vmap/grad the kernel is inlined into the caller's program. The wrapper converts nothing
# (:func:`_host`), checks the concrete gains' values on the host (:func:`_precheck`) and tells the kernel
# which ones it checked (``checked``, static); shape errors are raised while the kernel is traced.
def _kernel(*static: str):
    return lambda impl: jax.jit(impl, static_argnames=("checked",) + static)
