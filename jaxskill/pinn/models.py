"""Physics-informed impedance estimators (Srivastava 2025 section II-B): TCN-MLP and TCN-PINN in Equinox.

Both map a window of multimodal signals ``(T = 49, C)`` (200 Hz, the 260 ms after a force pulse less the
15 ms guard) to the endpoint impedance along the pulse axis ``[M, D, K]`` (kg, N·s/m, N/m):

* :class:`TCNMLP` (the baseline, 25 channels): a 1x1 projection to 64 channels, five residual causal TCN
  blocks (kernel 3, dilations 1-16, BatchNorm, ReLU, dropout 0.1), global average pooling and one head
  Linear(64, 32)-ReLU-Dropout(0.1)-Linear(32, 3)-Softplus.
* :class:`TCNPINN` (37 channels): 128 channels, four blocks (dilations 1-8, GroupNorm(1, 128)), and three
  heads Linear(128, 128)-SiLU-Dropout(0.2)-Linear(128, 1)-Softplus.

Losses: the data loss of eq. 7 (asymmetric relative MAE plus a small absolute term on median-normalized
targets, equal weights on them: see :func:`data_loss`), the physics loss of eq. 8 (the force reconstructed by eq. 5,
``F = M a + D v + K e``, against the measured one, normalized by the median |F| and weighted by the
excitation), and the total of eq. 6 with lambda raised by a cosine warm-up. Metrics: eq. 9-11.

Models' ``__call__`` works on one window (vmap it with ``axis_name="batch"`` for the BatchNorm model, as
equinox's stateful layers need); their ``batched`` method, which :func:`apply` uses, runs a whole batch
``(B, T, C)`` channels last at once (the single-window call is the same code on a batch of one): convolutions
in NWC layout, GroupNorm per window over (T, C), BatchNorm over the batch, one dropout mask per layer for
all windows. That avoids XLA:CPU's relayouts around per-window convolutions and the per-window threefry
streams that dominated the vmapped train step.
"""

from __future__ import annotations

import functools
from typing import cast

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._checks import as_float_array, check_finite

WINDOW = 49  # samples per window (Srivastava 2025: 200 Hz x 245 ms)
CHANNELS_MLP = 25  # 7 EMG envelopes, cos/sin of 5 joint angles, 5 joint velocities, 3 axis indicators
CHANNELS_PINN = 37  # + end-effector pose, velocity, acceleration and force along the axes (12)
TARGETS = ("M", "D", "K")


def _causal_conv(x, weight, bias, dilation: int, pad: int):
    """``x (B, T, C_in)`` (channels last) -> ``(B, T, C_out)``: the equinox ``Conv1d`` weights ``(out, in, k)``
    and bias ``(out, 1)`` (or None: no bias) applied causally (``pad`` zeros on the left of time only)."""
    # (shifted matmuls, one per tap or concatenated, measured 30-80 % slower in the train step on XLA:CPU)
    y = jax.lax.conv_general_dilated(x, jnp.transpose(weight, (2, 1, 0)), (1,), [(pad, 0)],
                                     rhs_dilation=(dilation,), dimension_numbers=("NWC", "WIO", "NWC"))
    return y if bias is None else y + bias[:, 0]


def _bias(conv: eqx.nn.Conv1d) -> jax.Array:
    """The bias ``(out, 1)`` of a convolution: every one here is built with one (equinox's ``use_bias=True``)."""
    assert conv.bias is not None
    return conv.bias


def _mix32(h):
    """The murmur3 32-bit finalizer: a bijection of uint32 with full avalanche."""
    h = h ^ (h >> 16)
    h = h * jnp.uint32(0x85EBCA6B)
    h = h ^ (h >> 13)
    h = h * jnp.uint32(0xC2B2AE35)
    return h ^ (h >> 16)


