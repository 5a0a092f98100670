from __future__ import annotations

import sys
import types
from importlib.metadata import EntryPoint

import pytest

from perdpp import agents
from perdpp.agents import registry


def test_builtins_and_defaults() -> None:
    assert set(agents.available()) >= {"dqn", "nstep", "elastic", "pded"}
    assert {n: agents.default_sampler(n) for n in ("dqn", "nstep", "elastic", "pded")} == {
        "dqn": "uniform",
        "nstep": "uniform",
        "elastic": "uniform",
        "pded": "per_dpp",
    }
    with pytest.raises(ValueError, match="unknown agent 'x'.*valid: .*dqn"):
        agents.make("x")


def test_every_agent_takes_every_sampler() -> None:
    from perdpp import samplers

    for name in ("dqn", "nstep", "elastic", "pded"):
        for s in samplers.available():
            assert agents.build(name, s).sampler.name == s


def test_entry_point_agents(monkeypatch: pytest.MonkeyPatch) -> None:
    plugin = types.ModuleType("perdpp_test_plugin")
    plugin.FAST_ELASTIC = registry.AgentSpec(
        "fast_elastic", "elastic", "per", "elastic capped at 2 steps, PER", {"elastic.max_d": 2}
    )
    monkeypatch.setitem(sys.modules, "perdpp_test_plugin", plugin)
    ep = EntryPoint(name="fast_elastic", value="perdpp_test_plugin:FAST_ELASTIC", group="perdpp.agents")
    monkeypatch.setattr(registry, "entry_points", lambda group: [ep] if group == "perdpp.agents" else [])
    monkeypatch.setattr(registry, "_ENTRY_POINTS_LOADED", False)
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    assert "fast_elastic" in agents.available()
    cfg = agents.build("fast_elastic")
    assert cfg.agent.name == "elastic" and cfg.sampler.name == "per" and cfg.elastic.max_d == 2
