"""pytest-benchmark of the sampler diagnostics' per-update cost, beside the PER draw it accompanies.

Run: ``.venv/bin/pytest tests/benchmarks/test_sampler_diagnostics_bench.py --benchmark-only``.
Shape of ``perdpp train --seeds 0-9``: 10 seeds, batch 32, the maze's 10 observation
numbers, 8 actions, 5000 transitions held per seed; one epoch is 500 updates. CI runs it with
``--benchmark-disable`` (one execution each, no timing asserted).
"""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import samplers
from perdpp.agents import sampler_diagnostics as sd

S, B, D, A, N = 10, 32, 10, 8, 5000


@pytest.fixture(scope="module")
def group() -> samplers.GroupedReplay:
    rng = np.random.default_rng(0)
    g = samplers.make_group("per", S, 50_000, (D,), seeds=list(range(S)), num_actions=A)
    g.add(
        np.repeat(np.arange(S), N),
        rng.random((S * N, D)).astype(np.float32),
        rng.integers(0, A, S * N),
        rng.random(S * N),
        rng.random((S * N, D)).astype(np.float32),
        np.zeros(S * N, bool),
    )
    return g


@pytest.mark.benchmark(group="sampler diagnostics, per update (10 seeds, B=32)")
@pytest.mark.parametrize("part", ["per_sample", "observe_counts_cells", "observe_with_diversity"])
def test_diagnostics_update(benchmark, group: samplers.GroupedReplay, part: str) -> None:
    batch = group.sample(B)
    if part == "per_sample":
        benchmark(group.sample, B)
        return
    diag = sd.SamplerDiagnostics(group.storage, A, diversity_every=1 if part == "observe_with_diversity" else 10**9)
    diag.observe(batch)  # the reference kernel is built at the first update
    out: list[dict[str, float | None]] = []

    def update() -> None:  # an epoch of 500 updates, as train.epoch_steps: close_epoch amortised in
        diag.observe(batch)
        if diag._epoch_updates == 500:
            out[:] = diag.close_epoch()

    benchmark(update)
    out = out or diag.close_epoch()
    assert len(out) == S and all(r["reuse_gini"] is not None for r in out)