class _Dropout:
    """Dropout for a whole batch at trace time: one mask per call site covering every window (so each window
    and unit gets its own draw). Identity at inference.

    The masks come from a counter-based hash (two rounds of :func:`_mix32` of the element's index keyed by
    two 32-bit words per site, which threefry draws once from the incoming key): fused into the dropout
    itself, it is about 25x cheaper on XLA:CPU than threefry or RBG bits for the ~400k units of a layer,
    which dominated the train step. A unit is kept when its 32-bit draw is ``>= p 2^32``."""

    MAX_SITES = 64

    def __init__(self, key, inference: bool):
        self.inference = inference
        self.count = 0
        if not inference:
            self.seeds = jax.random.bits(key, (self.MAX_SITES, 2), jnp.uint32)

    def __call__(self, x, p: float):
        if self.inference or p == 0:
            return x
        site = self.count
        self.count += 1
        if site >= self.MAX_SITES:
            raise RuntimeError(f"more than {self.MAX_SITES} dropout layers in one forward.")
        if x.size >= 2**32:
            raise ValueError(f"dropout on {x.size} units: the mask counter is 32-bit.")
        index = jax.lax.iota(jnp.uint32, x.size).reshape(x.shape)
        bits = _mix32(_mix32(index ^ self.seeds[site, 0]) + self.seeds[site, 1])
        threshold = jnp.uint32(min(round(p * 2**32), 2**32 - 1))
        return jnp.where(bits >= threshold, x / (1.0 - p), 0)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def _standardize(y, shift, eps: float):
    """GroupNorm(1, C) without its affine: ``(u - mean) / sqrt(var + eps)`` with ``u = y + shift``, the
    statistics per window over (T, C) of ``y (B, T, C)``; ``shift (C,)`` is the preceding convolution's bias.

    This is the XLA:CPU train step's hot spot (16 of these per TCN-PINN step), so it is written for that
    backend: the mean is a matrix-vector product of ``y`` itself plus ``mean(shift)`` (``u`` is never written
    out for it), the variance a batched dot of the centred values with themselves (no squares written
    out), and the backward is its own, ``rstd (g - mean(g) - x mean(g x))`` with ``x`` the output. Each of
    these made the step faster (measured against the plain formulas)."""
    return _standardize_fwd(y, shift, eps)[0]


def _window_mean(y):
    """The mean of ``y (B, T, C)`` per window, ``(B, 1, 1)``, as a matrix-vector product (faster in XLA:CPU's
    train step than its reduction)."""
    b, t, c = y.shape
    return (y.reshape(b, t * c) @ jnp.full((t * c,), 1.0 / (t * c), y.dtype)).reshape(b, 1, 1)


def _window_dot(u, v):
    """The mean of ``u v`` per window, ``(B, 1, 1)``, without writing the product out."""
    b, t, c = u.shape
    return (jnp.einsum("bn,bn->b", u.reshape(b, t * c), v.reshape(b, t * c)) / (t * c)).reshape(b, 1, 1)


def _standardize_fwd(y, shift, eps):
    centred = y + shift - (_window_mean(y) + jnp.mean(shift))
    rstd = jax.lax.rsqrt(_window_dot(centred, centred) + eps)
    out = centred * rstd
    return out, (out, rstd)


def _standardize_bwd(eps, res, g):
    out, rstd = res
    du = rstd * (g - _window_mean(g) - out * _window_dot(g, out))
    return du, jnp.sum(du, axis=(0, 1))


_standardize.defvjp(_standardize_fwd, _standardize_bwd)


def _group_norm(layer: eqx.nn.GroupNorm, h, shift):
    """equinox's ``GroupNorm(1, C)`` (the only one :class:`TCNBlock` builds) per window of ``h + shift`` on
    channels-last ``(B, T, C)``; ``shift (C,)`` is the preceding convolution's bias."""
    # custom_vjp's return type does not survive functools.partial (pyright sees ReturnValue | Any)
    out = cast(jax.Array, _standardize(h, shift, layer.eps))
    if not layer.channelwise_affine:
        return out
    assert layer.weight is not None and layer.bias is not None  # set by channelwise_affine
    return out * layer.weight + layer.bias


