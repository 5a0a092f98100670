"""A hypothesis strategy for candidate feature columns with repeats, shared by the median and greedy MAP tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st


@st.composite
def candidates(draw: st.DrawFn) -> np.ndarray:
    """Feature columns [F, K] drawn from a few distinct ones: random, small-integer, rounded, all equal."""
    k = draw(st.integers(2, 128))
    f = draw(st.integers(1, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    distinct = draw(st.integers(1, k))
    kind = draw(st.sampled_from(["normal", "integers", "rounded", "equal", "standardised"]))
    if kind == "normal":
        base = rng.standard_normal((f, distinct))
    elif kind == "integers":  # many exactly tied distances
        base = rng.integers(0, 3, (f, distinct)).astype(np.float64)
    elif kind == "rounded":
        base = np.round(rng.standard_normal((f, distinct)), 1)
    elif kind == "equal":  # every distance 0: the heuristic's 1.0
        base = rng.standard_normal((f, 1))
    else:  # the sampler's own features: maze-like transitions, standardised per batch
        raw = np.zeros((f, distinct))
        raw[: f // 2] = rng.integers(0, 16, (f // 2, distinct)) / 15.0
        raw[f // 2 :] = rng.integers(0, 2, (f - f // 2, distinct))
        base = raw
    xt = np.ascontiguousarray(base[:, rng.integers(0, base.shape[1], k)])
    if kind == "standardised":
        from perdpp.samplers.features import standardise_rows

        standardise_rows(xt)
    return xt
