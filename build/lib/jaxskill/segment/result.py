"""The result of :func:`jaxskill.segment.segment`: labels at the input and the model rate, boundaries, the
features used, and the posterior-mean parameters and MCMC traces of the best chain."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .preprocessing import Preprocessed


class SegmentResult(eqx.Module):
    """Segmentation of ``N`` demonstrations by the best chain (``C`` chains, ``S`` sweeps).

    * ``labels`` ``(N, T_in)``: feature index per input sample, ``-1`` after each demonstration's end;
      ``labels_model`` ``(N, T)``: the same at the model rate. The first ``r`` model samples (no VAR
      regressor) take the label of the next one.
    * ``boundaries``: per demonstration, the input sample indices where a new segment starts (0 excluded);
      ``boundary_times``: the same in s.
    * ``features`` ``(N, L)``: the features each demonstration's labels use; ``used`` ``(L,)``: used by
      any; ``sampled_features``: the sampler's feature matrix ``F`` of that sample (it may hold features
      that are switched on but unused).
    * ``A`` ``(L, D, m)`` and ``Sigma`` ``(L, D, D)``: posterior-mean VAR parameters given the best sample's
      states, in the normalized units of ``preprocessed`` (``A = [A_1 .. A_r, b]``); ``trans`` ``(N, L, L)``:
      posterior-mean transitions.
    * ``log_likelihood`` ``(C, S)``: ``log p(y | F, theta, eta)`` (states summed out) of each chain after
      each sweep (divided by ``beta`` for tempered chains); ``log_score`` ``(C, S)``: the collapsed
      ``log p(y, z, F)`` that selects the best sample; ``best_chain``.
    * ``acceptance`` ``(C, 4)``: acceptance rates of the feature flips, single-demonstration
      births/deaths, shared births/deaths and split-merge moves (the last two per applicable proposal).
    * ``preprocessed``: the model-rate data (:class:`Preprocessed`).
    """

    labels: Int[Array, "N Tin"]
    labels_model: Int[Array, "N T"]
    boundaries: tuple
    boundary_times: tuple
    features: Bool[Array, "N L"]
    used: Bool[Array, " L"]
    sampled_features: Bool[Array, "N L"]
    A: Float[Array, "L D m"]
    Sigma: Float[Array, "L D D"]
    trans: Float[Array, "N L L"]
    log_likelihood: Float[Array, "C S"]
    log_score: Float[Array, "C S"]
    best_chain: int
    acceptance: Float[Array, "C 4"]
    preprocessed: Preprocessed


def labels_to_boundaries(labels) -> np.ndarray:
    """Indices ``t > 0`` where ``labels[t] != labels[t - 1]`` (``-1`` padding ignored)."""
    lab = np.asarray(labels)
    lab = lab[lab >= 0]
    return np.flatnonzero(lab[1:] != lab[:-1]) + 1


def _labels_at_input_rate(pre: Preprocessed, z, ar_order: int):
    """``(labels (N, T_in), labels_model (N, T), boundaries, boundary_times)`` from the decoded states
    ``z`` ``(N, T - r)`` of the regressor steps: the first ``r`` model samples (no regressor) take the first
    label, and every input sample takes the label of the nearest model sample."""
    n, t = pre.mask.shape
    r = ar_order
    lab_m = np.full((n, t), -1, np.int32)
    lab_in = np.full((n, int(pre.input_lengths.max())), -1, np.int32)
    bounds, times = [], []
    for i in range(n):
        li = int(pre.lengths[i])
        lab_m[i, r:li] = z[i, : li - r]
        lab_m[i, :r] = z[i, 0]  # the first r samples have no regressor: they take the first label
        ni = int(pre.input_lengths[i])
        j = np.clip(np.round(np.arange(ni) * pre.fs / pre.input_fs).astype(int), 0, li - 1)
        lab_in[i, :ni] = lab_m[i, j]
        b = labels_to_boundaries(lab_in[i, :ni])
        bounds.append(b)
        times.append(b / pre.input_fs)
    return lab_in, lab_m, tuple(bounds), tuple(times)


def _result(pre: Preprocessed, ar_order: int, z, sampled_f, a, sigma, trans, log_likelihood, log_score,
            best_chain: int, acceptance) -> SegmentResult:
    """Assemble the :class:`SegmentResult` of the best chain's decoded states ``z`` (see
    :func:`_labels_at_input_rate`); ``a`` already maps the lags (not the sampler's difference basis)."""
    lab_in, lab_m, bounds, times = _labels_at_input_rate(pre, z, ar_order)
    nf = sampled_f.shape[-1]
    feats = np.stack([np.isin(np.arange(nf), lab_m[i][lab_m[i] >= 0]) for i in range(lab_m.shape[0])])
    return SegmentResult(jnp.asarray(lab_in), jnp.asarray(lab_m), bounds, times, jnp.asarray(feats),
                         jnp.asarray(feats.any(0)), sampled_f, jnp.asarray(a), jnp.asarray(sigma),
                         jnp.asarray(trans), log_likelihood, log_score, best_chain, acceptance, pre)