def _batch_norm(layer: eqx.nn.BatchNorm, h, state, inference: bool, axis_name):
    """PyTorch's ``BatchNorm1d`` (the thesis's layer) on channels-last ``(B, T, C)`` with equinox's
    ``BatchNorm(mode="ema")`` parameters and state entries. In training the batch is normalized with its own
    statistics over (B, T) (and over ``axis_name`` when vmapped: one window per element), and the running
    ones move towards them, ``running <- m running + (1 - m) batch`` (the first batch sets them); at
    inference the running ones normalize. (Equinox's own "ema" mode normalizes training batches with the
    blended running statistics instead.)"""
    if inference:
        mean, var = state.get(layer.ema_state_index)
    else:
        def pmean(v):
            return v if axis_name is None else jax.lax.pmean(v, axis_name)

        mean = pmean(jnp.mean(h, axis=(0, 1)))
        var = jnp.maximum(0.0, pmean(jnp.mean((h - mean) ** 2, axis=(0, 1))))
        first_time = state.get(layer.ema_first_time_index)
        state = state.set(layer.ema_first_time_index, jnp.array(False))
        running_mean, running_var = state.get(layer.ema_state_index)
        m = layer.momentum
        blend = lambda batch, running: jnp.where(first_time, batch, (1 - m) * batch + m * running)  # noqa: E731
        state = state.set(layer.ema_state_index, (blend(mean, running_mean), blend(var, running_var)))
    out = (h - mean) / jnp.sqrt(var + layer.eps)
    return (out * layer.weight + layer.bias if layer.channelwise_affine else out), state


def _linear(layer: eqx.nn.Linear, h):
    """equinox's ``Linear`` on a batch ``(B, in)``."""
    y = h @ layer.weight.T
    return y + layer.bias if layer.use_bias else y


class CausalConv(eqx.Module):
    """A dilated 1-D convolution padded ``(k - 1) d`` on the left only, so output ``t`` sees inputs
    ``<= t`` (the receptive field grows only towards the past). ``__call__``: one window ``(C, T)``;
    :meth:`batched`: channels last ``(B, T, C)`` (``add_bias=False`` leaves the bias to a following GroupNorm)."""

    conv: eqx.nn.Conv1d
    pad: int = eqx.field(static=True)

    def __init__(self, c_in: int, c_out: int, kernel: int, dilation: int, *, key: PRNGKeyArray):
        self.pad = (kernel - 1) * dilation
        self.conv = eqx.nn.Conv1d(c_in, c_out, kernel, dilation=dilation, padding=((self.pad, 0),), key=key)

    def __call__(self, x: Float[Array, "C_in T"]) -> Float[Array, "C_out T"]:
        return self.batched(x.T[None])[0].T

    def batched(self, x: Float[Array, "B T C_in"], *, add_bias: bool = True) -> Float[Array, "B T C_out"]:
        bias = self.conv.bias if add_bias else None
        return _causal_conv(x, self.conv.weight, bias, self.conv.dilation[0], self.pad)


class TCNBlock(eqx.Module):
    """Two causal convolutions, each followed by normalization, activation and dropout, plus the
    residual: ``x + drop(act(norm(conv2(drop(act(norm(conv1(x))))))))``. ``norm`` is ``"batch"``
    (BatchNorm over the batch, stateful) or ``"group"`` (GroupNorm(1, C), per window). The forward is
    :meth:`batched` (channels last, ``(B, T, C)``)."""

    conv1: CausalConv
    conv2: CausalConv
    norm1: eqx.Module
    norm2: eqx.Module
    dropout: eqx.nn.Dropout
    norm: str = eqx.field(static=True)

    def __init__(self, channels: int, dilation: int, *, norm: str, dropout: float, key: PRNGKeyArray):
        k1, k2 = jax.random.split(key)
        self.conv1 = CausalConv(channels, channels, 3, dilation, key=k1)
        self.conv2 = CausalConv(channels, channels, 3, dilation, key=k2)
        if norm == "batch":
            # batch statistics in training, a running average (EMA) at inference, like BatchNorm1d (see _batch_norm)
            make = lambda: eqx.nn.BatchNorm(channels, axis_name="batch", mode="ema", momentum=0.9)  # noqa: E731
        elif norm == "group":
            make = lambda: eqx.nn.GroupNorm(1, channels)  # noqa: E731
        else:
            raise ValueError(f"norm must be 'batch' or 'group', got {norm!r}.")
        self.norm1, self.norm2 = make(), make()
        self.dropout = eqx.nn.Dropout(dropout)
        self.norm = norm

    def __call__(self, x, state, *, key, inference: bool, act):
        """One window ``(C, T)`` (vmap with ``axis_name="batch"`` for BatchNorm in training)."""
        y, state = self.batched(x.T[None], state, drop=_Dropout(key, inference), inference=inference, act=act,
                                axis_name="batch")
        return y[0].T, state

    def batched(self, x, state, *, drop: _Dropout, inference: bool, act, axis_name=None, conv1_out=None):
        """``x (B, T, C)``; ``conv1_out``: ``conv1(x)`` without its bias, if the caller has it already (the
        encoder computes it from the un-projected input, :func:`_projected_conv`)."""
        y = self.conv1.batched(x, add_bias=False) if conv1_out is None else conv1_out
        h, state = self._norm(self.norm1, y, _bias(self.conv1.conv)[:, 0], state, inference, axis_name)
        h = drop(act(h), self.dropout.p)
        y = self.conv2.batched(h, add_bias=False)
        h, state = self._norm(self.norm2, y, _bias(self.conv2.conv)[:, 0], state, inference, axis_name)
        h = drop(act(h), self.dropout.p)
        return x + h, state

    def _norm(self, layer, y, bias, state, inference, axis_name):
        """Normalize ``y + bias``: a convolution's output ``y`` without its ``bias (C,)``."""
        if self.norm == "batch":
            return _batch_norm(layer, y + bias, state, inference, axis_name)
        # the conv bias goes into the GroupNorm, whose statistics then read the convolution's output directly
        return _group_norm(layer, y, bias), state


