"""BP-AR-HMM segmentation of demonstrations (the adaptive-skills paper eq. 1-7; Fox, Sudderth, Jordan, Willsky 2009).

Model, with a library of ``L`` features shared by the ``N`` demonstrations:

* eq. 1-2, truncated beta process: feature-inclusion probabilities ``omega_k ~ Beta(alpha / L, 1)``
  (the finite approximation of the Indian buffet process of mass ``alpha``) with feature parameters
  ``theta_k = {A_k, Sigma_k}``; ``omega`` is integrated out, so
  ``p(f_ik = 1 | f_-ik) = (m_-ik + alpha / L) / (N + alpha / L)``.
* eq. 3-4: each demonstration's binary feature vector ``f_i`` (at least one feature on).
* eq. 5: feature-constrained sticky transitions ``pi_j^(i) ~ Dir([gamma, .., gamma + kappa, .., gamma] (x) f_i)``,
  represented as ``pi_jk^(i) = eta_jk^(i) f_ik / sum_l eta_jl^(i) f_il`` with
  ``eta_jk^(i) ~ Gamma(gamma + kappa delta_jk, 1)``, so flipping a feature renormalizes the rows; the first
  state is uniform over the active features.
* eq. 6-7: states ``z_t ~ pi_{z_{t-1}}`` and VAR(r) observations
  ``y_t = sum_{j=1}^r A_{j,z_t} y_{t-j} + b_{z_t} + e_t``, ``e_t ~ N(0, Sigma_{z_t})``; the offset ``b``
  (``bias=True``, as in Fox's "MNIW-N" variant) lets one feature mean "move this way", which motion data
  needs. ``A_k = [A_1 .. A_r, b]`` and ``Sigma_k`` have a matrix-normal inverse-Wishart prior
  ``Sigma ~ IW(nu0, S0)``, ``A | Sigma ~ MN(M0, Sigma, K0^-1)`` with Fox's ``nu0 = D + 2`` and
  ``S0 = 0.75 cov(first differences)``. Two departures, both options of :func:`segment`: the prior mean is
  the random walk ``M0 = [I 0 .. 0]`` (Fox: 0; on positions sampled at 20 Hz a zero mean fights every
  feature's data, and the sampler then finds far worse segmentations), and ``K0 = k0 mean(x x^T)`` is a
  g-prior worth ``k0`` samples (Fox: ``K0 = k0 I``, whose strength depends on the data's scale).

Inference (:func:`segment`): MCMC, one sweep a pure function, sweeps by ``lax.scan`` in chunks (a progress
bar updates between them), chains by ``vmap`` (independent, or a parallel-tempering ladder). Each sweep:

1. feature flips: for every demonstration, the marginal likelihood ``p(y_i | f_i, theta, eta_i)`` (states
   summed out by the forward algorithm) of every one-feature flip of ``f_i`` is computed in one batched
   pass; a flip is proposed with probability ``~ sqrt`` of its likelihood ratio (a locally balanced
   proposal, mixed with 10 % uniform) and accepted by Metropolis-Hastings with the IBP prior ratio and the
   reverse proposal probability (a second batched pass). The proposals depend only on the
   demonstration's own data, so they are drawn for all demonstrations at once and accepted in turn with
   the prior given the other demonstrations' current features;
2. births and deaths in one demonstration: a feature no other demonstration has is switched on, its
   dynamics drawn from the MNIW posterior of a random window of the data (a data-driven proposal; the
   reverse move draws the freed dynamics from the prior), or a feature only it has is switched off;
3. shared births and deaths: the same over all demonstrations that have another feature (or all), so
   that a behaviour seen in many demonstrations pays a new feature's prior cost once;
4. states: forward filtering in log space and backward sampling (:func:`ffbs`);
5. split-merge over runs of the states on the collapsed posterior ``p(z, F | y)`` (dynamics, transitions
   and ``omega`` integrated out), with sequential allocation by the MNIW predictive (after Dahl, and
   Hughes, Fox and Sudderth 2012): what merges duplicated features and splits merged behaviours;
6. transitions ``eta | z, f`` (Dirichlet over the active features times a Gamma total) and dynamics
   ``A_k, Sigma_k | z, y`` from the MNIW posterior (:func:`mniw_posterior`; sufficient statistics are
   one-hot weighted sums, so all features update at once; unused features are drawn from the prior).

Every move is a Metropolis-Hastings or Gibbs step that leaves the (tempered) posterior invariant. Each
chain keeps the sample with the highest collapsed score ``log p(y, z, F)`` (Fox's and the adaptive-skills paper's "log
likelihood of the feature settings"); the result is the best chain's best sample, labelled by the
Viterbi path (with a minimum segment duration) under the posterior-mean parameters given its states.
Gradients are not meaningful here (the output is a Monte Carlo sample of discrete structure); nothing in
this module is meant to be differentiated.

Randomness inside a sweep comes from two pre-drawn blocks (:class:`_Stream`): XLA:CPU compiles every
PRNG call site separately, and a sweep with one call per draw took ~20 s to compile.

Preprocessing (:func:`preprocess`, the adaptive-skills paper section IV-B): Gaussian smoothing (which also band-limits
before subsampling), subsampling to 20 Hz, zero mean and unit variance of the first differences per
channel (pooled over demonstrations).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import cho_solve, solve_triangular
from jax.scipy.special import betaln, gammaln, multigammaln
from jaxtyping import Array, Bool, Float, Int

from ._checks import as_float_array, check_positive

__all__ = ["Preprocessed", "preprocess", "MNIW", "mniw_prior", "mniw_posterior", "mniw_sample", "mniw_logpdf",
           "mniw_log_marginal", "forward_filter", "backward_sample", "ffbs", "viterbi", "SegmentResult", "segment",
           "hamming_error", "boundary_f1", "labels_to_boundaries"]

_LOG2PI = math.log(2.0 * math.pi)

# --------------------------------------------------------------------------- preprocessing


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


# --------------------------------------------------------------------------- MNIW


class MNIW(NamedTuple):
    """Matrix-normal inverse-Wishart ``Sigma ~ IW(nu, S)``, ``A | Sigma ~ MN(M, Sigma, K^-1)``: ``M``
    ``(D, m)`` mean, ``K`` ``(m, m)`` column precision, ``nu`` degrees of freedom, ``S`` ``(D, D)`` scale."""

    M: Float[Array, "D m"]
    K: Float[Array, "m m"]
    nu: Float[Array, ""]
    S: Float[Array, "D D"]


def mniw_prior(data, mask, *, ar_order: int = 1, bias: bool = True, k0: float = 0.1, s0: float = 0.75,
               nu0: float | None = None, random_walk: bool = False, scaled: bool = False) -> MNIW:
    """The MNIW prior of Fox et al.: ``M0 = 0``, ``K0 = k0 I``, ``nu0 = D + 2`` and ``S0 = s0`` times the
    pooled covariance of the first differences (plus ``1e-3 I``, so that constant channels stay regular).

    ``random_walk``: ``M0 = [I 0 .. 0]`` (``y_t = y_{t-1}`` a priori) instead of 0. ``scaled``:
    ``K0 = k0 mean(x x^T)`` over all regressors (a g-prior worth ``k0`` samples, whatever the data's
    scale) instead of ``k0 I``."""
    data = np.asarray(data, np.float64)
    mask = np.asarray(mask)
    d = data.shape[-1]
    m = d * ar_order + int(bias)
    m0 = np.zeros((d, m))
    if random_walk:
        m0[:, :d] = np.eye(d)
    dif = np.diff(data, axis=1)[mask[:, 1:] & mask[:, :-1]]
    cov = np.cov(dif.T).reshape(d, d) if dif.shape[0] > 1 else np.eye(d)
    if scaled:
        x, _, valid = _regressors(data, mask, ar_order, bias)
        xv = x[valid]
        k_mat = k0 * (xv.T @ xv / max(len(xv), 1) + 1e-6 * np.eye(m))
    else:
        k_mat = k0 * np.eye(m)
    dtype = jnp.result_type(float)
    return MNIW(jnp.asarray(m0, dtype), jnp.asarray(k_mat, dtype), jnp.asarray(d + 2.0 if nu0 is None else nu0, dtype),
                jnp.asarray(s0 * cov + 1e-3 * np.eye(d), dtype))


def _sym(a):
    return 0.5 * (a + jnp.swapaxes(a, -1, -2))


def _difference_basis(d: int, r: int, bias: bool) -> np.ndarray:
    """``T (m, m)`` taking the lags ``x = [y_{t-1} .. y_{t-r}, 1]`` to ``T x = [y_{t-1}, y_{t-1} - y_{t-2}, ..,
    y_{t-r+1} - y_{t-r}, 1]`` (the identity for ``r = 1``).

    The sampler works in this basis because on smooth data the lags are nearly collinear: at ``r = 2`` on
    the water-lifting demonstrations cond(K0) is ~8e6 and the posteriors' up to ~1e8, beyond float32, whose
    Choleskys then gave NaN scores and stuck chains. The model is unchanged: ``A x = (A T^-1)(T x)``, and the
    MNIW prior maps to ``M0 T^-1``, ``T K0 T^T`` (:func:`_prior_in_basis`), so every likelihood and collapsed
    score is the same in exact arithmetic."""
    m = d * r + int(bias)
    basis = np.eye(m)
    eye = np.eye(d)
    for j in range(1, r):
        basis[j * d:(j + 1) * d, (j - 1) * d:j * d] = eye
        basis[j * d:(j + 1) * d, j * d:(j + 1) * d] = -eye
    return basis


def _prior_in_basis(prior: MNIW, basis) -> MNIW:
    """The MNIW prior of ``A`` as the prior of ``A' = A T^-1``, the dynamics on the regressors ``T x``."""
    t, t_inv = (jnp.asarray(b, prior.K.dtype) for b in (basis, np.linalg.inv(basis)))  # both exact (entries 0, +-1)
    return MNIW(prior.M @ t_inv, t @ prior.K @ t.T, prior.nu, prior.S)


