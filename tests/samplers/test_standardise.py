"""Row standardisation of the DPP features: the four-rows-at-a-time kernel equals one row at a time, bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp.samplers.features import _standardise_rows_reference, standardise_rows


@settings(max_examples=300, deadline=None)
@given(
    f=st.integers(1, 41),
    k=st.integers(1, 200),
    scale=st.sampled_from([1e-8, 1.0, 1e8]),
    kind=st.sampled_from(["normal", "integers", "constant rows", "one-hot"]),
    seed=st.integers(0, 2**31 - 1),
)
def test_equals_the_row_by_row_reference(f: int, k: int, scale: float, kind: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((f, k)) * scale
    if kind == "integers":
        x = np.round(x)
    elif kind == "constant rows":  # std 0 (and float32-noise-constant) rows become zeros
        x[rng.random(f) < 0.5] = 3.0
        x[0] = np.float64(np.float32(0.1)) * (1 + 1e-15 * rng.random(k))
    elif kind == "one-hot":
        x = (rng.integers(0, max(f, 1), k)[None, :] == np.arange(f)[:, None]).astype(np.float64)
    got, want = x.copy(), x.copy()
    standardise_rows(got)
    _standardise_rows_reference(want)
    assert got.tobytes() == want.tobytes()
