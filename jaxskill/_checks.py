"""Input checks shared by the kernels: clear errors at trace time, `eqx.error_if` under jit."""

from __future__ import annotations

from typing import TypeVar

import equinox as eqx
import jax
import jax.core
import jax.numpy as jnp
import numpy as np

_A = TypeVar("_A", jax.Array, np.ndarray)  # check_finite returns what it was given


def is_concrete(x) -> bool:
    """True when `x` holds values (not a tracer inside jit/vmap/grad)."""
    return not isinstance(x, jax.core.Tracer)


def as_float_array(name: str, x, *, min_ndim: int = 0) -> jax.Array:
    """Convert to a floating JAX array, raising TypeError/ValueError that name `name`.

    A concrete input is checked and converted on the host (numpy), so the check compiles nothing; a tracer
    (inside the caller's jit/vmap/grad) goes through `jnp`.
    """
    if x is None:
        raise TypeError(f"{name} must be an array, got None.")
    if type(x) in (int, float):  # a Python scalar stays weakly typed, as jnp.asarray makes it
        return jax.device_put(float(x))
    if isinstance(x, jax.core.Tracer):
        arr = x
    elif isinstance(x, jax.Array):
        arr = x
    else:
        try:
            arr = np.asarray(x)
        except jax.errors.TracerArrayConversionError:  # a list holding tracers
            arr = None
        except (TypeError, ValueError) as err:  # ragged lists, objects
            raise TypeError(f"{name} must be numeric, got {type(x).__name__}.") from err
        if arr is None or arr.dtype == object:
            try:
                arr = jnp.asarray(x)
            except TypeError as err:  # strings, objects
                raise TypeError(f"{name} must be numeric, got {type(x).__name__}.") from err
        elif arr.dtype.kind in "USV":
            raise TypeError(f"{name} must be numeric, got {type(x).__name__}.")
    if not (jnp.issubdtype(arr.dtype, jnp.floating) or jnp.issubdtype(arr.dtype, jnp.integer)):
        raise TypeError(f"{name} must be a real numeric array, got dtype {arr.dtype}.")
    if arr.ndim < min_ndim:
        raise ValueError(f"{name} must have at least {min_ndim} dimension(s), got shape {arr.shape}.")
    if isinstance(arr, np.ndarray):
        # host conversion to the default float (float32 unless x64), or the array's own float dtype
        dtype = arr.dtype if jnp.issubdtype(arr.dtype, jnp.floating) else jnp.result_type(float)
        return jax.device_put(arr.astype(jax.dtypes.canonicalize_dtype(dtype), copy=False))  # (jnp.asarray compiles)
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        if is_concrete(arr):
            return jax.device_put(np.asarray(arr).astype(jnp.result_type(float)))
        arr = arr.astype(jnp.result_type(float))
    return arr


def to_device(x):
    """A numpy (or nested-list) argument for a jitted kernel as a device array; JAX arrays, tracers, None and
    Python scalars unchanged.

    The kernels never receive numpy arrays: jit caches the transfer of a numpy argument by the object, and after
    a switch of ``jax_enable_x64`` a cached float32 copy reaches an executable compiled for float64 (jax 0.10:
    a lowering or runtime error). ``jax.device_put`` converts afresh (and compiles nothing, unlike
    ``jnp.asarray``).
    """
    if x is None or isinstance(x, (jax.Array, jax.core.Tracer, bool, int, float)):
        return x
    return jax.device_put(np.asarray(x))


def check_finite(name: str, x: _A, where: jax.Array | np.ndarray | None = None) -> _A:
    """Raise ValueError (concrete: JAX or numpy arrays, checked on the host) or a runtime error (traced) if `x` has
    NaN/inf where `where` holds; returns `x` (traced: carrying the check)."""
    if is_concrete(x) and (where is None or is_concrete(where)):
        # on the host: a concrete check compiles nothing (jnp here compiled a program per shape)
        bad = ~np.isfinite(np.asarray(x))
        if where is not None:
            bad = bad & np.asarray(where)
        if bool(np.any(bad)):
            raise ValueError(f"{name} contains {int(np.sum(bad))} non-finite value(s) (NaN or inf); clean or mask "
                             "them.")
        return x
    bad = ~jnp.isfinite(x)
    if where is not None:
        bad = bad & where
    return eqx.error_if(x, jnp.any(bad), f"{name} contains non-finite values (NaN or inf).")


def check_choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}.")


def check_positive(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}.")
