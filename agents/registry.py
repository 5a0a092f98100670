"""The agent registry: a dict of ``AgentSpec`` filled by ``register`` and the ``perdpp.agents`` entry points.

An agent is a learner (``dqn``, ``nstep``, ``elastic``: the training code in
``agents.loop``) plus a default sampler and optional key overrides. ``pded`` is such a
named combination, the paper's algorithm: the ``elastic`` learner with the ``per_dpp``
sampler and its paper weights (``sampler.weights=paper``, Table 3.1 step 7), so ``pded``
and ``elastic`` + ``per_dpp`` with ``sampler.weights=paper`` build the same config (same
hash); ``elastic`` + ``per_dpp`` alone has per_dpp's default, corrected weights. Every agent runs with every
sampler. Third-party packages add combinations through the entry-point group
``perdpp.agents``; each entry point loads an ``AgentSpec``. The registry imports nothing
of the training code (``agents.agent`` makes an agent from a spec): the configuration
reads it while it builds a config.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points

from perdpp.agents.mechanisms import LEARNERS


@dataclass(frozen=True)
class AgentSpec:
    """A registered agent: a built-in learner, its default sampler, and fixed key overrides."""

    name: str
    learner: str
    default_sampler: str
    description: str
    overrides: Mapping[str, object] = field(default_factory=dict)


_REGISTRY: dict[str, AgentSpec] = {}
_ENTRY_POINTS_LOADED = False


def register(spec: AgentSpec) -> AgentSpec:
    """Add an agent; re-registering a name with a different spec is an error."""
    if spec.learner not in LEARNERS:
        raise ValueError(f"agent {spec.name!r}: unknown learner {spec.learner!r} (valid: {', '.join(LEARNERS)})")
    old = _REGISTRY.get(spec.name)
    if old is not None and old != spec:
        raise ValueError(f"agent {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


register(AgentSpec("dqn", "dqn", "uniform", "DQN (one-step target), the paper's baseline"))
register(AgentSpec("nstep", "nstep", "uniform", "DQN with a fixed n-step return (agent.n_step), Eq. 3.1"))
register(AgentSpec("elastic", "elastic", "uniform", "Elastic Step DQN: HDBSCAN-segmented multi-step returns"))
register(
    AgentSpec(
        "pded",
        "elastic",
        "per_dpp",
        "PER-DPP-Elastic DQN, the paper's = elastic + the per_dpp sampler with its paper weights",
        {"sampler.weights": "paper"},
    )
)


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for ep in entry_points(group="perdpp.agents"):
        obj = ep.load()
        spec = obj() if callable(obj) and not isinstance(obj, AgentSpec) else obj
        if not isinstance(spec, AgentSpec):
            raise TypeError(f"entry point perdpp.agents:{ep.name} did not give an agents.AgentSpec")
        register(spec)


def available() -> list[str]:
    """Registered agent names, sorted."""
    _load_entry_points()
    return sorted(_REGISTRY)


def spec(name: str) -> AgentSpec:
    """The spec of a registered agent; ``ValueError`` listing valid names otherwise."""
    _load_entry_points()
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown agent {name!r} (valid: {', '.join(available())})") from None


def default_sampler(name: str) -> str:
    """The documented default sampler of an agent (``dqn``/``nstep``/``elastic``: uniform; ``pded``: per_dpp)."""
    return spec(name).default_sampler
