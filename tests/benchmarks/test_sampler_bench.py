"""pytest-benchmark microbenchmarks of the samplers (PER vs peers, every rule's sample + update, greedy MAP vs numpy).

Run: ``.venv/bin/pytest tests/benchmarks/test_sampler_bench.py --benchmark-only``
(add ``-m "not slow"`` to skip capacity 1e6). CI runs them with
``--benchmark-disable``: each body executes once as a smoke test and no
timing is ever asserted. The published page comes from
``perdpp microbench samplers`` (bench/microbench/samplers.py), which uses the
same adapters.
"""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import samplers
from perdpp.bench.microbench import samplers as mb

LIBS = mb.available_per_libs()
CAPACITIES = [pytest.param(100_000, id="1e5"), pytest.param(1_000_000, id="1e6", marks=pytest.mark.slow)]
_ADAPTERS: dict[tuple[str, int], object] = {}


def adapter(lib: str, capacity: int):
    if lib not in LIBS:
        pytest.skip(f"{lib} not installed (pip install '.[peers]')")
    key = (lib, capacity)
    if key not in _ADAPTERS:
        if any(c != capacity for _, c in _ADAPTERS):
            _ADAPTERS.clear()  # one capacity at a time keeps memory bounded
        _ADAPTERS[key] = mb.PEERS[lib][1](capacity, mb._data(capacity, seed=capacity))
    return _ADAPTERS[key]


@pytest.mark.benchmark(group="per")
@pytest.mark.parametrize("op", mb.PER_OPS)
@pytest.mark.parametrize("lib", list(mb.PEERS))
@pytest.mark.parametrize("capacity", CAPACITIES)
def test_per(benchmark, capacity, lib, op):
    benchmark.group = f"per {op} capacity={capacity:,}"
    td = np.abs(np.random.default_rng(1).normal(size=256)) + 0.01
    fn = mb.per_op(adapter(lib, capacity), op, td)
    fn()  # warm
    benchmark(fn)


_RULES: dict[str, mb.RuleBench] = {}


def rule_bench(name: str) -> mb.RuleBench:
    if name not in _RULES:
        _RULES[name] = mb.RuleBench(name, mb.RULE_CAPACITY, mb._data(mb.RULE_CAPACITY, seed=mb.RULE_CAPACITY))
    return _RULES[name]


@pytest.mark.benchmark(group="rules")
@pytest.mark.parametrize("batch_size", mb.RULE_BATCHES)
@pytest.mark.parametrize("name", mb.rule_names())
def test_rule_sample_update(benchmark, name, batch_size):
    benchmark.group = f"sample({batch_size}) + update({batch_size}) capacity={mb.RULE_CAPACITY:,}"
    td = np.abs(np.random.default_rng(1).normal(size=batch_size)) + 0.01
    fn = rule_bench(name).op(batch_size, td)
    fn()  # warm
    benchmark(fn)
    assert rule_bench(name).buf.stats()["samples"] >= 2


def test_rule_table_has_a_row_for_every_registered_rule():
    """The page's rule table: every registered rule (laber and per_laber among them), both batch sizes, ratios."""
    names = mb.rule_names()
    assert sorted(names) == sorted(samplers.available())
    assert {"uniform", "per", "dpp", "per_dpp", "laber", "per_laber"} <= set(names)
    rules = mb.bench_rules(2_000, rounds=2, calls=2, batches=(8, 32))
    assert set(rules) == {(n, b) for n in names for b in (8, 32)}
    assert all(v > 0 for v in rules.values())
    lines = mb.render_rules(rules, 2_000)
    table = [line for line in lines if line.startswith("| ") and not line.startswith("| rule")]
    assert [line.split(" | ")[0][2:] for line in table] == names
    assert "| rule | sample(8) + update(8) | sample(32) + update(32) | / per (B = 8) | / per (B = 32) |" in lines
    per_row = next(line for line in table if line.startswith("| per |"))
    assert per_row.endswith("| 1.00x | 1.00x |")
    page = mb.render({}, {(2_000, "ours", op): 1.0 for op in mb.PER_OPS}, [], {}, {}, True, "cmd", rules, 2_000)
    assert "## Every rule: sample + update" in page and "| laber |" in page and "| per_laber |" in page


GREEDY = [(k, m) for k in (256, 1024, 4096) for m in (32, 64, 128)]


@pytest.fixture(scope="module")
def features():
    rng = np.random.default_rng(2018)
    return {k: rng.normal(size=(k, mb.GREEDY_D)) for k in (256, 1024, 4096)}


def _greedy_param(k, m):
    marks = [pytest.mark.slow] if k == 4096 else []
    return pytest.param(k, m, id=f"K{k}-m{m}", marks=marks)


@pytest.mark.benchmark(group="greedy_map")
@pytest.mark.parametrize("impl", ["ours", "numpy_reference"])
@pytest.mark.parametrize("k,m", [_greedy_param(k, m) for k, m in GREEDY])
def test_greedy_map(benchmark, features, k, m, impl):
    benchmark.group = f"greedy_map K={k} m={m}"
    x = features[k]
    h = samplers.median_bandwidth(x)
    if impl == "ours":
        fn = lambda: samplers.greedy_map(x, m, bandwidth=h)  # noqa: E731
    else:
        fn = lambda: mb.reference_greedy_map(x, m, h)  # noqa: E731
    out = fn()
    assert len(out) == m
    benchmark(fn)
