"""Gymnasium tasks the suite trains on: an id, checked, and what the learner needs to know of it.

A Gymnasium id is a task when ``gymnasium.make(id)`` builds an env with a ``Discrete``
action space and a float or boolean ``Box`` observation of any shape (the learner sees
it flattened, in C order). :func:`load_gym_task` makes the env once, checks both spaces
and returns a :class:`GymTask`: the observation's shape and size, whether it is boolean,
the action count and the episode time limit of the id's registration (its ``TimeLimit``
wrapper, e.g. 500 steps for CartPole-v1). An id registered without a time limit is
refused, but for MinAtar's, whose games all end by themselves (:data:`UNLIMITED`).
Any other id raises ``ValueError`` with one line naming the id and, for a space, the
space and what is valid.

MinAtar (Young and Tian 2019; the ``minatar`` package, GPL-3.0, the optional extra
``perdpp-bench[minatar]``) is imported only when an id in its namespace (``MinAtar/``) is
asked for, and then registers its ids (``minatar.gym.register_envs``): ``-v0`` with the
full 6 actions its paper used, ``-v1`` with each game's minimal set; sticky actions with
probability 0.1 and difficulty ramping, the package's defaults, are part of the task.
"""

from __future__ import annotations

import functools
import hashlib
import json
import warnings
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: What a Gymnasium id must provide, as the error messages say it.
VALID_SPACES = "a Discrete action space and a float or boolean Box observation"
#: The id namespace MinAtar registers, and the package that registers it.
MINATAR = "MinAtar/"
#: The namespaces whose ids may lack a registered time limit, because every one of their episodes ends.
UNLIMITED = (MINATAR,)
#: Where a greedy evaluation episode of an id without a time limit is cut (the ALE's customary 108000 frames
#: at frame skip 4): a policy good enough never to lose could otherwise play forever.
UNLIMITED_EVAL_STEPS = 27000


@dataclass(frozen=True)
class GymTask:
    """A checked Gymnasium id.

    ``obs_dim``: the observation's length (flattened); ``obs_shape`` its shape and ``obs_bool``
    whether it is boolean (stored so); ``n_actions`` and ``action_start`` (actions are
    ``action_start + 0 .. n_actions - 1``); ``max_episode_steps``: the registration's time
    limit, None only for the namespaces of :data:`UNLIMITED`; ``entry_point`` and
    ``kwargs``: its registration.
    """

    id: str
    obs_dim: int
    n_actions: int
    action_start: int
    max_episode_steps: int | None
    entry_point: str
    kwargs: str  # the registration's kwargs as canonical JSON
    obs_shape: tuple[int, ...] = ()
    obs_bool: bool = False

    @property
    def eval_step_limit(self) -> int:
        """Where a greedy evaluation episode ends at the latest: the time limit, else :data:`UNLIMITED_EVAL_STEPS`."""
        return self.max_episode_steps if self.max_episode_steps is not None else UNLIMITED_EVAL_STEPS

    @property
    def name(self) -> str:
        return self.id

    def digest(self) -> str:
        """sha256 (hex) of the registration and spaces: it changes when the task the id names does."""
        parts: list[object] = [self.id, self.entry_point, self.kwargs, self.max_episode_steps, self.obs_dim]
        parts.append(self.n_actions)
        if self.obs_shape != (self.obs_dim,) or self.obs_bool:  # a 1-D float task's digest is as it always was
            parts += [list(self.obs_shape), self.obs_bool]
        blob = json.dumps(parts, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()


def make_env(task: GymTask) -> gym.Env:
    """A fresh env of ``task`` (as registered: its own time limit)."""
    register_namespace(task.id)
    return _make(task.id)


def _make(env_id: str) -> gym.Env:
    """``gymnasium.make``, without its warning that a ``-v0`` MinAtar id has a ``-v1``: the suite picks v0 on
    purpose (its full action set is the MinAtar paper's)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date.*", category=DeprecationWarning)
        return gym.make(env_id)


def register_namespace(env_id: str) -> None:
    """Register the ids of ``env_id``'s namespace when an optional package provides it (MinAtar's); a
    ``ValueError`` (one line) says how to install a missing one. Any other id: nothing to do."""
    if not env_id.startswith(MINATAR) or env_id in gym.registry:
        return
    try:
        import minatar.gym as minatar_gym
    except ImportError:
        raise ValueError(
            f"Gymnasium id {env_id!r} needs the minatar package (GPL-3.0, an optional extra): "
            "pip install 'perdpp-bench[minatar]'"
        ) from None
    minatar_gym.register_envs()


@functools.lru_cache(maxsize=64)
def load_gym_task(env_id: str) -> GymTask:
    """The :class:`GymTask` of ``env_id``; ``ValueError`` (one line) when it is unknown, cannot be
    made, or has other spaces than :data:`VALID_SPACES`."""
    register_namespace(env_id)
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        unknown = "unknown " if isinstance(exc, gym.error.UnregisteredEnv) else ""
        raise ValueError(f"{unknown}Gymnasium id {env_id!r}: {_line(exc)}") from None
    try:
        env = _make(env_id)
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
    is_bool = isinstance(obs, spaces.Box) and obs.dtype == np.bool_
    if not isinstance(obs, spaces.Box) or not obs.shape or not (is_bool or np.issubdtype(obs.dtype, np.floating)):
        raise ValueError(
            f"Gymnasium id {env_id!r}: observation space {_describe(obs)} is not supported (valid: {VALID_SPACES})"
        )
    if spec.max_episode_steps is None and not env_id.startswith(UNLIMITED):
        raise ValueError(
            f"Gymnasium id {env_id!r}: its registration has no time limit (max_episode_steps); "
            "valid: ids whose episodes end at a registered limit"
        )
    shape = tuple(int(x) for x in obs.shape)
    return GymTask(
        id=env_id,
        obs_dim=int(np.prod(shape)),
        n_actions=int(act.n),
        action_start=int(act.start),
        max_episode_steps=spec.max_episode_steps,
        entry_point=str(spec.entry_point),
        kwargs=json.dumps(spec.kwargs, sort_keys=True, default=repr),
        obs_shape=shape,
        obs_bool=bool(is_bool),
    )


def is_gym_id(name: str) -> bool:
    """Whether ``name`` is a registered Gymnasium id (for hints where a maze map was expected)."""
    try:
        register_namespace(name)
        gym.spec(name)
    except (gym.error.Error, ValueError):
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
