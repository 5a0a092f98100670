"""sklearn's HDBSCAN with its edge order made stable: the reference the numba port is held to, label ids included.

sklearn orders the spanning tree's edges with numpy's default ``argsort``, an unstable
sort whose order among tied weights depends on the CPU's SIMD path; the port uses a
stable order (ties in the order Prim's scan added the edges) so that its labels are the
same on every machine. Swapping sklearn's sort for the stable one gives the port's
definition in sklearn's own code.
"""

from __future__ import annotations

import types
import warnings
from typing import Any

import numpy as np
import sklearn.cluster._hdbscan.hdbscan as _sk
from sklearn.cluster import HDBSCAN


class _StableNumpy(types.ModuleType):
    """numpy, but ``argsort`` defaults to a stable sort."""

    def __init__(self) -> None:
        super().__init__("numpy_stable_argsort")

    def __getattr__(self, name: str) -> Any:
        return getattr(np, name)

    @staticmethod
    def argsort(a: Any, axis: int = -1, kind: str | None = None, order: Any = None) -> np.ndarray:
        return np.argsort(a, axis=axis, kind="stable" if kind is None else kind, order=order)


def sklearn_labels(x: np.ndarray, min_cluster_size: int, min_samples: int | None) -> np.ndarray:
    """``HDBSCAN(min_cluster_size, min_samples).fit_predict(x)`` with a stable edge order."""
    saved = _sk.np
    _sk.np = _StableNumpy()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # duplicate points, NaN stabilities of all-equal banks
            return HDBSCAN(min_cluster_size=min_cluster_size, min_samples=min_samples, copy=False).fit_predict(x)
    finally:
        _sk.np = saved