def _projected_conv(x, proj_weight, proj_bias, conv: CausalConv):
    """``conv(x @ proj_weight.T + proj_bias)`` without the conv's bias, ``x (B, T, C_in)`` -> ``(B, T, C_out)``,
    computed as one causal convolution of ``x`` itself with the composed weights ``W_k P`` (``C_in`` inputs
    instead of ``C_out``) plus the projection bias's share, ``sum_k [t - (k_max - k) d >= 0] W_k b``: the
    causal padding is zeros of the projected signal, so a tap reaching before the window sees no bias.

    The same function as projecting first; it only runs faster. In the train step, the first convolution's
    forward and weight gradient shrink by ``C_in / C_out`` (37 / 128 for the TCN-PINN) and its input gradient
    becomes a product of the small weights, about a tenth of the step's convolution work."""
    w = conv.conv.weight  # (out, hidden, k)
    k, d = w.shape[-1], conv.conv.dilation[0]
    composed = jnp.einsum("ohk,hc->ock", w, proj_weight)
    y = _causal_conv(x, composed, None, d, conv.pad)
    t = jnp.arange(x.shape[1])[:, None]
    reads_inside = (t - (k - 1 - jnp.arange(k))[None, :] * d >= 0).astype(x.dtype)  # (T, k)
    return y + reads_inside @ jnp.einsum("ohk,h->ko", w, proj_bias)


class _Encoder(eqx.Module):
    proj: eqx.nn.Conv1d
    blocks: tuple
    act_name: str = eqx.field(static=True)

    def __init__(self, c_in, hidden, dilations, norm, dropout, act_name, key):
        keys = jax.random.split(key, len(dilations) + 1)
        self.proj = eqx.nn.Conv1d(c_in, hidden, 1, key=keys[0])
        self.blocks = tuple(TCNBlock(hidden, d, norm=norm, dropout=dropout, key=k)
                            for d, k in zip(dilations, keys[1:]))
        self.act_name = act_name

    def batched(self, x, state, *, drop: _Dropout, inference: bool, axis_name=None):
        """``(B, T, C_in)`` -> pooled features ``(B, hidden)``."""
        act = jax.nn.relu if self.act_name == "relu" else jax.nn.silu
        proj_weight, proj_bias = self.proj.weight[:, :, 0], _bias(self.proj)[:, 0]
        h = x @ proj_weight.T + proj_bias  # the 1x1 projection, which the first block's residual adds
        first = _projected_conv(x, proj_weight, proj_bias, self.blocks[0].conv1)
        for i, block in enumerate(self.blocks):
            h, state = block.batched(h, state, drop=drop, inference=inference, act=act, axis_name=axis_name,
                                     conv1_out=first if i == 0 else None)
        return jnp.mean(h, axis=1), state  # global average pooling over time


