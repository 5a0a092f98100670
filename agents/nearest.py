"""Nearest fitted point of each query, per seed: the label an elastic state takes between HDBSCAN refits.

``nearest_labels`` is one numba pass over ``S`` seeds; ``nearest_labels_torch`` is the
batched torch expression it is tested against. The kernel computes the float32 squared
distance ``sum_c (q_c - p_c)^2`` added left to right over the features (one IEEE rounding
per operation, no fused multiply-add, so the same on every CPU) and takes the lowest
index on ties.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit


@njit(cache=True)
def _nearest_kernel(queries, points_t, labels, out_label, out_index):  # pragma: no cover - numba
    """``out_index[s, i]`` = argmin_j of the distance of ``queries[s, i]`` to point j of seed s (first on ties,
    a NaN distance counting as the smallest, as ``torch.argmin``); ``out_label`` its ``labels[s, j]``.

    ``points_t`` float32 ``[S, D, n]`` (transposed, so every pass runs over contiguous points). O(S Q n D).
    """
    n_seeds, n_queries, d = queries.shape
    n = points_t.shape[2]
    acc = np.empty(n, np.float32)
    for s in range(n_seeds):
        for i in range(n_queries):
            q = queries[s, i]
            for j in range(n):
                acc[j] = 0.0
            for c in range(d):
                qc = q[c]
                row = points_t[s, c]
                for j in range(n):
                    u = qc - row[j]
                    acc[j] = acc[j] + u * u
            best = acc[0]
            arg = 0
            for j in range(1, n):
                v = acc[j]
                if v < best or (v != v and best == best):
                    best = v
                    arg = j
            out_index[s, i] = arg
            out_label[s, i] = labels[s, arg]


def nearest_labels_torch(
    queries: torch.Tensor, points: torch.Tensor, labels: torch.Tensor
) -> tuple[np.ndarray, np.ndarray]:
    """Reference: labels ``[S, Q]`` and indices of the nearest of ``points [S, n, D]`` to ``queries [S, Q, D]``."""
    d2 = (queries.unsqueeze(2) - points.unsqueeze(1)).square_().sum(dim=3)
    nearest = d2.argmin(dim=2)
    return labels.gather(1, nearest).numpy(), nearest.numpy()


def transposed(points: torch.Tensor) -> np.ndarray:
    """``points [S, n, D]`` as the float32 ``[S, D, n]`` copy :func:`nearest_labels` reads (make it once per fit)."""
    return np.ascontiguousarray(points.numpy().transpose(0, 2, 1))


def nearest_labels(
    queries: torch.Tensor, points: torch.Tensor, labels: torch.Tensor, points_t: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Labels int64 ``[S, Q]`` of the nearest of ``points`` float32 ``[S, n >= 1, D]`` to each of ``queries``
    float32 ``[S, Q, D]``, and that point's index (:func:`nearest_labels_torch` up to float32 rounding).

    ``points_t``: :func:`transposed` of ``points``, where the caller keeps it between calls.
    """
    s, q = queries.shape[0], queries.shape[1]
    out_label = np.empty((s, q), np.int64)
    out_index = np.empty((s, q), np.int64)
    _nearest_kernel(
        np.ascontiguousarray(queries.numpy()),
        transposed(points) if points_t is None else points_t,
        np.ascontiguousarray(labels.numpy()),
        out_label,
        out_index,
    )
    return out_label, out_index
