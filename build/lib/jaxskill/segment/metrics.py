"""Segmentation metrics against ground-truth labels: the Hamming error after the best label matching and
the F1 score of boundaries within a tolerance."""

from __future__ import annotations

import numpy as np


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