class _Head(eqx.Module):
    """Linear - activation - Dropout - Linear (the Softplus is applied by the model), on a batch ``(B, in)``."""

    lin1: eqx.nn.Linear
    lin2: eqx.nn.Linear
    dropout: eqx.nn.Dropout
    act_name: str = eqx.field(static=True)

    def __init__(self, d_in, d_hidden, d_out, dropout, act_name, key):
        k1, k2 = jax.random.split(key)
        self.lin1 = eqx.nn.Linear(d_in, d_hidden, key=k1)
        self.lin2 = eqx.nn.Linear(d_hidden, d_out, key=k2)
        self.dropout = eqx.nn.Dropout(dropout)
        self.act_name = act_name

    def batched(self, h, *, drop: _Dropout):
        act = jax.nn.relu if self.act_name == "relu" else jax.nn.silu
        return _linear(self.lin2, drop(act(_linear(self.lin1, h)), self.dropout.p))


def _check_window(shape, n_channels: int):
    if len(shape) != 2 or tuple(shape) != (WINDOW, n_channels):
        raise ValueError(f"window must have shape ({WINDOW}, {n_channels}) (samples, channels), got {tuple(shape)}.")


class TCNMLP(eqx.Module):
    """Srivastava's baseline TCN-MLP (Table I, first column). ``model(x, state, key=, inference=)`` on one
    window ``x (49, 25)`` returns ``([M, D, K], state)`` (vmap with ``axis_name="batch"``); :meth:`batched`
    (what :func:`apply` calls) on ``(B, 49, 25)`` returns ``((B, 3), state)``."""

    encoder: _Encoder
    head: _Head
    n_channels: int = eqx.field(static=True)

    def __init__(self, key: PRNGKeyArray, n_channels: int = CHANNELS_MLP):
        k1, k2 = jax.random.split(key)
        self.encoder = _Encoder(n_channels, 64, (1, 2, 4, 8, 16), "batch", 0.1, "relu", k1)
        self.head = _Head(64, 32, 3, 0.1, "relu", k2)
        self.n_channels = n_channels

    def __call__(self, x, state, *, key, inference: bool = False):
        _check_window(x.shape, self.n_channels)
        out, state = self.batched(x[None], state, key=key, inference=inference, axis_name="batch")
        return out[0], state

    def batched(self, x, state, *, key, inference: bool = False, axis_name=None):
        """``x (B, 49, 25)``; BatchNorm statistics over the batch (and over ``axis_name`` if vmapped)."""
        _check_window(x.shape[1:], self.n_channels)
        drop = _Dropout(key, inference)
        h, state = self.encoder.batched(x, state, drop=drop, inference=inference, axis_name=axis_name)
        return jax.nn.softplus(self.head.batched(h, drop=drop)), state


class TCNPINN(eqx.Module):
    """Srivastava's TCN-PINN (Table I, second column): three heads on a GroupNorm encoder, so it is
    stateless; ``state`` passes through unchanged (None is fine). One window ``(49, 37)`` -> ``[M, D, K]``;
    :meth:`batched` on ``(B, 49, 37)`` -> ``(B, 3)`` (each window normalized on its own).

    ``coupling=True`` widens each head's last layer from 1 to 3 outputs: the Softplus diagonal entry (the
    estimate) and the two off-axis entries of that parameter's row (e.g. ``K_xy, K_xz`` for a pulse along x),
    in units of the training median, which only the row form of the physics loss reads
    (:func:`physics_loss` with ``coupling``; :meth:`batched_full` returns them)."""

    encoder: _Encoder
    heads: tuple
    n_channels: int = eqx.field(static=True)
    coupling: bool = eqx.field(static=True)

    def __init__(self, key: PRNGKeyArray, n_channels: int = CHANNELS_PINN, coupling: bool = False):
        keys = jax.random.split(key, 4)
        self.encoder = _Encoder(n_channels, 128, (1, 2, 4, 8), "group", 0.1, "silu", keys[0])
        heads = tuple(_Head(128, 128, 3 if coupling else 1, 0.2, "silu", k) for k in keys[1:])
        if coupling:
            # the off-axis outputs start at zero, so training starts from the axis form of eq. 8 rather than
            # from random couplings as large as the diagonal
            zero = lambda h: eqx.tree_at(lambda h: (h.lin2.weight, h.lin2.bias), h,  # noqa: E731
                                         (h.lin2.weight.at[1:].set(0.0), h.lin2.bias.at[1:].set(0.0)))
            heads = tuple(zero(h) for h in heads)
        self.heads = heads
        self.n_channels = n_channels
        self.coupling = bool(coupling)

    def __call__(self, x, state=None, *, key, inference: bool = False):
        _check_window(x.shape, self.n_channels)
        out, state = self.batched(x[None], state, key=key, inference=inference)
        return out[0], state

    def batched_full(self, x, state=None, *, key, inference: bool = False, axis_name=None):
        """``x (B, 49, 37)`` -> ``([M, D, K] (B, 3), coupling (B, 3, 2) or None, state)``."""
        _check_window(x.shape[1:], self.n_channels)
        drop = _Dropout(key, inference)
        h, state = self.encoder.batched(x, state, drop=drop, inference=inference, axis_name=axis_name)
        out = jnp.stack([head.batched(h, drop=drop) for head in self.heads], axis=1)  # (B, 3, 1 or 3)
        return jax.nn.softplus(out[..., 0]), (out[..., 1:] if self.coupling else None), state

    def batched(self, x, state=None, *, key, inference: bool = False, axis_name=None):
        diag, _, state = self.batched_full(x, state, key=key, inference=inference, axis_name=axis_name)
        return diag, state


