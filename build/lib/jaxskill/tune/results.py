"""What the tuner and the baselines return, and rollouts-to-reach on their traces."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .problem import Params, Profile


class Trace(NamedTuple):
    """What a search evaluated, one row per candidate in order (numpy): cumulative ``rollouts`` after it,
    training ``loss``, ``success`` rate, ``mean_stiffness`` (N/m) and ``peak_force`` (N)."""

    rollouts: np.ndarray
    loss: np.ndarray
    success: np.ndarray
    mean_stiffness: np.ndarray
    peak_force: np.ndarray


class TuneResult(NamedTuple):
    """:func:`tune`'s result: final ``params`` and ``profile``; per step ``loss``, ``grad_norm`` and
    ``grad_finite`` (non-finite steps are not applied); ``trace``; ``rollouts`` used (value-and-gradient
    rollouts, the final evaluation included); ``success_rate`` on the training batch at the final params."""

    params: Params
    profile: Profile
    loss: np.ndarray
    grad_norm: np.ndarray
    grad_finite: np.ndarray
    trace: Trace
    rollouts: int
    success_rate: float


class SearchResult(NamedTuple):
    """A baseline's result: the best ``params`` / ``profile`` (by training loss), its ``loss`` and
    ``success_rate`` on the training batch, the ``trace`` and the ``rollouts`` used."""

    params: Params
    profile: Profile
    loss: float
    success_rate: float
    trace: Trace
    rollouts: int


class Evaluation(NamedTuple):
    """Per-variation results ``(B,)``: ``margin`` (m), ``success``, ``peak_force`` (N, max over time of
    the band force's norm), ``mean_stiffness`` (N/m, over time and axes), ``loss``."""

    margin: np.ndarray
    success: np.ndarray
    peak_force: np.ndarray
    mean_stiffness: np.ndarray
    loss: np.ndarray

    def summary(self) -> dict:
        return {"success_rate": float(np.mean(self.success)),
                "mean_stiffness_N_per_m": float(np.mean(self.mean_stiffness)),
                "peak_force_N": float(np.mean(self.peak_force)), "peak_force_N_max": float(np.max(self.peak_force)),
                "margin_mm_min": 1e3 * float(np.min(self.margin)), "margin_mm_mean": 1e3 * float(np.mean(self.margin)),
                "variations": int(self.margin.shape[0])}



def _trace_of(loss, aux, start=0):
    b = loss.shape[1]
    n = loss.shape[0]
    return Trace(start + b * np.arange(1, n + 1), loss.mean(1), aux["success"].astype(float).mean(1),
                 aux["mean_stiffness"].mean(1), aux["peak_force"].mean(1))



def rollouts_to_reach(trace: Trace, *, loss: float | None = None, success: float | None = None,
                      mean_stiffness: float | None = None):
    """Rollouts after the first evaluated candidate that meets every given criterion (training loss <=
    ``loss``, success rate >= ``success``, mean stiffness <= ``mean_stiffness`` N/m); None if none does."""
    ok = np.ones(trace.loss.shape, bool)
    if loss is not None:
        ok &= trace.loss <= loss
    if success is not None:
        ok &= trace.success >= success
    if mean_stiffness is not None:
        ok &= trace.mean_stiffness <= mean_stiffness
    idx = np.flatnonzero(ok)
    return int(trace.rollouts[idx[0]]) if idx.size else None
