"""The paper's classifier score: F1 under the best mapping of clusters to configurations (paper 2.6).

Clustering is unsupervised, so cluster c means nothing until it is mapped to a configuration. The
paper computes the F1 score for every permutation of the cluster labels and keeps the best; with
perfect clustering exactly one permutation scores 1.0 and serves as the map. Here, per problem:

    C[c, t]  = number of series in cluster c whose true configuration is t     (K x K counts)
    F1_t     = 2 C[c, t] / (|cluster c| + |class t|)   for the cluster c mapped to t
    F1       = mean over the K configurations (macro average: every configuration counts alike,
               so a configuration that is never identified scores 0 whatever its share)

The best map maximises the sum of ``S[c, t] = 2 C[c, t] / (|c| + |t|)`` over a permutation: an
assignment problem. ``method="exact"`` scores all K! permutations (the paper; K <= 8);
``"hungarian"`` solves it with ``scipy.optimize.linear_sum_assignment`` for any K and reaches the same
best score (a tie may pick another map of equal score). ``"auto"``: exact up to K = 6.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import linear_sum_assignment

_EXACT_MAX_K = 8


def _score_matrix(pred: np.ndarray, true: np.ndarray, k: int) -> np.ndarray:
    """S (P, K, K): S[p, c, t] = 2 C[c, t] / (|c| + |t|), 0 where both are empty."""
    n_problems = pred.shape[0]
    counts = np.zeros((n_problems, k, k))
    np.add.at(counts, (np.arange(n_problems)[:, None], pred, true), 1.0)
    size = counts.sum(2)[:, :, None] + counts.sum(1)[:, None, :]
    return np.divide(2.0 * counts, size, out=np.zeros_like(counts), where=size > 0)


def f1_best_permutation(pred, true, n_classes: int | None = None, method: str = "auto"):
    """Macro F1 (P,) of cluster labels ``pred`` (P, N) against configurations ``true`` (P, N) under
    the best map, and that map (P, K): ``mapping[p, c]`` is the configuration of cluster c.

    1-D inputs (N,) give a float and a (K,) map. Labels are integers in [0, n_classes), by default
    ``max(pred, true) + 1``.
    """
    pred, true = np.asarray(pred), np.asarray(true)
    single = pred.ndim == 1
    pred, true = np.atleast_2d(pred), np.atleast_2d(true)
    if pred.shape != true.shape or pred.ndim != 2:
        raise ValueError(f"pred and true must have the same shape (P, N), got {pred.shape} and {true.shape}")
    if not (np.issubdtype(pred.dtype, np.integer) and np.issubdtype(true.dtype, np.integer)):
        raise ValueError(f"labels must be integers, got {pred.dtype} and {true.dtype}")
    k = int(max(pred.max(), true.max())) + 1 if n_classes is None else int(n_classes)
    if pred.min() < 0 or true.min() < 0 or max(pred.max(), true.max()) >= k:
        raise ValueError(
            f"labels must lie in [0, {k}), got pred in [{pred.min()}, {pred.max()}], "
            f"true in [{true.min()}, {true.max()}]"
        )
    if method == "auto":
        method = "exact" if k <= 6 else "hungarian"
    scores = _score_matrix(pred, true, k)
    if method == "exact":
        if k > _EXACT_MAX_K:
            raise ValueError(
                f"method 'exact' enumerates K! maps; use 'hungarian' for K = {k} > {_EXACT_MAX_K}"
            )
        perms = np.array(list(itertools.permutations(range(k))))  # (K!, K): cluster c -> perm[c]
        totals = scores[:, np.arange(k)[None, :], perms].sum(-1)  # (P, K!)
        best = totals.argmax(1)
        f1, mapping = totals[np.arange(len(best)), best] / k, perms[best]
    elif method == "hungarian":
        mapping = np.empty((pred.shape[0], k), dtype=np.int64)
        f1 = np.empty(pred.shape[0])
        for p, s in enumerate(scores):
            rows, cols = linear_sum_assignment(s, maximize=True)
            mapping[p, rows] = cols
            f1[p] = s[rows, cols].sum() / k
    else:
        raise ValueError(f"method must be 'auto', 'exact' or 'hungarian', got {method!r}")
    return (float(f1[0]), mapping[0]) if single else (f1, mapping)