def init(kind: str, key: PRNGKeyArray, *, coupling: bool = False):
    """``(model, state)`` for ``kind`` ``"mlp"`` (TCN-MLP) or ``"pinn"`` (TCN-PINN, with the off-axis
    ``coupling`` outputs if asked)."""
    if kind == "mlp":
        return eqx.nn.make_with_state(TCNMLP)(key)
    if kind == "pinn":
        return TCNPINN(key, coupling=coupling), None
    raise ValueError(f"kind must be 'mlp' or 'pinn', got {kind!r}.")


def apply(model, state, windows, key, *, inference: bool = False):
    """A batch of windows ``(B, 49, C)`` -> ``([M, D, K] (B, 3), state)``; BatchNorm statistics are
    taken over the batch and the running averages come back in ``state``. The whole batch goes through the
    channels-last forward at once (one dropout mask per layer for all windows); every window's output at
    inference depends on that window alone."""
    windows = as_float_array("windows", windows, min_ndim=3)
    if windows.ndim != 3:
        _check_window(windows.shape[1:], model.n_channels)
    return model.batched(windows, state, key=key, inference=inference)


# --------------------------------------------------------------------------- losses (eq. 5-8)


def data_loss(pred, target, median, *, weights=None, tau: float = 0.6, beta: float = 0.1, eps: float = 1e-6):
    """Srivastava 2025 eq. 7 on median-normalized targets.

    ``pred``, ``target`` ``(B, 3)`` in physical units; ``median`` ``(3,)`` the training set's median
    |target| per parameter. Both are divided by ``median``; per parameter
    ``w_i E[alpha_i |y - y_hat| / (|y_hat| + eps) + beta |y - y_hat|]`` with ``alpha = tau`` where the
    prediction underestimates (``y < y_hat``) and ``1 - tau`` otherwise.

    ``weights`` ``(3,)``, normalized to sum to one; default: the inverse median of each *normalized*
    target, which is one for all three, so M, D and K count equally. (Srivastava 2025 derives ``w_i`` "from the
    inverse median of each parameter"; taken in physical units on top of the normalization, that reading
    gives M ~94 % of the loss, D ~5 % and K ~0.5 % for a human arm, and in our runs D was then not learned
    at all: held-out R^2 about 0. Pass ``weights=1 / median`` for it.)
    """
    median = jnp.asarray(median)
    y, y_hat = pred / median, target / median
    err = jnp.abs(y - y_hat)
    alpha = jnp.where(y < y_hat, tau, 1.0 - tau)
    w = jnp.ones(3, y.dtype) if weights is None else jnp.asarray(weights, y.dtype)
    w = w / jnp.sum(w)
    per = jnp.mean(alpha * err / (jnp.abs(y_hat) + eps) + beta * err, axis=0)
    return jnp.sum(w * per)