def mniw_posterior(prior: MNIW, x, y, weights) -> MNIW:
    """Conjugate MNIW posterior of a VAR ``y_t = A x_t + e_t`` from weighted samples.

    ``K_n = K + sum w x x^T``, ``M_n = (M K + sum w y x^T) K_n^-1``, ``nu_n = nu + sum w`` and
    ``S_n = S + sum w y y^T + M K M^T - M_n K_n M_n^T``, evaluated in the equal, positive form
    ``S + sum w (y - M_n x)(y - M_n x)^T + (M_n - M) K (M_n - M)^T`` (no cancellation in float32).

    Args:
        prior: the prior.
        x: regressors ``(..., m)``; y: observations ``(..., D)``; weights: ``(...)`` (0/1 one-hot state
            indicators times the mask; any non-negative weights).
    """
    x = x.reshape(-1, x.shape[-1])
    y = y.reshape(-1, y.shape[-1])
    w = weights.reshape(-1).astype(x.dtype)
    xw = x * w[:, None]
    kn = _sym(prior.K + xw.T @ x)
    chol = jnp.linalg.cholesky(kn)
    mn = cho_solve((chol, True), (prior.M @ prior.K + (y * w[:, None]).T @ x).T).T
    res = y - x @ mn.T
    dm = mn - prior.M
    sn = _sym(prior.S + (res * w[:, None]).T @ res + dm @ prior.K @ dm.T)
    return MNIW(mn, kn, prior.nu + jnp.sum(w), sn)


def _stats_posterior(prior: MNIW, sxx, syx, syy, n) -> MNIW:
    """MNIW posterior from sufficient statistics taken about the prior mean: ``sxx = sum x x^T``,
    ``syx = sum e x^T``, ``syy = sum e e^T`` with ``e = y - M0 x``, ``n`` samples (all possibly weighted).

    ``K_n = K0 + sxx``, ``M_n = M0 + syx K_n^-1``, ``S_n = S0 + syy - syx K_n^-1 syx^T``; with the random-walk
    prior mean ``e`` is a first difference, and the subtracted term is formed as ``|L^-1 syx^T|^2``
    (``K_n = L L^T``), which keeps float32 accurate."""
    kn = _sym(prior.K + sxx)
    chol = jnp.linalg.cholesky(kn)
    half = solve_triangular(chol, syx.T, lower=True)  # (m, D)
    delta = solve_triangular(chol, half, lower=True, trans=1).T
    sn = _sym(prior.S + syy - half.T @ half)
    return MNIW(prior.M + delta, kn, prior.nu + n, sn)


def _sample_stats(prior: MNIW, x, y):
    """Per-sample outer products ``(x x^T, e x^T, e e^T)`` with ``e = y - M0 x``."""
    e = y - jnp.einsum("dm,...m->...d", prior.M, x)
    return (jnp.einsum("...a,...b->...ab", x, x), jnp.einsum("...a,...b->...ab", e, x),
            jnp.einsum("...a,...b->...ab", e, e))


def _grouped_stats(stats, ids, valid, num: int, beta=1.0):
    """Sums of the per-sample ``stats`` ``(N, T, ..)`` by group ``ids`` ``(N, T)`` in ``[0, num)`` over the
    real steps, times ``beta``: ``(num, ..)`` each, and the counts ``(num,)``. A one-hot contraction (a
    matmul), which XLA:CPU runs several times faster than a segment sum (a scatter)."""
    w = (jax.nn.one_hot(ids, num, dtype=stats[0].dtype) * valid[..., None]).reshape(-1, num)
    out = tuple(jnp.tensordot(w, st.reshape((w.shape[0],) + st.shape[2:]), axes=(0, 0)) * beta for st in stats)
    return out + (jnp.sum(w, 0) * beta,)


def _logdet_pd(a):
    return 2.0 * jnp.sum(jnp.log(jnp.diagonal(jnp.linalg.cholesky(a), axis1=-2, axis2=-1)), axis=-1)


class _Stream:
    """Uniform (0, 1) and standard normal variates handed out in slices of two pre-drawn blocks.

    XLA:CPU compiles a separate threefry kernel for every PRNG call site (~0.25 s each), so a sweep
    draws all its randomness at two sites; the block sizes come from a counting pass (:func:`_budget`,
    ``u is None``) over the same code, and running out raises at trace time. Code under ``vmap`` takes
    its own sub-stream per instance through :func:`_vmap_rand` (a slice taken inside ``vmap`` would be
    the same for every instance).
    """

    def __init__(self, u=None, n=None, dtype=None):
        self.u, self.n = u, n
        self.n_u = self.n_n = 0
        self.dtype = (jnp.result_type(float) if dtype is None else dtype) if u is None else u.dtype

    @classmethod
    def from_key(cls, key, n_u: int, n_n: int, dtype):
        ku, kn = jax.random.split(key)
        u = jax.random.uniform(ku, (n_u,), dtype, minval=jnp.finfo(dtype).tiny)
        return cls(u, jax.random.normal(kn, (n_n,), dtype))

    def _take(self, which: str, shape):
        shape = tuple(int(v) for v in shape)
        size = int(np.prod(shape))
        start = getattr(self, "n_" + which)
        setattr(self, "n_" + which, start + size)
        if self.u is None:
            return jnp.full(shape, 0.5, self.dtype)
        block = getattr(self, which)
        if start + size > block.shape[0]:
            raise RuntimeError("random stream exhausted: the counting pass and the sweep disagree.")
        return block[start : start + size].reshape(shape)

    def uniform(self, shape):
        return self._take("u", shape)

    def normal(self, shape):
        return self._take("n", shape)

    def gumbel(self, shape):
        return -jnp.log(-jnp.log(self.uniform(shape)))


def _spec(tree):
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x)), tree)


def _budget(fn, *args, dtype=None):
    """Uniform and normal counts that ``fn(stream, *args)`` consumes."""
    s = _Stream(dtype=dtype)
    jax.eval_shape(lambda *a: fn(s, *a), *_spec(args))
    return s.n_u, s.n_n


def _vmap_rand(rs: _Stream, fn, *args):
    """``vmap(fn)(*args)`` over the leading axis of every argument, each instance with its own variates."""
    n = jax.tree.leaves(args)[0].shape[0]
    one = jax.tree.map(lambda x: x[0], args)
    n_u, n_n = _budget(fn, *one, dtype=rs.dtype)
    u = rs.uniform((n, n_u))
    z = rs.normal((n, n_n))
    return jax.vmap(lambda ui, zi, *a: fn(_Stream(ui, zi), *a))(u, z, *args)


_N_TRY = 8


def _gamma(rs: _Stream, a):
    """``Gamma(a, 1)`` draws of the shape of ``a`` by Marsaglia and Tsang's method with ``_N_TRY``
    vectorized trials (no while loop). Each trial is accepted with probability >= 0.95 for the shape
    ``a + 1`` used when ``a < 1`` (``Gamma(a) = Gamma(a + 1) U^(1/a)``), so all eight fail with probability
    below 0.05^8 = 4e-11; the last proposal is then kept."""
    a = jnp.asarray(a)
    dt = a.dtype
    small = a < 1.0
    ab = jnp.where(small, a + 1.0, a)
    d = ab - 1.0 / 3.0
    c = 1.0 / jnp.sqrt(9.0 * d)
    x = rs.normal((_N_TRY,) + a.shape)
    v = (1.0 + c * x) ** 3
    log_u = jnp.log(rs.uniform((_N_TRY,) + a.shape))
    ok = (v > 0) & (log_u < 0.5 * x**2 + d - d * v + d * jnp.log(jnp.where(v > 0, v, 1.0)))
    first = jnp.where(jnp.any(ok, axis=0), jnp.argmax(ok, axis=0), _N_TRY - 1)
    g = d * jnp.take_along_axis(jnp.maximum(v, jnp.finfo(dt).tiny), first[None], 0)[0]
    u = rs.uniform(a.shape)
    # floored at the smallest normal number so that a tiny shape never yields an all-zero Dirichlet row
    return jnp.maximum(jnp.where(small, g * u ** (1.0 / jnp.where(small, a, 1.0)), g), jnp.finfo(dt).tiny)


