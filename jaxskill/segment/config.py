"""The options of :func:`jaxskill.segment.segment`: the BP-AR-HMM's hyperparameters, the preprocessing and the
MCMC schedule, in one frozen, validated, hashable dataclass."""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import SupportsInt, cast

import numpy as np

_INTS = ("n_features", "n_chains", "n_sweeps", "ar_order", "init_features", "chunk")
_POSITIVE = ("alpha", "gamma", "k0", "s0", "target_fs", "birth_window")
_NON_NEGATIVE = ("kappa", "min_duration")
_BOOLS = ("bias", "random_walk")


def _as_int(name: str, v) -> int:
    """``v`` as a positive ``int`` (an integral float such as ``3.0`` is accepted)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        raise TypeError(f"{name} must be a positive integer, got {v!r} ({type(v).__name__}).")
    if not (math.isfinite(v) and float(v).is_integer() and float(v) >= 1):
        raise ValueError(f"{name} must be a positive integer, got {v!r}.")
    return int(cast(SupportsInt, v))  # numbers.Real declares no __int__; int, float and numpy's scalars have it


def _as_float(name: str, v, *, positive: bool) -> float:
    """``v`` as a finite ``float``, ``> 0`` (``positive``) or ``>= 0``; NaN and infinities are rejected."""
    what = "a positive finite number" if positive else "a non-negative finite number"
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        raise TypeError(f"{name} must be {what}, got {v!r} ({type(v).__name__}).")
    v = float(v)
    if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
        raise ValueError(f"{name} must be {what}, got {v!r}.")
    return v


@dataclasses.dataclass(frozen=True, kw_only=True)
class SegmentConfig:
    """Options of :func:`jaxskill.segment.segment` (model, preprocessing and sampler), frozen and hashable:
    two equal configs reuse the same compiled sampler. Vary one option with
    ``dataclasses.replace(config, n_sweeps=100)``.

    Every field is checked on construction; a bad value raises ``ValueError`` and a value of the wrong
    type ``TypeError``, both naming the field. Integers accept integral floats (``3.0``); numbers are
    stored as ``int`` / ``float``, so that equal settings compare and hash equal.

    Model (the adaptive-skills paper eq. 1-7):

    * ``n_features``: truncation ``L`` of the beta process, the library size (an upper bound on the
      behaviours found). Positive integer, default 12.
    * ``ar_order``: VAR order ``r`` (1 in the adaptive-skills paper). Positive integer, default 1.
    * ``bias``: add the offset ``b`` to each feature's dynamics (Fox's "MNIW-N"). Default True.
    * ``alpha``: IBP mass (dimensionless, > 0), default 1.
    * ``gamma``, ``kappa``: transition concentration (> 0) and sticky self-transition weight (>= 0) of eq. 5,
      pseudo-counts; defaults 1 and 50.
    * ``k0``: prior weight of the dynamics' mean ``M0``, in samples (``K0 = k0 mean(x x^T)``, see
      :func:`jaxskill.segment.mniw_prior`); > 0, default 0.1.
    * ``s0``: noise prior scale, ``S0 = s0 cov(first differences)`` (dimensionless, > 0), default 0.75.
    * ``nu0``: noise prior degrees of freedom; ``None``: ``D + 2`` (Fox). A number must be finite and, checked
      by :func:`jaxskill.segment.segment` once ``D`` is known, exceed ``D - 1``.
    * ``random_walk``: prior mean ``M0 = [I 0 .. 0]`` (``y_t = y_{t-1}``) instead of 0. Default True.

    Preprocessing (:func:`jaxskill.segment.preprocess`):

    * ``target_fs``: model rate, Hz (> 0; 20 in the adaptive-skills paper; never above the input rate).
    * ``smooth``: Gaussian smoothing standard deviation, s (>= 0); ``None`` or 0: none beyond the
      anti-aliasing. Default 0.05.

    Decoding:

    * ``min_duration``: shortest segment in the decoded labels, s (>= 0; exact constrained Viterbi, see
      :func:`jaxskill.segment.viterbi`); 0 decodes without the constraint. The sampler itself is
      unconstrained. Default 1.

    Sampler:

    * ``n_chains``, ``n_sweeps``: chains, and sweeps per chain (positive integers; the adaptive-skills
      paper: 10 runs x 1200 iterations). Defaults 10 and 500.
    * ``birth_window``: length of the data window behind a birth proposal, s (> 0), default 1.
    * ``init_features``: features every demonstration starts with (positive integer <= ``n_features``),
      default 3.
    * ``tempering``: ``None`` (default): independent chains at the posterior. A number ``beta_min`` in
      (0, 1): the chains form a parallel-tempering ladder ``beta_c = beta_min^(c / (C - 1))`` (chain 0 at
      the posterior) with replica exchange after every sweep; the traces are then per temperature.
    * ``chunk``: at most this many sweeps per compiled call (the progress bar updates between calls);
      positive integer, default 50.
    * ``chain_batch``: run the independent chains this many at a time (positive integer). ``None``
      (default): all in one vmapped call, except 5 at a time on the CPU with ``ar_order >= 2``: there
      XLA:CPU's thread pool was seen to wedge on 8 or more vmapped chains, every thread idle and the result
      never ready, where 6 ran in seconds. With ``tempering`` it must be ``None`` or at least ``n_chains``
      (the replicas exchange states).
    """

    n_features: int = 12
    n_chains: int = 10
    n_sweeps: int = 500
    ar_order: int = 1
    bias: bool = True
    alpha: float = 1.0
    gamma: float = 1.0
    kappa: float = 50.0
    k0: float = 0.1
    s0: float = 0.75
    nu0: float | None = None
    random_walk: bool = True
    target_fs: float = 20.0
    smooth: float | None = 0.05
    min_duration: float = 1.0
    birth_window: float = 1.0
    init_features: int = 3
    tempering: float | None = None
    chunk: int = 50
    chain_batch: int | None = None

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        for name in _INTS:
            put(name, _as_int(name, getattr(self, name)))
        if self.chain_batch is not None:
            put("chain_batch", _as_int("chain_batch", self.chain_batch))
        for name in _POSITIVE:
            put(name, _as_float(name, getattr(self, name), positive=True))
        for name in _NON_NEGATIVE:
            put(name, _as_float(name, getattr(self, name), positive=False))
        if self.smooth is not None:
            put("smooth", _as_float("smooth", self.smooth, positive=False))
        if self.nu0 is not None:
            put("nu0", _as_float("nu0", self.nu0, positive=True))
        for name in _BOOLS:
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"{name} must be a bool, got {v!r} ({type(v).__name__}).")
            put(name, bool(v))
        if self.tempering is not None:
            t = self.tempering
            if isinstance(t, (bool, np.bool_)) or not isinstance(t, numbers.Real):
                raise TypeError(f"tempering must be None or a number in (0, 1), got {t!r} ({type(t).__name__}).")
            if not 0.0 < t < 1.0:  # also False for NaN
                raise ValueError(f"tempering must be None or a number in (0, 1), got {t!r}.")
            put("tempering", float(t))
        if self.init_features > self.n_features:
            raise ValueError(f"init_features must be <= n_features = {self.n_features}, got {self.init_features}.")
        if self.tempering is not None and self.chain_batch is not None and self.chain_batch < self.n_chains:
            raise ValueError(f"chain_batch must be n_chains = {self.n_chains} with tempering (the replicas exchange "
                             f"states), got {self.chain_batch}.")
