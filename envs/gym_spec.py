"""Gymnasium tasks the suite trains on: an id, checked, and what the learner needs to know of it.

A Gymnasium id is a task when ``gymnasium.make(id)`` builds an env with a ``Discrete``
action space and a 1-D float ``Box`` observation. :func:`load_gym_task` makes the env
once, checks both spaces and returns a :class:`GymTask`: the observation size, the
action count and the episode time limit of the id's registration (its ``TimeLimit``
wrapper, e.g. 500 steps for CartPole-v1; an id registered without one is refused).
Any other id raises ``ValueError`` with one line naming the id and, for a space, the
space and what is valid.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: What a Gymnasium id must provide, as the error messages say it.
VALID_SPACES = "a Discrete action space and a 1-D float Box observation"


@dataclass(frozen=True)
class GymTask:
    """A checked Gymnasium id.

    ``obs_dim``: the observation's length; ``n_actions`` and ``action_start`` (actions are
    ``action_start + 0 .. n_actions - 1``); ``max_episode_steps``: the registration's time
    limit (an id without one is refused: a greedy episode must end); ``entry_point`` and
    ``kwargs``: its registration.
    """

    id: str
    obs_dim: int
    n_actions: int
    action_start: int
    max_episode_steps: int
    entry_point: str
    kwargs: str  # the registration's kwargs as canonical JSON

    @property
    def name(self) -> str:
        return self.id

    def digest(self) -> str:
        """sha256 (hex) of the registration and spaces: it changes when the task the id names does."""
        blob = json.dumps(
            [self.id, self.entry_point, self.kwargs, self.max_episode_steps, self.obs_dim, self.n_actions],
            separators=(",", ":"),
        )
        return hashlib.sha256(blob.encode()).hexdigest()


def make_env(task: GymTask) -> gym.Env:
    """A fresh env of ``task`` (as registered: its own time limit)."""
    return gym.make(task.id)


@functools.lru_cache(maxsize=64)
def load_gym_task(env_id: str) -> GymTask:
    """The :class:`GymTask` of ``env_id``; ``ValueError`` (one line) when it is unknown, cannot be
    made, or has other spaces than :data:`VALID_SPACES`."""
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        unknown = "unknown " if isinstance(exc, gym.error.UnregisteredEnv) else ""
        raise ValueError(f"{unknown}Gymnasium id {env_id!r}: {_line(exc)}") from None
    try:
        env = gym.make(env_id)
    except Exception as exc:  # noqa: BLE001 - a third-party constructor can raise anything; one line says what
        raise ValueError(
            f"Gymnasium id {env_id!r}: gymnasium.make failed ({type(exc).__name__}: {_line(exc)})"
        ) from None
    try:
        act, obs = env.action_space, env.observation_space
    finally:
        env.close()
    if not isinstance(act, spaces.Discrete):
        raise ValueError(
            f"Gymnasium id {env_id!r}: action space {_describe(act)} is not supported (valid: {VALID_SPACES})"
        )
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1 or not np.issubdtype(obs.dtype, np.floating):
        raise ValueError(
            f"Gymnasium id {env_id!r}: observation space {_describe(obs)} is not supported (valid: {VALID_SPACES})"
        )
    if spec.max_episode_steps is None:
        raise ValueError(
            f"Gymnasium id {env_id!r}: its registration has no time limit (max_episode_steps); "
            "valid: ids whose episodes end at a registered limit"
        )
    return GymTask(
        id=env_id,
        obs_dim=int(obs.shape[0]),
        n_actions=int(act.n),
        action_start=int(act.start),
        max_episode_steps=spec.max_episode_steps,
        entry_point=str(spec.entry_point),
        kwargs=json.dumps(spec.kwargs, sort_keys=True, default=repr),
    )


def is_gym_id(name: str) -> bool:
    """Whether ``name`` is a registered Gymnasium id (for hints where a maze map was expected)."""
    try:
        gym.spec(name)
    except gym.error.Error:
        return False
    return True


def _describe(space: spaces.Space) -> str:
    """A space in one short line: ``Box(shape (4,), float32)``, ``Discrete(2)``, ``Tuple``..."""
    if isinstance(space, spaces.Discrete):
        return f"Discrete({space.n})"
    shape = getattr(space, "shape", None)
    dtype = getattr(space, "dtype", None)
    if shape is not None and dtype is not None:
        return f"{type(space).__name__}(shape {tuple(shape)}, {dtype})"
    return type(space).__name__


def _line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
