"""Input checks shared by the alignment kernels: series, sets and pairs of sequences, lengths, padding."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import as_float_array, check_finite, is_concrete


def _as_series(name: str, x) -> jax.Array:
    """One ``(T, D)`` float array (``(T,)`` is one channel)."""
    x = as_float_array(name, x, min_ndim=1)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"{name} must be one sequence of shape (T, D) or (T,), got shape {x.shape}.")
    if x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"{name} must have at least one sample and one channel, got shape {x.shape}.")
    return x


def _as_sequences(name: str, x) -> jax.Array:
    """A ``(..., T, D)`` float array (``(T,)`` is one channel)."""
    x = as_float_array(name, x, min_ndim=1)
    if x.ndim == 1:
        x = x[:, None]
    if x.shape[-2] == 0 or x.shape[-1] == 0:
        raise ValueError(f"{name} must have at least one sample and one channel, got shape {x.shape}.")
    return x


def _as_lengths(name: str, value, n: int, batch: tuple) -> jax.Array:
    """Valid lengths as int32 ``(B,)`` over the flattened batch; ``None`` means all ``n`` samples."""
    if value is None:
        return jnp.full((math.prod(batch),), n, jnp.int32)
    arr = jnp.asarray(value)
    if not jnp.issubdtype(arr.dtype, jnp.integer):
        raise TypeError(f"{name} must be an integer (array), got dtype {arr.dtype}.")
    if is_concrete(arr) and arr.size and not (1 <= int(jnp.min(arr)) and int(jnp.max(arr)) <= n):
        raise ValueError(f"{name} must lie in [1, {n}] (the padded length), got {np.asarray(arr)}.")
    return jnp.broadcast_to(arr, batch).reshape(-1).astype(jnp.int32)


def _mask_rows(name: str, x: jax.Array, n_valid: jax.Array) -> jax.Array:
    """For ``x`` ``(B, T, D)``: check the valid rows are finite and zero the padding (so that NaN
    padding cannot reach a gradient)."""
    valid = (jnp.arange(x.shape[1], dtype=jnp.int32)[None, :] < n_valid[:, None])[..., None]
    x = check_finite(name, x, valid)
    return jnp.where(valid, x, jnp.zeros((), x.dtype))


def _pair(x, y, x_len, y_len):
    """Validated ``x`` ``(B, n, D)``, ``y`` ``(B, m, D)``, lengths ``(B,)`` and the batch shape."""
    x, y = _as_sequences("x", x), _as_sequences("y", y)
    if x.shape[-1] != y.shape[-1]:
        raise ValueError(f"x and y must have the same number of channels, got x {x.shape} and y {y.shape}.")
    shapes = [x.shape[:-2], y.shape[:-2]] + [np.shape(v) for v in (x_len, y_len) if v is not None]
    try:
        batch = tuple(np.broadcast_shapes(*shapes))
    except ValueError as err:
        raise ValueError(f"the batch shapes of x {x.shape[:-2]}, y {y.shape[:-2]} and of x_len / y_len "
                         f"{shapes[2:]} do not broadcast.") from err
    dtype = jnp.promote_types(x.dtype, y.dtype)
    x = jnp.broadcast_to(x.astype(dtype), batch + x.shape[-2:]).reshape((-1,) + x.shape[-2:])
    y = jnp.broadcast_to(y.astype(dtype), batch + y.shape[-2:]).reshape((-1,) + y.shape[-2:])
    x_len, y_len = _as_lengths("x_len", x_len, x.shape[1], batch), _as_lengths("y_len", y_len, y.shape[1], batch)
    return _mask_rows("x", x, x_len), _mask_rows("y", y, y_len), x_len, y_len, batch


def _stack(name: str, sequences, lengths, min_length: int):
    """Padded ``(m, N, D)`` array (zeros beyond each length) and int32 lengths ``(m,)``."""
    if isinstance(sequences, (list, tuple)):
        if lengths is not None:
            raise ValueError(f"lengths is only for a padded array; {name} is a list, whose items give the "
                             "lengths.")
        if len(sequences) == 0:
            raise ValueError(f"{name} is empty.")
        items = [_as_series(f"{name}[{k}]", s) for k, s in enumerate(sequences)]
        d = items[0].shape[1]
        for k, s in enumerate(items):
            if s.shape[1] != d:
                raise ValueError(f"{name}[{k}] has {s.shape[1]} channel(s), but {name}[0] has {d}.")
            check_finite(f"{name}[{k}]", s)
        dtype = functools.reduce(jnp.promote_types, [s.dtype for s in items])
        n_max = max(s.shape[0] for s in items)
        padded = jnp.stack([jnp.pad(s.astype(dtype), ((0, n_max - s.shape[0]), (0, 0))) for s in items])
        lens = jnp.asarray([s.shape[0] for s in items], jnp.int32)
    else:
        padded = as_float_array(name, sequences, min_ndim=2)
        if padded.ndim == 2:
            padded = padded[..., None]
        if padded.ndim != 3 or 0 in padded.shape:
            raise ValueError(f"{name} must be a list of (T_i, D) arrays or a padded (m, T, D) array, got "
                             f"shape {padded.shape}.")
        m, n_max = padded.shape[:2]
        if lengths is None:
            lens = jnp.full((m,), n_max, jnp.int32)
        else:
            lens = jnp.asarray(lengths)
            if not jnp.issubdtype(lens.dtype, jnp.integer):
                raise TypeError(f"lengths must be integers, got dtype {lens.dtype}.")
            if lens.shape != (m,):
                raise ValueError(f"lengths must have shape ({m},) (one per sequence), got {lens.shape}.")
            lens = lens.astype(jnp.int32)
            if is_concrete(lens) and (np.any(np.asarray(lens) > n_max) or np.any(np.asarray(lens) < 1)):
                raise ValueError(f"lengths must lie in [1, {n_max}] (the padded length), got {np.asarray(lens)}.")
        valid = jnp.arange(n_max, dtype=jnp.int32)[None, :, None] < lens[:, None, None]
        padded = jnp.where(valid, check_finite(name, padded, valid), jnp.zeros((), padded.dtype))
    if is_concrete(lens) and int(np.min(np.asarray(lens))) < min_length:
        k = int(np.argmin(np.asarray(lens)))
        raise ValueError(f"{name}[{k}] has {int(np.asarray(lens)[k])} samples; at least {min_length} are "
                         "needed.")
    return padded, lens


def _check_count(name: str, value, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}.")
    return int(value)