def _mniw_draw(rs: _Stream, p: MNIW):
    """``(A (D, m), Sigma (D, D))`` from the MNIW ``p``: ``Sigma^-1 ~ Wishart(nu, S^-1)`` by the Bartlett
    decomposition (``Sigma^-1 = C^-T B B^T C^-1`` with ``S = C C^T``, ``B`` lower triangular with
    ``B_ii^2 ~ chi2(nu - i)`` and standard normals below the diagonal), then ``A = M + F Z G^T`` with
    ``F F^T = Sigma``, ``G G^T = K^-1`` and ``Z`` standard normal."""
    d, m = p.M.shape
    dt = p.M.dtype
    gam = _gamma(rs, 0.5 * (p.nu - jnp.arange(d, dtype=dt)))
    b = jnp.tril(rs.normal((d, d)), -1) + jnp.diag(jnp.sqrt(2.0 * gam))
    c = jnp.linalg.cholesky(p.S)
    f = c @ solve_triangular(b, jnp.eye(d, dtype=dt), lower=True).T  # F F^T = C B^-T B^-1 C^T
    sigma = _sym(f @ f.T)
    g = solve_triangular(jnp.linalg.cholesky(p.K), jnp.eye(m, dtype=dt), lower=True).T
    return p.M + f @ rs.normal((d, m)) @ g.T, sigma


def mniw_sample(key, p: MNIW):
    """Draw ``(A (D, m), Sigma (D, D))`` from ``p`` (Bartlett decomposition, see ``_mniw_draw``)."""
    n_u, n_n = _budget(_mniw_draw, p, dtype=p.M.dtype)
    return _mniw_draw(_Stream.from_key(key, n_u, n_n, p.M.dtype), p)


def mniw_logpdf(p: MNIW, a, sigma):
    """``log MN(A; M, Sigma, K^-1) + log IW(Sigma; nu, S)``."""
    d, m = p.M.shape
    cs = jnp.linalg.cholesky(sigma)
    ld_sigma = 2.0 * jnp.sum(jnp.log(jnp.diag(cs)))
    dm = a - p.M
    q = solve_triangular(cs, dm, lower=True)  # Sigma^-1/2 (A - M)
    log_mn = (-0.5 * d * m * _LOG2PI - 0.5 * m * ld_sigma + 0.5 * d * _logdet_pd(p.K)
              - 0.5 * jnp.trace(q @ p.K @ q.T))
    sinv_s = cho_solve((cs, True), p.S)
    log_iw = (0.5 * p.nu * _logdet_pd(p.S) - 0.5 * p.nu * d * math.log(2.0) - multigammaln(0.5 * p.nu, d)
              - 0.5 * (p.nu + d + 1) * ld_sigma - 0.5 * jnp.trace(sinv_s))
    return log_mn + log_iw


def mniw_log_marginal(prior: MNIW, post: MNIW):
    """``log p(Y | X)`` of the data that turned ``prior`` into ``post`` (A and Sigma integrated out)."""
    d = prior.M.shape[0]
    n = post.nu - prior.nu
    return (-0.5 * n * d * math.log(math.pi) + 0.5 * d * (_logdet_pd(prior.K) - _logdet_pd(post.K))
            + 0.5 * prior.nu * _logdet_pd(prior.S) - 0.5 * post.nu * _logdet_pd(post.S)
            + multigammaln(0.5 * post.nu, d) - multigammaln(0.5 * prior.nu, d))


# --------------------------------------------------------------------------- HMM kernels


def forward_filter(log_pi0, trans, log_b, mask=None):
    """Forward algorithm in log space for one sequence.

    ``log alpha_t(k) = log b_t(k) + log sum_j exp(log alpha_{t-1}(j)) pi_jk`` (the log-sum-exp is taken
    with the maximum factored out, as a product with ``trans``); masked steps (padding after the end)
    pass ``alpha`` through unchanged.

    Args:
        log_pi0: ``(K,)`` log initial probabilities (``-inf`` allowed).
        trans: ``(K, K)`` transition probabilities, row ``j`` -> column ``k`` (zeros allowed).
        log_b: ``(T, K)`` log observation likelihoods.
        mask: ``(T,)`` True on real steps (a prefix; default all).

    Returns:
        ``(log_alpha (T, K), log_likelihood)``.
    """
    if mask is None:
        mask = jnp.ones(log_b.shape[0], bool)
    a0 = log_pi0 + log_b[0]

    def step(prev, inp):
        lb, m = inp
        c = jnp.max(prev)
        # sum_j e_j pi_jk as a broadcast product: under vmap a batched matvec is slower on CPU
        cur = jnp.log(jnp.sum(jnp.exp(prev - c)[:, None] * trans, axis=0)) + c + lb
        cur = jnp.where(m, cur, prev)
        return cur, cur

    last, alphas = jax.lax.scan(step, a0, (log_b[1:], mask[1:]))
    return jnp.concatenate([a0[None], alphas]), jax.nn.logsumexp(last)


def _backward_sample(rs: _Stream, log_alpha, trans, mask):
    t, k = log_alpha.shape
    log_trans = jnp.log(trans)
    g = rs.gumbel((t, k))
    z_last = jnp.argmax(log_alpha[-1] + g[-1])

    def step(z_next, inp):
        la, m_next, gt = inp
        z = jnp.where(m_next, jnp.argmax(la + log_trans[:, z_next] + gt), z_next)
        return z, z

    _, zs = jax.lax.scan(step, z_last, (log_alpha[:-1], mask[1:], g[:-1]), reverse=True)
    return jnp.concatenate([zs, z_last[None]]).astype(jnp.int32)


def backward_sample(key, log_alpha, trans, mask=None):
    """Sample ``z (T,)`` from ``p(z_1..T | y)`` given the forward variables of :func:`forward_filter`
    (``z_T ~ alpha_T``, then ``z_t ~ alpha_t(j) pi_{j, z_t+1}`` by the Gumbel-max trick); steps after the
    end repeat the last real state."""
    t, k = log_alpha.shape
    if mask is None:
        mask = jnp.ones(t, bool)
    return _backward_sample(_Stream.from_key(key, t * k, 0, log_alpha.dtype), log_alpha, trans, mask)


def ffbs(key, log_pi0, trans, log_b, mask=None):
    """Forward filtering, backward sampling: ``(z (T,), log p(y))``. Arguments as :func:`forward_filter`."""
    if mask is None:
        mask = jnp.ones(log_b.shape[0], bool)
    log_alpha, ll = forward_filter(log_pi0, trans, log_b, mask)
    return backward_sample(key, log_alpha, trans, mask), ll


def _expand_min_duration(log_pi0, trans, log_b, d: int):
    """The HMM with every state ``k`` split into a chain ``(k, 0) -> .. -> (k, d - 1)`` (steps weighted by
    ``pi_kk``) of which only ``(k, d - 1)`` may leave, so every visit lasts at least ``d`` steps (a last one
    cut by the end of the data excepted) and every allowed path keeps its probability."""
    k = trans.shape[0]
    log_trans = jnp.log(trans)
    big = jnp.full((k, d, k, d), -jnp.inf, log_b.dtype)
    ks = jnp.arange(k)
    if d > 1:  # the forced steps keep the self-transition probability: a path's probability is unchanged
        js = jnp.arange(d - 1)
        stay = jnp.broadcast_to(jnp.diag(log_trans)[:, None], (k, d - 1))
        big = big.at[ks[:, None], js[None, :], ks[:, None], js[None, :] + 1].set(stay)
    out = jnp.where(jnp.eye(k, dtype=bool), log_trans, -jnp.inf)  # stay in (k, d - 1)
    big = big.at[:, d - 1, :, d - 1].set(out)
    big = big.at[:, d - 1, :, 0].set(jnp.where(jnp.eye(k, dtype=bool), -jnp.inf, log_trans))
    init = jnp.full((k, d), -jnp.inf, log_b.dtype).at[:, 0].set(log_pi0)
    return init.reshape(-1), big.reshape(k * d, k * d), jnp.repeat(log_b, d, axis=1)


