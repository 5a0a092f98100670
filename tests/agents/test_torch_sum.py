"""Bias-gradient column sums against torch's own ``sum(dim=1)``, bit for bit, in this process."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perdpp.agents.torch_sum import column_sums_into, vector_lanes, wide_columns

SETTINGS = settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])


def _ours(x: np.ndarray) -> np.ndarray:
    out = np.empty((x.shape[0], 1, x.shape[2]), np.float32)
    column_sums_into((x,), np.array([wide_columns(x.shape[2], vector_lanes())], np.int64), (out,))
    return out


@SETTINGS
@given(st.integers(1, 12), st.integers(1, 600), st.integers(2, 140), st.integers(0, 2**32 - 1),
       st.sampled_from(["normal", "wide", "signed zeros", "integers"]))
def test_column_sums_equal_torch(s: int, n: int, c: int, seed: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((s, n, c)).astype(np.float32)
    if kind == "wide":  # magnitudes over many binades: every addition order rounds differently
        x *= np.exp(rng.standard_normal((s, n, c)) * 6).astype(np.float32)
    elif kind == "signed zeros":
        x[x < 0.5] = -0.0
    elif kind == "integers":
        x = rng.integers(-3, 4, (s, n, c)).astype(np.float32)
    torch.set_num_threads(1)
    ref = torch.from_numpy(x).sum(dim=1, keepdim=True).numpy()
    np.testing.assert_array_equal(_ours(x).view(np.int32), ref.view(np.int32))
