"""``agents.make``: a configured agent, ready to train a lockstep group of seeds."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from perdpp.agents.config import ExperimentConfig, build


@dataclass(frozen=True)
class Agent:
    """A configured agent, ready to train a lockstep group of seeds."""

    name: str
    config: ExperimentConfig

    def train(self, seeds: Sequence[int], progress: Callable[[int, int], None] | None = None) -> list[Any]:
        """Train ``seeds`` in lockstep; one result per seed (see ``agents.train``)."""
        from perdpp.agents.loop import train

        return train(self.config, seeds, progress=progress)


def make(name: str, sampler: str | None = None, overrides: Mapping[str, object] | None = None, **keys: object) -> Agent:
    """A configured ``Agent``: ``make("pded", overrides={"agent.lr": 3e-4})``.

    Keyword arguments are keys with ``__`` for the dot (``agent__lr=3e-4``) for convenience.
    """
    merged = dict(overrides or {})
    merged.update({k.replace("__", "."): v for k, v in keys.items()})
    return Agent(name, build(name, sampler, merged))