def viterbi(log_pi0, trans, log_b, mask=None, *, min_duration: int = 1):
    """Most likely state path ``(T,)`` (steps after the end repeat the last real state).

    ``min_duration`` > 1 decodes under the constraint that every segment lasts at least that many steps
    (the last one may be cut by the end of the data), exactly, on the chain-expanded state space."""
    if mask is None:
        mask = jnp.ones(log_b.shape[0], bool)
    if not isinstance(min_duration, (int, np.integer)) or min_duration < 1:
        raise ValueError(f"min_duration must be a positive integer number of steps, got {min_duration!r}.")
    d = int(min_duration)
    if d > 1:
        log_pi0, log_trans, log_b = _expand_min_duration(log_pi0, trans, log_b, d)
    else:
        log_trans = jnp.log(trans)
    d0 = log_pi0 + log_b[0]

    def fwd(prev, inp):
        lb, m = inp
        cand = prev[:, None] + log_trans
        best = jnp.argmax(cand, axis=0)
        cur = jnp.where(m, jnp.max(cand, axis=0) + lb, prev)
        return cur, jnp.where(m, best, jnp.arange(prev.shape[0]))

    last, back = jax.lax.scan(fwd, d0, (log_b[1:], mask[1:]))
    z_last = jnp.argmax(last)

    def bwd(z_next, bp):
        z = bp[z_next]
        return z, z

    _, zs = jax.lax.scan(bwd, z_last, back, reverse=True)
    path = jnp.concatenate([zs, z_last[None]])
    return (path // d if d > 1 else path).astype(jnp.int32)


# --------------------------------------------------------------------------- the sampler


class _Config(NamedTuple):
    n_features: int
    alpha: float
    gamma: float
    kappa: float
    window: int
    init_features: int
    max_runs: int
    bias: bool = True
    eps: float = 0.1


class _Data(NamedTuple):
    x: jax.Array  # (N, T, m) regressors
    y: jax.Array  # (N, T, D) observations
    valid: jax.Array  # (N, T) real steps (a prefix of each row)
    lengths: jax.Array  # (N,) real steps
    stats: tuple  # per-sample outer products (_sample_stats), zero on padding
    cum: tuple  # their cumulative sums over the flattened (N T) axis, with a leading 0: run sums


class _State(NamedTuple):
    f: jax.Array  # (N, L) bool
    z: jax.Array  # (N, T) int32
    a: jax.Array  # (L, D, m)
    sigma: jax.Array  # (L, D, D)
    eta: jax.Array  # (N, L, L)
    best_score: jax.Array
    best_f: jax.Array
    best_z: jax.Array
    accepted: jax.Array  # (4,) flips, births/deaths, shared births/deaths, split-merges
    proposed: jax.Array  # (4,)


def _var_loglik(a, sigma, x, y):
    """``(T, L)`` ``log N(y_t; A_k x_t, Sigma_k)`` for ``x`` ``(T, m)``, ``y`` ``(T, D)``."""
    d = y.shape[-1]
    chol = jnp.linalg.cholesky(sigma)  # (L, D, D)
    eye = jnp.broadcast_to(jnp.eye(d, dtype=y.dtype), chol.shape)
    w = solve_triangular(chol, eye, lower=True)  # L^-1: whitens the residual
    # whitened residuals W (y - A x) as two small matmuls (a batched triangular solve over T is slow on CPU)
    res = jnp.einsum("lde,te->tld", w, y) - jnp.einsum("ldm,tm->tld", w @ a, x)
    logdet = jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * jnp.sum(res**2, axis=-1) - logdet - 0.5 * d * _LOG2PI


def _hmm_params(eta, f):
    """Initial log probabilities (uniform over the active features) and transitions (eq. 5)."""
    w = eta * f[None, :]
    trans = w / jnp.sum(w, axis=1, keepdims=True)
    log_pi0 = jnp.where(f, -jnp.log(jnp.sum(f)), -jnp.inf)
    return log_pi0, trans


def _marginal(eta, f, log_b, valid):
    """``log p(y_i | f, theta, eta)`` by the forward algorithm; ``-inf`` when ``f`` is empty."""
    ok = jnp.any(f)
    log_pi0, trans = _hmm_params(eta, jnp.where(ok, f, jnp.ones_like(f)))
    return jnp.where(ok, forward_filter(log_pi0, trans, log_b, valid)[1], -jnp.inf)


def _neighbours(eta, f, log_b, valid):
    """Marginal likelihoods ``(L,)`` of the one-feature flips of ``f``."""
    flips = f[None, :] ^ jnp.eye(f.shape[0], dtype=bool)
    return jax.vmap(lambda g: _marginal(eta, g, log_b, valid))(flips)


def _log_proposal(ll_nb, ll_cur, eps):
    """Log probabilities ``(L,)`` of the locally balanced flip proposal (``-inf`` for invalid flips)."""
    ok = jnp.isfinite(ll_nb)
    soft = jax.nn.softmax(jnp.where(ok, 0.5 * (ll_nb - ll_cur), -jnp.inf))
    return jnp.log((1.0 - eps) * soft + eps * ok / jnp.maximum(jnp.sum(ok), 1))


def _ibp_log_odds(m, n, alpha_l):
    """``log p(f = 1 | m of the other n - 1 demos) - log p(f = 0 | ..)`` of the collapsed finite IBP."""
    return jnp.log(m + alpha_l) - jnp.log(n - m)


def _flip_move(rs, cfg, state, log_b, data):
    """Metropolis-Hastings flips of one feature per demonstration (locally balanced proposals)."""
    n, nf = state.f.shape
    both = lambda e, f, lb, v: jnp.concatenate([_neighbours(e, f, lb, v), _marginal(e, f, lb, v)[None]])
    ll_all = jax.vmap(both)(state.eta, state.f, log_b, data.valid)
    ll_nb, ll_cur = ll_all[:, :nf], ll_all[:, nf]
    lq = jax.vmap(_log_proposal, (0, 0, None))(ll_nb, ll_cur, cfg.eps)
    k = jnp.argmax(lq + rs.gumbel((n, nf)), axis=1).astype(jnp.int32)
    pick = lambda a: jnp.take_along_axis(a, k[:, None], 1)[:, 0]
    f_new = state.f ^ jax.nn.one_hot(k, nf, dtype=bool)
    ll_new = pick(ll_nb)
    ll_nb2 = jax.vmap(_neighbours)(state.eta, f_new, log_b, data.valid)
    lq2 = jax.vmap(_log_proposal, (0, 0, None))(ll_nb2, ll_new, cfg.eps)
    log_r = ll_new - ll_cur + pick(lq2) - pick(lq)
    log_u = jnp.log(rs.uniform((n,)))

    def accept(f, inp):
        i, ki, lr, lu = inp
        m = (jnp.sum(f[:, ki]) - f[i, ki]).astype(lr.dtype)
        on = ~f[i, ki]
        odds = _ibp_log_odds(m, n, cfg.alpha / nf)
        ok = jnp.isfinite(lr) & (lu < lr + jnp.where(on, odds, -odds))
        return f.at[i, ki].set(jnp.where(ok, on, f[i, ki])), ok

    f, ok = jax.lax.scan(accept, state.f, (jnp.arange(n), k, log_r, log_u))
    return f, jnp.sum(ok), n


def _windows(rs, lengths, valid, window, n):
    """``(n, T)`` masks of random windows of ``window`` real steps, one per row of ``lengths``/``valid``."""
    t = valid.shape[-1]
    span = jnp.maximum(lengths - window, 0)
    start = jnp.floor(rs.uniform((n,)) * (span + 1)).astype(jnp.int32)
    tt = jnp.arange(t)
    return (tt[None] >= start[:, None]) & (tt[None] < start[:, None] + window) & valid


def _birth_move(rs, cfg, prior, state, log_b, data, beta):
    """Births (a feature no other demonstration uses is switched on, its dynamics drawn from the MNIW
    posterior of a random window) and deaths (a feature only this demonstration uses is switched off,
    the freed dynamics drawn from the prior), one proposal per demonstration."""
    n, nf = state.f.shape
    k = jnp.minimum(jnp.floor(rs.uniform((n,)) * nf), nf - 1).astype(jnp.int32)
    win = _windows(rs, data.lengths, data.valid, cfg.window, n)
    q = jax.vmap(lambda x, y, w: mniw_posterior(prior, x, y, w))(data.x, data.y, win)
    a_new, s_new = _vmap_rand(rs, _mniw_draw, q)
    a_pri, s_pri = _vmap_rand(rs, lambda r, _: _mniw_draw(r, prior), jnp.arange(n))
    a_cur, s_cur = state.a[k], state.sigma[k]
    lq_new = jax.vmap(mniw_logpdf)(q, a_new, s_new)
    lq_cur = jax.vmap(mniw_logpdf)(q, a_cur, s_cur)
    lp_new = jax.vmap(mniw_logpdf, (None, 0, 0))(prior, a_new, s_new)
    lp_cur = jax.vmap(mniw_logpdf, (None, 0, 0))(prior, a_cur, s_cur)

    def lik(eta, f, lb, v, ki, an, sn, x, y):
        birth = ~f[ki]
        col = beta * _var_loglik(an[None], sn[None], x, y)[:, 0]
        lb_new = jnp.where(birth & (jnp.arange(nf) == ki)[None, :], col[:, None], lb)
        return _marginal(eta, f.at[ki].set(birth), lb_new, v), _marginal(eta, f, lb, v), col

    ll_new, ll_cur, cols = jax.vmap(lik)(state.eta, state.f, log_b, data.valid, k, a_new, s_new, data.x, data.y)
    birth = ~jnp.take_along_axis(state.f, k[:, None], 1)[:, 0]
    log_r = ll_new - ll_cur + jnp.where(birth, lp_new - lq_new, lq_cur - lp_cur)
    log_u = jnp.log(rs.uniform((n,)))
    odds = _ibp_log_odds(jnp.zeros((), log_b.dtype), n, cfg.alpha / nf)

    def accept(carry, inp):
        f, a, s = carry
        i, ki, lr, lu, bi, an, sn, ap, sp = inp
        free = (jnp.sum(f[:, ki]) - f[i, ki]) == 0
        ok = free & jnp.isfinite(lr) & (lu < lr + jnp.where(bi, odds, -odds))
        f = f.at[i, ki].set(jnp.where(ok, bi, f[i, ki]))
        a = a.at[ki].set(jnp.where(ok, jnp.where(bi, an, ap), a[ki]))
        s = s.at[ki].set(jnp.where(ok, jnp.where(bi, sn, sp), s[ki]))
        return (f, a, s), ok

    (f, a, s), ok = jax.lax.scan(accept, (state.f, state.a, state.sigma),
                                 (jnp.arange(n), k, log_r, log_u, birth, a_new, s_new, a_pri, s_pri))
    # a born feature's column is only needed where it was born (and a dead one nowhere)
    born = (ok & birth)[:, None, None] & (jnp.arange(nf) == k[:, None])[:, None, :]
    return f, a, s, jnp.where(born, cols[..., None], log_b), jnp.sum(ok), n


def _shared_move(rs, cfg, prior, state, log_b, data, beta):
    """Shared birth or death of one feature ``k`` over a set ``S`` of demonstrations: ``S`` is the set of
    demonstrations using another feature ``k0``, or all of them. If no demonstration uses ``k``, it is
    switched on in all of ``S`` with dynamics from the MNIW posterior of a random window of a random
    member of ``S``; if exactly ``S`` uses ``k``, it is switched off there (freed dynamics from the
    prior). The pair ``(k0, k)`` is drawn uniformly, and ``S`` is unchanged by the move, so the two
    directions pair up in one reversible Metropolis-Hastings kernel. A birth in many demonstrations at once
    pays the new feature's prior cost once, which single-demonstration births often cannot."""
    n, nf = state.f.shape
    dt = log_b.dtype
    k0 = jnp.minimum(jnp.floor(rs.uniform(()) * (nf + 1)), nf).astype(jnp.int32)
    k = jnp.minimum(jnp.floor(rs.uniform(()) * nf), nf - 1).astype(jnp.int32)
    members = jnp.where(k0 == nf, jnp.ones(n, bool), state.f[:, jnp.minimum(k0, nf - 1)])
    col = state.f[:, k]
    birth = ~jnp.any(col)
    applicable = (k != k0) & jnp.any(members) & (birth | jnp.all(col == members))
    demo = jnp.argmax(jnp.where(members, 0.0, -jnp.inf) + rs.gumbel((n,)))
    win = _windows(rs, data.lengths[demo][None], data.valid[demo][None], cfg.window, 1)[0]
    q = mniw_posterior(prior, data.x[demo], data.y[demo], win)
    a_new, s_new = _mniw_draw(rs, q)
    a_pri, s_pri = _mniw_draw(rs, prior)
    a_cur, s_cur = state.a[k], state.sigma[k]
    f_new = state.f.at[:, k].set(jnp.where(birth, members, False))
    col_b = beta * jax.vmap(lambda x, y: _var_loglik(a_new[None], s_new[None], x, y)[:, 0])(data.x, data.y)
    lb_new = jnp.where(birth & (jnp.arange(nf) == k)[None, None, :], col_b[..., None], log_b)
    both = lambda e, f0, f1, lb0, lb1, v: (_marginal(e, f1, lb1, v), _marginal(e, f0, lb0, v))
    ll_new, ll_cur = jax.vmap(both)(state.eta, state.f, f_new, log_b, lb_new, data.valid)
    s = jnp.sum(members).astype(dt)
    al = cfg.alpha / nf
    ibp = betaln(s + al, n - s + 1.0) - betaln(al, n + 1.0)  # column k: S instead of none
    log_r = jnp.sum(ll_new - ll_cur) + jnp.where(birth, ibp + mniw_logpdf(prior, a_new, s_new)
                                                 - mniw_logpdf(q, a_new, s_new),
                                                 -ibp + mniw_logpdf(q, a_cur, s_cur) - mniw_logpdf(prior, a_cur, s_cur))
    ok = applicable & jnp.isfinite(log_r) & (jnp.log(rs.uniform(())) < log_r)
    f = jnp.where(ok, f_new, state.f)
    a = state.a.at[k].set(jnp.where(ok, jnp.where(birth, a_new, a_pri), a_cur))
    sg = state.sigma.at[k].set(jnp.where(ok, jnp.where(birth, s_new, s_pri), s_cur))
    log_b = jnp.where(ok & birth & (jnp.arange(nf) == k)[None, None, :], col_b[..., None], log_b)
    return f, a, sg, log_b, ok, applicable


def _transition_counts(z, valid, nf):
    """``(L, L)`` counts of ``j -> k`` transitions between real steps."""
    oh = jax.nn.one_hot(z, nf, dtype=jnp.result_type(float)) * valid[:, None]
    return oh[:-1].T @ oh[1:]


def _sample_eta(rs, cfg, f, counts):
    """``eta | z, f`` for one demonstration: over the active features ``pi_j ~ Dir(gamma + kappa delta_j
    + n_j)`` scaled by a ``Gamma(sum of the prior's active weights)`` total; elsewhere the prior."""
    nf = f.shape[0]
    prior = cfg.gamma + cfg.kappa * jnp.eye(nf, dtype=counts.dtype)
    g = _gamma(rs, prior + counts * f[None, :])
    act = jnp.where(f[None, :], g, 0.0)
    tot = _gamma(rs, jnp.sum(jnp.where(f[None, :], prior, 0.0), axis=1))
    eta_act = tot[:, None] * act / jnp.sum(act, axis=1, keepdims=True)
    return jnp.where(f[None, :], eta_act, _gamma(rs, prior))


def _posteriors(prior, data, z, nf, beta=1.0):
    """MNIW posteriors of every feature given the state sequences (likelihood tempered by ``beta``)."""
    return jax.vmap(lambda *st: _stats_posterior(prior, *st))(*_grouped_stats(data.stats, z, data.valid, nf, beta))


def _score(cfg, prior, post, f, z, valid):
    """Collapsed ``log p(y, z, F)`` given the feature posteriors ``post`` (see :func:`_score_parts`)."""
    counts = jax.vmap(_transition_counts, (0, 0, None))(z, valid, f.shape[1])
    return _score_parts(cfg, prior, post, f, counts)


def _score_parts(cfg, prior, post, f, counts):
    """Collapsed ``log p(y, z, F)``: MNIW evidence per feature, Dirichlet-multinomial transitions per
    demonstration (uniform first state) and the finite IBP over the feature matrix."""
    n, nf = f.shape
    ll_dyn = jnp.sum(jax.vmap(lambda p: mniw_log_marginal(prior, p))(post))
    a = cfg.gamma + cfg.kappa * jnp.eye(nf, dtype=counts.dtype)
    act = f[:, :, None] & f[:, None, :]
    tot_a = jnp.sum(jnp.where(act, a, 0.0), -1)
    tot_n = jnp.sum(jnp.where(act, counts, 0.0), -1)
    row = jnp.where(f, gammaln(jnp.where(f, tot_a, 1.0)) - gammaln(jnp.where(f, tot_a + tot_n, 1.0)), 0.0)
    cell = jnp.where(act, gammaln(a + counts) - gammaln(a), 0.0)
    ff = f.astype(counts.dtype)
    ll_z = jnp.sum(row) + jnp.sum(cell) - jnp.sum(jnp.log(jnp.sum(ff, 1)))
    m = jnp.sum(ff, 0)
    al = cfg.alpha / nf
    ll_f = jnp.sum(betaln(m + al, n - m + 1.0) - betaln(al, 1.0))
    return ll_dyn + ll_z + ll_f


def _runs(z, valid, r_max: int):
    """Maximal constant stretches ("runs") of the state sequences, numbered over all demonstrations.

    Returns ``rid`` ``(N, T)`` (``r_max`` on padding and on runs past ``r_max``), the number of runs,
    each run's feature ``(r_max,)``, and the flattened index of each run's first step ``(r_max + 1,)``
    (``N T`` past the last run; padding between runs holds zero statistics, so run ``r`` sums
    ``cum[first[r + 1]] - cum[first[r]]``)."""
    n, t = z.shape
    start = valid & jnp.concatenate([jnp.ones((n, 1), bool), z[:, 1:] != z[:, :-1]], axis=1)
    rid = (jnp.cumsum(start.reshape(-1)) - 1).reshape(n, t)
    n_runs = jnp.sum(start)
    rid = jnp.where(valid & (rid < r_max), rid, r_max)
    first = jnp.nonzero(start.reshape(-1), size=r_max + 1, fill_value=n * t)[0].astype(jnp.int32)
    feat = z.reshape(-1)[jnp.minimum(first[:r_max], n * t - 1)]
    return rid, n_runs, feat, first


def _collapsed_score(cfg, prior, fstats, f, counts):
    """``log p(y, z, F)`` from per-feature statistics ``fstats`` and transition counts ``(N, L, L)``."""
    post = jax.vmap(lambda *st: _stats_posterior(prior, *st))(*fstats)
    return _score_parts(cfg, prior, post, f, counts)


def _split_merge(rs, cfg, prior, z, f, data, beta):
    """Split-merge of features over whole runs of the state sequences (after Dahl's sequentially
    allocated split-merge and Hughes, Fox and Sudderth 2012), on the collapsed ``p(z, F | y)``.

    Two distinct runs are drawn. Same feature ``k``: split; the first run keeps ``k``, the second moves to
    a feature no demonstration has (drawn uniformly), and every other run of ``k`` follows, in random
    order, the side whose MNIW predictive (given the runs placed so far) explains it better, by a draw;
    the new feature is switched on where it got a run. Different features ``k_a``, ``k_b``: merge ``k_b``
    into ``k_a`` (``k_a`` on wherever either was), allowed where it is the reverse of a split: no
    ``k_a``/``k_b`` transitions and ``k_b`` on exactly where it is used (a split leaves ``k`` on, or off with
    probability 1/2, in a demonstration left with runs of the new feature only). Acceptance uses the collapsed
    score (dynamics, transitions and ``omega`` integrated out) and the allocation probability. The
    dynamics and transitions are redrawn from their conditionals afterwards, by the Gibbs steps."""
    n, nf = f.shape
    r_max = cfg.max_runs
    dt = data.x.dtype
    rid, n_runs, rfeat, first = _runs(z, data.valid, r_max)
    rstats = tuple((c[first[1:]] - c[first[:-1]]) * beta for c in data.cum)  # (R, ..) each
    nr = jnp.maximum(n_runs, 2).astype(dt)
    a = jnp.minimum(jnp.floor(rs.uniform(()) * nr), nr - 1).astype(jnp.int32)
    # the second anchor: uniform, or (half the time) favouring runs whose mean regressor and mean step
    # resemble the first's. The runs and their statistics are the same before and after a split or a
    # merge, so the anchor probabilities cancel in the acceptance ratio.
    real = (jnp.arange(r_max) < n_runs) & (jnp.arange(r_max) != a)
    cnt = jnp.maximum(rstats[3], 1e-12)
    mu = jnp.concatenate([rstats[1][:, :, -1], rstats[0][:, :-1, -1]], axis=1) / cnt[:, None]  # bias column
    sd = jnp.sqrt(jnp.sum(jnp.where(real[:, None], (mu - mu[a]) ** 2, 0.0), 0) / jnp.maximum(nr - 1, 1) + 1e-12)
    near = jnp.where(real, -0.5 * jnp.sum(((mu - mu[a]) / sd) ** 2, axis=1), -jnp.inf)
    logits = jnp.where(real, jnp.logaddexp(jnp.log(0.5) - jnp.log(nr - 1),
                                           jnp.log(0.5) + jax.nn.log_softmax(near)), -jnp.inf)
    if not cfg.bias:
        logits = jnp.where(real, 0.0, -jnp.inf)
    b = jnp.argmax(logits + rs.gumbel((r_max,))).astype(jnp.int32)
    ka, kb = rfeat[a], rfeat[b]
    split = ka == kb
    unused = ~jnp.any(f, axis=0)
    n_unused = jnp.sum(unused)
    knew = jnp.argmax(jnp.where(unused, 0.0, -jnp.inf) + rs.gumbel((nf,))).astype(jnp.int32)
    counts = jax.vmap(_transition_counts, (0, 0, None))(z, data.valid, nf)
    tot = jnp.sum(counts, 0)
    used_a = jnp.any((z == ka) & data.valid, axis=1)
    used_b = jnp.any((z == kb) & data.valid, axis=1)
    merge_ok = ((tot[ka, kb] + tot[kb, ka]) == 0) & jnp.all(f[:, kb] == used_b)
    applicable = (n_runs >= 2) & (n_runs <= r_max) & jnp.where(split, n_unused > 0, merge_ok)

    member = ((rfeat == ka) | (rfeat == kb)) & (jnp.arange(r_max) < n_runs)
    order = jnp.argsort(rs.uniform((r_max,)))
    u = rs.uniform((r_max,))
    take = lambda st, r: jax.tree.map(lambda x: x[r], st)
    logml = lambda st: mniw_log_marginal(prior, _stats_posterior(prior, *st))

    def alloc(carry, p):
        sa, sb, ma, mb, to_b, logq = carry  # side statistics and their log evidences
        r = order[p]
        act = member[r] & (r != a) & (r != b)
        sr = take(rstats, r)
        sa1, sb1 = jax.tree.map(jnp.add, sa, sr), jax.tree.map(jnp.add, sb, sr)
        ma1, mb1 = logml(sa1), logml(sb1)
        la, lb = ma1 - ma, mb1 - mb
        go_b = jnp.where(split, u[p] < jax.nn.sigmoid(lb - la), rfeat[r] == kb)
        lq = jnp.where(go_b, jax.nn.log_sigmoid(lb - la), jax.nn.log_sigmoid(la - lb))
        to_a, to_b_now = act & ~go_b, act & go_b
        sa = jax.tree.map(lambda x, y: jnp.where(to_a, y, x), sa, sa1)
        sb = jax.tree.map(lambda x, y: jnp.where(to_b_now, y, x), sb, sb1)
        carry = (sa, sb, jnp.where(to_a, ma1, ma), jnp.where(to_b_now, mb1, mb), to_b.at[r].set(to_b_now),
                 logq + jnp.where(act, lq, 0.0))
        return carry, None

    sa0, sb0 = take(rstats, a), take(rstats, b)
    init = (sa0, sb0, logml(sa0), logml(sb0), jnp.zeros(r_max, bool).at[b].set(True), jnp.zeros((), dt))
    (_, _, _, _, to_b, logq), _ = jax.lax.scan(alloc, init, jnp.arange(r_max))
    new_feat = jnp.where(split, jnp.where(to_b, knew, rfeat), jnp.where(rfeat == kb, ka, rfeat))
    z_new = jnp.where(data.valid, jnp.concatenate([new_feat, jnp.zeros(1, jnp.int32)])[rid], z)
    has_new = jnp.any((z_new == knew) & data.valid, axis=1)
    # a demonstration left with runs of the new feature only keeps k on or not, with probability 1/2 each;
    # the merge switches k_a on wherever k_b was (and counts the reverse choice)
    lone = jnp.where(split, has_new & ~jnp.any((z_new == ka) & data.valid, axis=1), used_b & ~used_a)
    coin = rs.uniform((n,)) < 0.5
    f_split = f.at[:, knew].set(has_new).at[:, ka].set(jnp.where(lone, coin, f[:, ka]))
    f_merge = f.at[:, ka].set(f[:, ka] | f[:, kb]).at[:, kb].set(False)
    f_new = jnp.where(split, f_split, f_merge)
    n_lone = jnp.sum(lone).astype(dt) * math.log(2.0)
    counts_new = jax.vmap(_transition_counts, (0, 0, None))(z_new, data.valid, nf)
    s_old = _collapsed_score(cfg, prior, _grouped_stats(data.stats, z, data.valid, nf, beta), f, counts)
    s_new = _collapsed_score(cfg, prior, _grouped_stats(data.stats, z_new, data.valid, nf, beta), f_new, counts_new)
    nu = n_unused.astype(dt)
    log_r = s_new - s_old + jnp.where(split, jnp.log(jnp.maximum(nu, 1.0)) - logq + n_lone,
                                      logq - jnp.log(nu + 1.0) - n_lone)
    ok = applicable & jnp.isfinite(log_r) & (jnp.log(rs.uniform(())) < log_r)
    return jnp.where(ok, z_new, z), jnp.where(ok, f_new, f), ok, applicable


def _emissions(a, sigma, data):
    return jax.vmap(_var_loglik, (None, None, 0, 0))(a, sigma, data.x, data.y)


def _sample_states(rs, eta, f, log_b, valid):
    """FFBS of every demonstration: ``(z (N, T), log p(y_i) (N,))``."""

    def one(r, e, fi, lb, v):
        log_pi0, trans = _hmm_params(e, fi)
        log_alpha, ll = forward_filter(log_pi0, trans, lb, v)
        return _backward_sample(r, log_alpha, trans, v), ll

    return _vmap_rand(rs, one, eta, f, log_b, valid)


def _sweep_body(rs, cfg: _Config, prior: MNIW, data: _Data, state: _State, beta, energy: bool = False):
    """One sweep of one chain at inverse temperature ``beta`` (moves 1-6 of the module docstring);
    ``energy``: also return the new state's complete-data log likelihood (for replica exchange)."""
    nf = cfg.n_features
    log_b = beta * _emissions(state.a, state.sigma, data)
    f, acc1, n1 = _flip_move(rs, cfg, state, log_b, data)
    # the moves return the emission columns of the dynamics they changed where those are used
    f, a, s, log_b, acc2, n2 = _birth_move(rs, cfg, prior, state._replace(f=f), log_b, data, beta)
    f, a, s, log_b, acc3, n3 = _shared_move(rs, cfg, prior, state._replace(f=f, a=a, sigma=s), log_b, data, beta)
    z, ll = _sample_states(rs, state.eta, f, log_b, data.valid)
    z, f, acc4, n4 = _split_merge(rs, cfg, prior, z, f, data, beta)
    counts = jax.vmap(_transition_counts, (0, 0, None))(z, data.valid, nf)
    eta = _vmap_rand(rs, lambda r, fi, c: _sample_eta(r, cfg, fi, c), f, counts)
    a, s = _vmap_rand(rs, _mniw_draw, _posteriors(prior, data, z, nf, beta))
    post1 = _posteriors(prior, data, z, nf)
    score = _score(cfg, prior, post1, f, z, data.valid)
    e = jnp.zeros((), a.dtype)
    if energy:
        lb1 = jnp.take_along_axis(_emissions(a, s, data), z[..., None], -1)[..., 0]
        e = jnp.sum(jnp.where(data.valid, lb1, 0.0))
    better = score > state.best_score
    state = _State(f, z, a, s, eta, jnp.where(better, score, state.best_score), jnp.where(better, f, state.best_f),
                   jnp.where(better, z, state.best_z),
                   state.accepted + jnp.stack([acc1, acc2, acc3, acc4]).astype(a.dtype),
                   state.proposed + jnp.stack([n1, n2, n3, n4]).astype(a.dtype))
    return state, (jnp.sum(ll) / beta, score, e)


def _init_body(rs, cfg: _Config, prior: MNIW, data: _Data) -> _State:
    """Features ``0 .. init_features - 1`` on in every demonstration, their dynamics drawn from the MNIW
    posterior of random windows of random demonstrations, the others from the prior; then one FFBS."""
    n = data.y.shape[0]
    nf = cfg.n_features
    demo = jnp.minimum(jnp.floor(rs.uniform((nf,)) * n), n - 1).astype(jnp.int32)
    win = _windows(rs, data.lengths[demo], data.valid[demo], cfg.window, nf)
    q = jax.vmap(lambda i, w: mniw_posterior(prior, data.x[i], data.y[i], w))(demo, win)
    a_q, s_q = _vmap_rand(rs, _mniw_draw, q)
    a_p, s_p = _vmap_rand(rs, lambda r, _: _mniw_draw(r, prior), jnp.arange(nf))
    on = jnp.arange(nf) < cfg.init_features
    a = jnp.where(on[:, None, None], a_q, a_p)
    s = jnp.where(on[:, None, None], s_q, s_p)
    f = jnp.broadcast_to(on, (n, nf))
    eta = _gamma(rs, jnp.broadcast_to(cfg.gamma + cfg.kappa * jnp.eye(nf, dtype=a.dtype), (n, nf, nf)))
    z, _ = _sample_states(rs, eta, f, _emissions(a, s, data), data.valid)
    zero = jnp.zeros(4, a.dtype)
    return _State(f, z, a, s, eta, jnp.asarray(-jnp.inf, a.dtype), f, z, zero, zero)


@jax.jit(static_argnums=0)
def _init_chains(cfg, prior, data, keys):
    dt = data.x.dtype
    n_u, n_n = _budget(lambda rs, p, d: _init_body(rs, cfg, p, d), prior, data, dtype=dt)
    return jax.vmap(lambda k: _init_body(_Stream.from_key(k, n_u, n_n, dt), cfg, prior, data))(keys)


@jax.jit(static_argnums=(0, 1))
def _run_chunk(cfg, exchange, prior, data, states, keys, betas, parity):
    """``keys`` ``(S, 2)``: ``S`` sweeps of the ``C`` chains at inverse temperatures ``betas`` ``(C,)``,
    each sweep followed by replica-exchange proposals between neighbouring temperatures (pairs
    ``(c, c + 1)`` with ``c`` of the sweep's parity, accepted with probability
    ``min(1, exp((beta_c - beta_c+1) (E_c+1 - E_c)))``, ``E`` the complete-data log likelihood)."""
    c_n = betas.shape[0]
    one = jax.tree.map(lambda x: x[0], states)
    dt = data.x.dtype
    body = lambda rs, st, b: _sweep_body(rs, cfg, prior, data, st, b, exchange)
    n_u, n_n = _budget(body, one, betas[0], dtype=dt)

    def sweep(st, k, b):
        return body(_Stream.from_key(k, n_u, n_n, dt), st, b)

    def step(carry, k):
        sts, t = carry
        ks = jax.random.split(k, c_n + 1)
        sts, (ll, sc, e) = jax.vmap(sweep)(sts, ks[:c_n], betas)
        c = jnp.arange(c_n)
        lead = (c % 2 == t % 2) & (c + 1 < c_n)  # c pairs with c + 1
        e_next = jnp.roll(e, -1)
        b_next = jnp.roll(betas, -1)
        log_a = (betas - b_next) * (e_next - e)
        swap = exchange & lead & (jnp.log(jax.random.uniform(ks[c_n], (c_n,), dt)) < log_a)
        partner_swap = jnp.roll(swap, 1)  # c - 1 swapped with c
        perm = jnp.where(swap, c + 1, jnp.where(partner_swap, c - 1, c))
        sts = jax.tree.map(lambda x: x[perm], sts)
        return (sts, t + 1), (ll, sc, swap)

    (states, _), (ll, sc, swaps) = jax.lax.scan(step, (states, parity), keys)
    return states, (ll.T, sc.T, swaps.T)


# --------------------------------------------------------------------------- results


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


def _prepare(pre: Preprocessed, prior: MNIW, ar_order: int, bias: bool, basis=None) -> _Data:
    """The sampler's arrays: regressors (times ``basis.T`` if given, see :func:`_difference_basis`; ``prior``
    must then be in that basis), targets, the real-step mask and per-sample statistics (zero on padding, so
    padding contributes nothing whatever it holds)."""
    x, y, valid = _regressors(pre.data, pre.mask, ar_order, bias)
    if basis is not None:
        x = x @ basis.T
    dtype = jnp.result_type(float)
    xj, yj, vj = jnp.asarray(x, dtype), jnp.asarray(y, dtype), jnp.asarray(valid)
    st = tuple(s * vj[..., None, None] for s in _sample_stats(prior, xj, yj))
    n_flat = vj.size
    flat = [s.reshape((n_flat,) + s.shape[2:]) for s in st + (vj.astype(dtype),)]
    cum = tuple(jnp.concatenate([jnp.zeros((1,) + f.shape[1:], dtype), jnp.cumsum(f, 0)]) for f in flat)
    return _Data(xj, yj, vj, jnp.asarray(pre.lengths - ar_order), st, cum)


def _prepare_in_difference_basis(pre: Preprocessed, prior: MNIW, ar_order: int, bias: bool):
    """``(prior', data, T)``: the sampler's problem, with the lag prior ``prior`` and the regressors both in
    the difference basis ``T`` of :func:`_difference_basis` (map posterior dynamics back with ``A' T``)."""
    basis = _difference_basis(pre.data.shape[-1], ar_order, bias)
    prior = _prior_in_basis(prior, basis)
    return prior, _prepare(pre, prior, ar_order, bias, basis), basis


def _largest_divisor(n, cap):
    return max(d for d in range(1, min(n, cap) + 1) if n % d == 0)


def segment(key, demos, *, fs: float, lengths=None, n_features: int = 12, n_chains: int = 10, n_sweeps: int = 500,
            ar_order: int = 1, bias: bool = True, alpha: float = 1.0, gamma: float = 1.0, kappa: float = 50.0,
            k0: float = 0.1, s0: float = 0.75, nu0: float | None = None, random_walk: bool = True,
            target_fs: float = 20.0, smooth: float | None = 0.05, min_duration: float = 1.0,
            birth_window: float = 1.0, init_features: int = 3, tempering: float | None = None, chunk: int = 50,
            chain_batch: int | None = None, progress: bool = False) -> SegmentResult:
    """Segment demonstrations with the BP-AR-HMM (the adaptive-skills paper eq. 1-7) by MCMC over ``n_chains`` chains.

    The sampler is jitted (chunks of ``lax.scan`` sweeps, chains by ``vmap``); a second call with the same
    shapes and settings reuses the compiled code. There is no gradient: the result is a Monte Carlo
    sample of discrete structure.

    Args:
        key: PRNG key.
        demos: list of ``(T_i, D)`` arrays (different lengths allowed), or a padded ``(N, T, D)`` array with
            ``lengths``; the same channels in every demonstration (e.g. 7 joint angles and a stiffness).
        fs: input sample rate, Hz.
        lengths: ``(N,)`` real samples per row of a padded array (what follows is ignored).
        n_features: truncation ``L`` of the beta process (the library size, an upper bound on the
            behaviours found).
        n_chains, n_sweeps: chains and sweeps per chain (the adaptive-skills paper: 10 runs x 1200 iterations).
        ar_order: VAR order ``r`` (1 in the adaptive-skills paper); bias: add the offset ``b`` to each feature's
        dynamics.
        alpha: IBP mass; gamma, kappa: transition concentration and sticky self-transition weight (eq. 5).
        k0: prior weight of the dynamics' mean ``M0``, in samples (``K0 = k0 mean(x x^T)``, see
            :func:`mniw_prior`); s0, nu0: the noise prior; random_walk: ``M0 = [I 0 .. 0]`` (else 0).
        target_fs, smooth: preprocessing (see :func:`preprocess`).
        min_duration: shortest segment (s) in the decoded labels (exact constrained Viterbi, see
            :func:`viterbi`); 0 decodes without the constraint. The sampler itself is unconstrained.
        birth_window: length (s) of the data window behind a birth proposal.
        init_features: features every demonstration starts with.
        tempering: ``None``: independent chains at the posterior. A number ``beta_min`` in (0, 1): the
            chains form a parallel-tempering ladder ``beta_c = beta_min^(c / (C - 1))`` (chain 0 at the
            posterior) with replica exchange after every sweep; the traces are then per temperature.
        chunk: at most this many sweeps per compiled call (the progress bar updates between calls).
        chain_batch: run the independent chains this many at a time (default: all in one vmapped call,
            except 5 at a time on the CPU with ``ar_order >= 2``: there XLA:CPU's thread pool was seen to
            wedge on 8 or more vmapped chains, every thread idle and the result never ready, where 6 ran in
            seconds). Not with ``tempering`` (replicas exchange states).
        progress: show a tqdm progress bar.

    Returns:
        :class:`SegmentResult` of the chain whose best sample has the highest collapsed score
        ``log p(y, z, F)`` (Fox's and the adaptive-skills paper's choice of the run with the highest log likelihood).
    """
    if chain_batch is None:  # the CPU wedge on many vmapped VAR(2) chains (see the docstring)
        wedges = ar_order >= 2 and tempering is None and jax.default_backend() == "cpu"
        chain_batch = min(n_chains, 5) if wedges else n_chains
    for name, v in (("n_features", n_features), ("n_chains", n_chains), ("n_sweeps", n_sweeps),
                    ("init_features", init_features), ("chunk", chunk), ("ar_order", ar_order),
                    ("chain_batch", chain_batch)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}.")
    if init_features > n_features:
        raise ValueError(f"init_features must be <= n_features = {n_features}, got {init_features}.")
    for name, v in (("alpha", alpha), ("gamma", gamma), ("k0", k0), ("s0", s0), ("birth_window", birth_window)):
        check_positive(name, v)
    for name, v in (("kappa", kappa), ("min_duration", min_duration)):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a non-negative finite number, got {v!r}.")
    if tempering is not None and not 0.0 < tempering < 1.0:
        raise ValueError(f"tempering must be None or a number in (0, 1), got {tempering!r}.")
    if tempering is not None and chain_batch < n_chains:
        raise ValueError(f"chain_batch must be n_chains = {n_chains} with tempering (the replicas exchange "
                         f"states), got {chain_batch}.")
    pre = preprocess(demos, fs, lengths=lengths, target_fs=target_fs, smooth=smooth, ar_order=ar_order)
    n, t, d = pre.data.shape
    if nu0 is not None and not nu0 > d - 1:
        raise ValueError(f"nu0 must exceed D - 1 = {d - 1}, got {nu0!r}.")
    dtype = jnp.result_type(float)
    prior = mniw_prior(pre.data, pre.mask, ar_order=ar_order, bias=bias, k0=k0, s0=s0, nu0=nu0,
                       random_walk=random_walk, scaled=True)
    # the sampler's regressors: lags as differences (float32 accuracy at VAR(2+))
    prior, data, basis = _prepare_in_difference_basis(pre, prior, ar_order, bias)
    window = max(2, int(round(birth_window * pre.fs)))
    cfg = _Config(int(n_features), float(alpha), float(gamma), float(kappa), window, int(init_features),
                  int(min(n * t, max(64, 16 * n))), bool(bias))

    k_init, k_run = jax.random.split(key)
    states = _init_chains(cfg, prior, data, jax.random.split(k_init, n_chains))
    step = _largest_divisor(int(n_sweeps), int(chunk))
    if tempering is None or n_chains == 1:
        betas = np.ones(n_chains)
    else:
        betas = float(tempering) ** (np.arange(n_chains) / (n_chains - 1))
    betas = jnp.asarray(betas, dtype)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_sweeps * n_chains, desc="BP-AR-HMM sweeps x chains")
    groups, lls, scores = [], [], []
    for g0 in range(0, n_chains, chain_batch):
        sl_c = slice(g0, min(g0 + chain_batch, n_chains))
        group = jax.tree.map(lambda x, sl_c=sl_c: x[sl_c], states)
        # the first group keeps k_run, so results with one group do not depend on chain_batch
        keys = jax.random.split(k_run if g0 == 0 else jax.random.fold_in(k_run, g0), n_sweeps)
        g_ll, g_sc = [], []
        for c in range(n_sweeps // step):
            sl = slice(c * step, (c + 1) * step)
            group, (ll, sc, _) = _run_chunk(cfg, tempering is not None, prior, data, group, keys[sl],
                                            betas[sl_c], jnp.asarray(c * step))
            g_ll.append(ll)
            g_sc.append(sc)
            if bar is not None:
                jax.block_until_ready(sc)  # the bar shows finished work, not dispatched work
                bar.update(step * (sl_c.stop - sl_c.start))
        groups.append(group)
        lls.append(jnp.concatenate(g_ll, axis=1))
        scores.append(jnp.concatenate(g_sc, axis=1))
    if bar is not None:
        bar.close()
    states = jax.tree.map(lambda *xs: jnp.concatenate(xs), *groups)
    ll = jnp.concatenate(lls, axis=0)
    sc = jnp.concatenate(scores, axis=0)
    best = int(jnp.argmax(states.best_score))
    d_min = max(1, int(round(min_duration * pre.fs)))
    out = _finish(cfg, d_min, prior, data, states.best_f[best], states.best_z[best])
    zv, a, sigma, trans = (np.asarray(o) for o in out)
    a = a @ basis.astype(a.dtype)  # back to the lags: A = A' T
    n, t = pre.mask.shape
    r = ar_order
    lab_m = np.full((n, t), -1, np.int32)
    lab_in = np.full((n, int(pre.input_lengths.max())), -1, np.int32)
    bounds, times = [], []
    for i in range(n):
        li = int(pre.lengths[i])
        lab_m[i, r:li] = zv[i, : li - r]
        lab_m[i, :r] = zv[i, 0]  # the first r samples have no regressor: they take the first label
        ni = int(pre.input_lengths[i])
        j = np.clip(np.round(np.arange(ni) * pre.fs / pre.input_fs).astype(int), 0, li - 1)
        lab_in[i, :ni] = lab_m[i, j]
        b = labels_to_boundaries(lab_in[i, :ni])
        bounds.append(b)
        times.append(b / pre.input_fs)
    acc = states.accepted / jnp.maximum(states.proposed, 1.0)
    nf = cfg.n_features
    feats = np.stack([np.isin(np.arange(nf), lab_m[i][lab_m[i] >= 0]) for i in range(n)])
    return SegmentResult(jnp.asarray(lab_in), jnp.asarray(lab_m), tuple(bounds), tuple(times), jnp.asarray(feats),
                         jnp.asarray(feats.any(0)), states.best_f[best], jnp.asarray(a), jnp.asarray(sigma),
                         jnp.asarray(trans), ll, sc, best, acc, pre)


@jax.jit(static_argnums=(0, 1))
def _finish(cfg, d_min, prior, data, f, z):
    """Viterbi labels under the posterior-mean dynamics and transitions given the states ``z``."""
    nf = cfg.n_features
    post = _posteriors(prior, data, z, nf)
    d = prior.M.shape[0]
    a = post.M
    sigma = post.S / (post.nu - d - 1.0)[:, None, None]
    counts = jax.vmap(_transition_counts, (0, 0, None))(z, data.valid, nf)
    w = (cfg.gamma + cfg.kappa * jnp.eye(nf, dtype=a.dtype) + counts) * f[:, None, :]
    trans = w / jnp.sum(w, -1, keepdims=True)
    log_b = _emissions(a, sigma, data)

    def vit(fi, tr, lb, v):
        return viterbi(jnp.where(fi, -jnp.log(jnp.sum(fi)), -jnp.inf), tr, lb, v, min_duration=d_min)

    return jax.vmap(vit)(f, trans, log_b, data.valid), a, sigma, trans


# --------------------------------------------------------------------------- metrics


def _label_list(x, name):
    if isinstance(x, (list, tuple)):
        seqs = [np.asarray(s).reshape(-1) for s in x]
    else:
        a = np.asarray(x)
        seqs = [a] if a.ndim == 1 else list(a)
    return [s[s >= 0].astype(int) for s in seqs]


def hamming_error(true, pred) -> float:
    """Fraction of samples whose label differs after the best one-to-one matching of predicted to true
    labels (Hungarian algorithm on the pooled confusion matrix; ``-1`` entries are padding).

    Args:
        true, pred: ``(T,)``, ``(N, T)`` or lists of ``(T_i,)`` integer label sequences of equal lengths.
    """
    from scipy.optimize import linear_sum_assignment

    ts, ps = _label_list(true, "true"), _label_list(pred, "pred")
    if len(ts) != len(ps) or any(a.shape != b.shape for a, b in zip(ts, ps)):
        raise ValueError(f"true and pred must hold the same number of labelled samples per sequence, got "
                         f"{[len(a) for a in ts]} and {[len(b) for b in ps]}.")
    t = np.concatenate(ts)
    p = np.concatenate(ps)
    if t.size == 0:
        raise ValueError("true holds no labelled samples.")
    tu, ti = np.unique(t, return_inverse=True)
    pu, pi = np.unique(p, return_inverse=True)
    conf = np.zeros((len(tu), len(pu)))
    np.add.at(conf, (ti, pi), 1.0)
    rows, cols = linear_sum_assignment(-conf)
    return float(1.0 - conf[rows, cols].sum() / t.size)


def boundary_f1(true_b, pred_b, tol: float) -> float:
    """F1 of predicted boundaries against true ones, each true boundary matched to at most one predicted
    boundary within ``tol`` (same units as the boundaries; optimal one-to-one matching per sequence),
    precision and recall pooled over sequences.

    Args:
        true_b, pred_b: lists (one entry per sequence) of boundary positions, or one 1-D sequence each.
        tol: matching tolerance.
    """
    from scipy.optimize import linear_sum_assignment

    if not np.isfinite(tol) or tol < 0:
        raise ValueError(f"tol must be a non-negative number, got {tol!r}.")
    if not isinstance(true_b, (list, tuple)) or (len(true_b) and np.ndim(true_b[0]) == 0):
        true_b, pred_b = [true_b], [pred_b]
    if len(true_b) != len(pred_b):
        raise ValueError(f"true_b and pred_b must hold the same number of sequences, got {len(true_b)} and "
                         f"{len(pred_b)}.")
    hits = n_true = n_pred = 0
    for tb, pb in zip(true_b, pred_b):
        tb = np.asarray(tb, float).reshape(-1)
        pb = np.asarray(pb, float).reshape(-1)
        n_true += tb.size
        n_pred += pb.size
        if tb.size and pb.size:
            dist = np.abs(tb[:, None] - pb[None, :])
            rows, cols = linear_sum_assignment(np.where(dist <= tol, dist, 1e9))
            hits += int(np.sum(dist[rows, cols] <= tol))
    if n_true == 0 and n_pred == 0:
        return 1.0
    precision = hits / n_pred if n_pred else 0.0
    recall = hits / n_true if n_true else 0.0
    return 0.0 if hits == 0 else float(2 * precision * recall / (precision + recall))
