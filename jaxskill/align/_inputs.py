"""Input checks shared by the alignment kernels: series, sets and pairs of sequences, lengths, padding."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import as_float_array, check_finite, is_concrete


def _as_float(name: str, x, min_ndim: int):
    """A float array of ``x`` as :func:`jaxskill._checks.as_float_array` makes it (same dtypes, same errors),
    but numpy where ``x`` is concrete, so that checking and reshaping it compiles nothing."""
    if not is_concrete(x):
        return as_float_array(name, x, min_ndim=min_ndim)
    if x is None:
        raise TypeError(f"{name} must be an array, got None.")
    arr = np.asarray(x)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"{name} must be a real numeric array, got dtype {arr.dtype}.")
    dtype = arr.dtype if np.issubdtype(arr.dtype, np.floating) else jnp.result_type(float)
    arr = arr.astype(jax.dtypes.canonicalize_dtype(dtype), copy=False)
    if arr.ndim < min_ndim:
        raise ValueError(f"{name} must have at least {min_ndim} dimension(s), got shape {arr.shape}.")
    return arr


def _as_series(name: str, x):
    """One ``(T, D)`` float array (``(T,)`` is one channel); numpy unless ``x`` is traced."""
    x = _as_float(name, x, 1)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"{name} must be one sequence of shape (T, D) or (T,), got shape {x.shape}.")
    if x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"{name} must have at least one sample and one channel, got shape {x.shape}.")
    return x


def _as_sequences(name: str, x):
    """A ``(..., T, D)`` float array (``(T,)`` is one channel); numpy unless ``x`` is traced."""
    x = _as_float(name, x, 1)
    if x.ndim == 1:
        x = x[:, None]
    if x.shape[-2] == 0 or x.shape[-1] == 0:
        raise ValueError(f"{name} must have at least one sample and one channel, got shape {x.shape}.")
    return x


def _as_lengths(name: str, value, n: int, batch: tuple):
    """Valid lengths as int32 ``(B,)`` over the flattened batch (numpy, or jnp where traced); ``None`` means
    all ``n`` samples."""
    if value is None:
        return np.full((math.prod(batch),), n, np.int32)
    if not is_concrete(value):
        arr = jnp.asarray(value)
        if not jnp.issubdtype(arr.dtype, jnp.integer):
            raise TypeError(f"{name} must be an integer (array), got dtype {arr.dtype}.")
        return jnp.broadcast_to(arr, batch).reshape(-1).astype(jnp.int32)
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.integer):
        raise TypeError(f"{name} must be an integer (array), got dtype {arr.dtype}.")
    if arr.size and not (1 <= int(np.min(arr)) and int(np.max(arr)) <= n):
        raise ValueError(f"{name} must lie in [1, {n}] (the padded length), got {arr}.")
    return np.broadcast_to(arr, batch).reshape(-1).astype(np.int32)


def _check_rows(name: str, x, n_valid, batch: tuple):
    """Check that the valid rows of ``x`` (``(..., T, D)``, broadcast to ``batch``; ``n_valid`` ``(B,)`` over
    the flattened batch) are finite: on the host when both are concrete (nothing compiled; ``x`` is
    returned as is), else by ``eqx.error_if`` in the caller's trace (``x`` comes back broadcast to
    ``batch + (T, D)``, carrying the check)."""
    shape = batch + tuple(x.shape[-2:])
    if is_concrete(x) and is_concrete(n_valid):
        xn = np.asarray(x)
        if not np.all(np.isfinite(xn)):  # only then the rows: non-finite padding is allowed
            flat = np.broadcast_to(xn, shape).reshape((-1,) + shape[-2:])
            check_finite(name, flat, (np.arange(shape[-2])[None, :] < np.asarray(n_valid)[:, None])[..., None])
        return x
    flat = jnp.broadcast_to(x, shape).reshape((-1,) + shape[-2:])
    valid = (jnp.arange(shape[-2], dtype=jnp.int32)[None, :] < n_valid[:, None])[..., None]
    return check_finite(name, flat, valid).reshape(shape)


def _flat_masked(x: jax.Array, n_valid: jax.Array, batch: tuple, dtype) -> jax.Array:
    """Inside a kernel: ``x`` broadcast to ``batch``, flattened to ``(B, T, D)`` in ``dtype``, its padding
    rows zeroed (so that NaN padding cannot reach a gradient)."""
    x = jnp.broadcast_to(x.astype(dtype), batch + x.shape[-2:]).reshape((-1,) + x.shape[-2:])
    valid = (jnp.arange(x.shape[1], dtype=jnp.int32)[None, :] < n_valid[:, None])[..., None]
    return jnp.where(valid, x, jnp.zeros((), x.dtype))


def _flat_pair(x, y, x_len, y_len, batch: tuple):
    """Inside a kernel: the pair of :func:`_pair` as ``(B, n, D)``, ``(B, m, D)`` in their common dtype."""
    dtype = jnp.promote_types(x.dtype, y.dtype)
    return _flat_masked(x, x_len, batch, dtype), _flat_masked(y, y_len, batch, dtype)


def _pair(x, y, x_len, y_len):
    """Checked ``x`` ``(..., n, D)``, ``y`` ``(..., m, D)``, lengths ``(B,)`` over the flattened batch and the
    batch shape, all on the host (no jnp work on concrete input); the kernels broadcast, flatten and mask
    the pair (:func:`_flat_pair`) inside their one jitted program."""
    x, y = _as_sequences("x", x), _as_sequences("y", y)
    if x.shape[-1] != y.shape[-1]:
        raise ValueError(f"x and y must have the same number of channels, got x {x.shape} and y {y.shape}.")
    shapes = [x.shape[:-2], y.shape[:-2]] + [np.shape(v) for v in (x_len, y_len) if v is not None]
    try:
        batch = tuple(np.broadcast_shapes(*shapes))
    except ValueError as err:
        raise ValueError(f"the batch shapes of x {x.shape[:-2]}, y {y.shape[:-2]} and of x_len / y_len "
                         f"{shapes[2:]} do not broadcast.") from err
    x_len, y_len = _as_lengths("x_len", x_len, x.shape[-2], batch), _as_lengths("y_len", y_len, y.shape[-2], batch)
    return _check_rows("x", x, x_len, batch), _check_rows("y", y, y_len, batch), x_len, y_len, batch


def _stack(name: str, sequences, lengths, min_length: int):
    """Padded ``(m, N, D)`` array (zeros beyond each length) and int32 lengths ``(m,)``: numpy when the input
    is concrete (checked and padded on the host), jnp (traced, with ``eqx.error_if`` checks) otherwise."""
    if isinstance(sequences, (list, tuple)):
        if lengths is not None:
            raise ValueError(f"lengths is only for a padded array; {name} is a list, whose items give the "
                             "lengths.")
        if len(sequences) == 0:
            raise ValueError(f"{name} is empty.")
        padded, lens = _stack_list(name, [_as_series(f"{name}[{k}]", s) for k, s in enumerate(sequences)])
    else:
        padded, lens = _stack_padded(name, _as_float(name, sequences, 2), lengths)
    if is_concrete(lens) and int(np.min(np.asarray(lens))) < min_length:
        k = int(np.argmin(np.asarray(lens)))
        raise ValueError(f"{name}[{k}] has {int(np.asarray(lens)[k])} samples; at least {min_length} are "
                         "needed.")
    return padded, lens


def _stack_list(name: str, items: list):
    d = items[0].shape[1]
    for k, s in enumerate(items):
        if s.shape[1] != d:
            raise ValueError(f"{name}[{k}] has {s.shape[1]} channel(s), but {name}[0] has {d}.")
    for k, s in enumerate(items):
        if is_concrete(s):
            check_finite(f"{name}[{k}]", s)
        else:
            items[k] = check_finite(f"{name}[{k}]", s)
    dtype = functools.reduce(jnp.promote_types, [s.dtype for s in items])
    n_max = max(s.shape[0] for s in items)
    lens = np.asarray([s.shape[0] for s in items], np.int32)
    if all(is_concrete(s) for s in items):
        padded = np.zeros((len(items), n_max, d), dtype)
        for k, s in enumerate(items):
            padded[k, : s.shape[0]] = s
        return padded, lens
    return jnp.stack([jnp.pad(s.astype(dtype), ((0, n_max - s.shape[0]), (0, 0))) for s in items]), lens


def _stack_padded(name: str, padded, lengths):
    if padded.ndim == 2:
        padded = padded[..., None]
    if padded.ndim != 3 or 0 in padded.shape:
        raise ValueError(f"{name} must be a list of (T_i, D) arrays or a padded (m, T, D) array, got "
                         f"shape {padded.shape}.")
    m, n_max = padded.shape[:2]
    if lengths is None:
        lens = np.full((m,), n_max, np.int32)
    else:
        lens = np.asarray(lengths) if is_concrete(lengths) else jnp.asarray(lengths)
        if not jnp.issubdtype(lens.dtype, jnp.integer):
            raise TypeError(f"lengths must be integers, got dtype {lens.dtype}.")
        if lens.shape != (m,):
            raise ValueError(f"lengths must have shape ({m},) (one per sequence), got {lens.shape}.")
        lens = lens.astype(np.int32)
        if is_concrete(lens) and (np.any(lens > n_max) or np.any(lens < 1)):
            raise ValueError(f"lengths must lie in [1, {n_max}] (the padded length), got {lens}.")
    if is_concrete(padded) and is_concrete(lens):
        valid = np.arange(n_max)[None, :, None] < lens[:, None, None]
        check_finite(name, padded, valid)
        return np.where(valid, padded, np.zeros((), padded.dtype)), lens
    valid = jnp.arange(n_max, dtype=jnp.int32)[None, :, None] < lens[:, None, None]
    return jnp.where(valid, check_finite(name, jnp.asarray(padded), valid), jnp.zeros((), padded.dtype)), lens


def _check_count(name: str, value, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}.")
    return int(value)