def reconstructed_force(params, acc, vel, disp, coupling=None):
    """Srivastava 2025 eq. 5 per window: ``F(t) = M a(t) + D v(t) + K e(t)`` along the pulse axis.

    Axis form (``coupling=None``): ``params (..., 3)`` ``[M, D, K]``, signals ``(..., T)`` along the signed
    pulse axis. Row form: the signals ``(..., T, 3)`` in the pulse's frame (along, then the two other
    axes in x, y, z order, all times the pulse's sign) and ``coupling (..., 3, 2)`` the off-axis entries of
    each parameter's row, so ``F_i = sum_j (M_ij a_j + D_ij v_j + K_ij e_j)``: the 3-D endpoint impedance's
    force along the axis, which the axis form misses when the hand moves off the axis."""
    if coupling is None:
        return params[..., 0:1] * acc + params[..., 1:2] * vel + params[..., 2:3] * disp
    row = jnp.concatenate([params[..., None], coupling], axis=-1)  # (..., 3 parameters, 3 axes)
    term = lambda r, x: jnp.einsum("...j,...tj->...t", r, x)  # noqa: E731
    return term(row[..., 0, :], acc) + term(row[..., 1, :], vel) + term(row[..., 2, :], disp)


def excitation_weights(acc, vel, disp, eps: float = 1e-12):
    """``w(t)`` of eq. 8, proportional to the excitation: the sum of ``|a|, |v|, |e|`` each scaled by its
    mean over the batch, normalized to mean one."""
    parts = [jnp.abs(x) / (jnp.mean(jnp.abs(x)) + eps) for x in (acc, vel, disp)]
    w = sum(parts)
    return w / (jnp.mean(w) + eps)


def physics_loss(params, acc, vel, disp, force, f_scale, coupling=None):
    """Srivastava 2025 eq. 8: ``E_t[((F(t) - F_hat(t)) / F_scale)^2 w(t)]`` over the batch ``(B, T)``;
    ``f_scale`` the median |F_hat| of the training data (N). With ``coupling`` the force is the row form of
    :func:`reconstructed_force` (signals ``(B, T, 3)``) and ``w(t)`` uses the along-axis signals."""
    resid = (reconstructed_force(params, acc, vel, disp, coupling) - force) / f_scale
    along = (acc, vel, disp) if coupling is None else (acc[..., 0], vel[..., 0], disp[..., 0])
    return jnp.mean(resid**2 * excitation_weights(*along))


def physics_weight(step, warmup_steps: int, lam_max: float = 0.4):
    """Cosine warm-up of eq. 6's lambda from 0 to ``lam_max`` over ``warmup_steps``, then constant."""
    u = jnp.clip(jnp.asarray(step, jnp.float32) / max(warmup_steps, 1), 0.0, 1.0)
    return lam_max * 0.5 * (1.0 - jnp.cos(jnp.pi * u))


# --------------------------------------------------------------------------- metrics (eq. 9-11)


class Metrics(eqx.Module):
    """Per parameter ``(3,)`` (M, D, K): ``mae`` (physical units), ``nmae`` (a fraction of the training
    median, as Srivastava's Tables II-III report it; eq. 10 writes it times 100 %), ``r2``."""

    mae: Float[Array, "3"]
    nmae: Float[Array, "3"]
    r2: Float[Array, "3"]


def metrics(pred, target, train_median) -> Metrics:
    """Srivastava 2025 eq. 9-11 on unscaled values: ``pred``, ``target`` ``(N, 3)``."""
    pred = check_finite("pred", as_float_array("pred", pred, min_ndim=2))
    target = as_float_array("target", target, min_ndim=2)
    if pred.shape != target.shape or pred.shape[-1] != 3:
        raise ValueError(f"pred and target must both have shape (N, 3), got {pred.shape} and {target.shape}.")
    err = jnp.abs(pred - target)
    mae = jnp.mean(err, axis=0)
    nmae = jnp.mean(err / jnp.abs(jnp.asarray(train_median)), axis=0)
    ss_res = jnp.sum((pred - target) ** 2, axis=0)
    ss_tot = jnp.sum((target - jnp.mean(target, axis=0)) ** 2, axis=0)
    return Metrics(mae=mae, nmae=nmae, r2=1.0 - ss_res / ss_tot)


__all__ = ["TCNMLP", "TCNPINN", "TCNBlock", "CausalConv", "init", "apply", "data_loss", "physics_loss",
           "reconstructed_force", "excitation_weights", "physics_weight", "metrics", "Metrics", "WINDOW",
           "CHANNELS_MLP", "CHANNELS_PINN"]
