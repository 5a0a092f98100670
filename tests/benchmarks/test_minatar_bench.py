"""Training throughput on MinAtar Breakout: our DQN (the MinAtar network) at S=1 and S=10 against SB3's DQN.

pytest-benchmark measures; nothing here asserts a time. ``perdpp microbench minatar``
measures the same rows (interleaved repeats) and writes ``leaderboards/minatar.md``.
With ``--benchmark-disable`` each body runs once, briefly, as a smoke test. Needs the
``minatar`` extra; the SB3 row needs stable-baselines3.
"""

from __future__ import annotations

import pytest

pytest.importorskip("minatar", reason="the optional minatar extra is not installed")

from perdpp.bench.microbench import minatar as mb  # noqa: E402


def test_sb3_dqn(benchmark) -> None:
    pytest.importorskip("stable_baselines3")
    steps = 600 if benchmark.disabled else 3000
    res = benchmark.pedantic(lambda: mb._sb3(steps), rounds=1 if benchmark.disabled else 3, iterations=1)
    assert res["steps_per_s"] > 0 and res["wall_s"] > 0


@pytest.mark.parametrize("seeds", [1, 10])
def test_ours(benchmark, seeds: int) -> None:
    steps, seeds = (1000, min(seeds, 2)) if benchmark.disabled else (3000, seeds)
    res = benchmark.pedantic(lambda: mb._ours(seeds, steps), rounds=1 if benchmark.disabled else 3, iterations=1)
    assert res["steps_per_s"] > 0 and {"env_s", "learner_s", "sampler_s"} <= set(res["timing"])
