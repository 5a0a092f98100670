"""The paper's grid maze as a single Gymnasium environment."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from perdpp.envs import render
from perdpp.envs.catalog import load_map
from perdpp.envs.dynamics import OBS_SIZE, Rewards, observation_table, step_batch
from perdpp.envs.maze_map import MazeMap
from perdpp.envs.starts import check_start, draw_start, valid_starts

RENDER_MODES = ("ansi", "rgb_array")


def observation_space() -> spaces.Box:
    """float32 [10] in [-1, 1]: dx, dy, then 8 obstacle-or-outside bits."""
    return spaces.Box(low=-1.0, high=1.0, shape=(OBS_SIZE,), dtype=np.float32)


MAX_EPISODE_STEPS = 100
"""The suite's episode limit: every registered id's ``max_episode_steps`` and the vector env's default."""

_NO_LIMIT = np.iinfo(np.int64).max


def check_action(action: Any) -> int:
    """``action`` as an int in 0..7; floats, strings, bools and arrays of other shapes are refused."""
    if isinstance(action, np.ndarray) and action.shape == () and np.issubdtype(action.dtype, np.integer):
        action = action.item()
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)) or not 0 <= action < 8:
        raise ValueError(f"action must be an int in 0..7, got {action!r}")
    return int(action)


def check_max_episode_steps(max_episode_steps: int) -> int:
    """Validate ``max_episode_steps`` (a positive integer, bools refused)."""
    if (
        isinstance(max_episode_steps, (bool, np.bool_))
        or not isinstance(max_episode_steps, (int, np.integer))
        or max_episode_steps < 1
    ):
        raise ValueError(f"max_episode_steps must be a positive integer, got {max_episode_steps!r}")
    return int(max_episode_steps)


class MazeEnv(gym.Env[np.ndarray, np.int64]):
    """The 16x16 grid maze of "PER-DPP Sampling Framework and Its Application in Path Planning" (J. Wang, arXiv
    2503.07411, 3.3).

    ## Description
    An agent walks a rectangular grid of free cells and obstacles from a start
    cell to a goal cell, one cell per step in one of 8 directions. Touching an
    obstacle ends the episode; walking off the grid leaves the agent in place.
    The paper's three maps are ``map1`` (random, dense), ``map2`` (random,
    sparse) and ``map3`` (obstacles in the lower left, a trap for a policy that
    greedily reduces the distance); generated families are ``<family>@<seed>``,
    the draws meeting a paper map's criteria ``paper<N>@<k>``.

    Coordinates are (row, col) from the top-left cell, 0-based; "front" is up.

    ## Action Space
    ``Discrete(8)``, in the paper's order (a Python or numpy integer; floats,
    strings and bools are refused):

    - 0: front (up, row - 1)
    - 1: back (down, row + 1)
    - 2: left (col - 1)
    - 3: right (col + 1)
    - 4: left-front (up-left)
    - 5: left-back (down-left)
    - 6: right-front (up-right)
    - 7: right-back (down-right)

    A diagonal move checks only its destination cell (it may pass between two
    diagonally touching obstacles).

    ## Observation Space
    ``Box(-1, 1, (10,), float32)``:

    - 0: ``dx = (goal_col - col) / (width - 1)``
    - 1: ``dy = (goal_row - row) / (height - 1)``
    - 2..9: one bit per action, in action order: 1.0 if that neighbour is an
      obstacle or outside the grid, else 0.0.

    ## Rewards
    Per step (paper, eq. 3.2; values set by ``rewards``, defaults shown), in
    this order of precedence:

    - -200 (``stationary``): the move would leave the grid; the agent stays.
    - -500 (``obstacle``): the destination is an obstacle; the agent stays in
      its cell (``info["position"]`` is the cell it moved from) and the episode
      terminates.
    - +500 (``goal``): the destination is the goal; the episode terminates.
    - +100 (``closer``): the Euclidean distance to the goal strictly decreased.
    - -100 (``farther``): otherwise (the distance grew or stayed equal).

    ## Starting State
    The map's ``S`` cell. With ``random_start=True`` a cell drawn uniformly (with
    ``self.np_random``) from the free cells, the goal excluded, that can reach the
    goal. ``reset(options={"start": (row, col)})`` starts from a given cell.

    ## Episode End
    - Termination: reaching the goal (``info["success"]``) or touching an
      obstacle (``info["collision"]``).
    - Truncation: every registered id has ``max_episode_steps=100`` in its spec,
      so ``gymnasium.make`` wraps the env in ``TimeLimit``
      (``gymnasium.make(id, max_episode_steps=N)`` changes it). Like every
      ``TimeLimit``, it also sets ``truncated`` when the last allowed step
      terminates. Constructed directly, the env has no limit unless given
      ``max_episode_steps``, which truncates inside the env with the rule of
      :class:`MazeVectorEnv`: ``truncated = steps >= max_episode_steps and not
      terminated``.

    Stepping a finished episode (terminated or truncated) raises: call
    ``reset()``.

    ``info`` (reset and step): ``success`` bool, ``collision`` bool, ``position``
    int64 [2] (row, col) after the step, ``steps`` int (steps this episode).

    ## Arguments
    - ``map``: a paper map name (``"map1"``, ``"map2"``, ``"map3"``), a family
      member ``"<family>@<seed>"``, a path to a map file, or a :class:`MazeMap`.
    - ``max_episode_steps``: an in-env truncation limit in steps (default
      ``None``: none; the registered ids apply ``TimeLimit(100)`` instead).
    - ``rewards``: a :class:`Rewards` (default: the paper's values).
    - ``render_mode``: ``None``, ``"ansi"`` (text, agent ``A``) or
      ``"rgb_array"`` (uint8 [16 H, 16 W, 3]).
    - ``random_start``: draw the start cell each reset (generalisation tests).

    ## Version History
    - v0: initial version, the paper's dynamics as written in section 3.3.
    - v1 (``perdpp/Maze-Map{1,2,3}-v1``): the same dynamics on the paper maps
      chosen by the criteria C0-C6 (``envs/maps/README.md``); ``map1``..``map3``
      name them, ``map1-v0``..``map3-v0`` the first reconstruction.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(
        self,
        map: str | MazeMap = "map1",  # noqa: A002 - the issue's argument name
        max_episode_steps: int | None = None,
        rewards: Rewards = Rewards(),
        render_mode: str | None = None,
        random_start: bool = False,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
        self.maze: MazeMap = load_map(map)
        self.max_episode_steps = None if max_episode_steps is None else check_max_episode_steps(max_episode_steps)
        self._limit = _NO_LIMIT if self.max_episode_steps is None else self.max_episode_steps
        self.rewards = rewards
        self.render_mode = render_mode
        self.random_start = bool(random_start)
        self.observation_space = observation_space()
        self.action_space = spaces.Discrete(8)

        self._grid = np.ascontiguousarray(self.maze.grid)
        self._goal = np.array(self.maze.goal, dtype=np.int64)
        self._table = observation_table(self._grid, self.maze.goal)
        self._reward_table = rewards.as_array()
        self._starts = valid_starts(self.maze)
        # Batch-of-one buffers for the shared kernel (envs.dynamics).
        self._pos = np.array([self.maze.start], dtype=np.int64)
        self._steps = np.zeros(1, dtype=np.int64)
        self._action = np.zeros(1, dtype=np.int64)
        self._skip = np.zeros(1, dtype=bool)
        self._obs = np.zeros((1, OBS_SIZE), dtype=np.float32)
        self._reward = np.zeros(1, dtype=np.float64)
        self._flags = np.zeros((5, 1), dtype=bool)  # terminated, truncated, success, collision, ended
        self._needs_reset = True

    @property
    def position(self) -> tuple[int, int]:
        """The agent's cell (row, col)."""
        return int(self._pos[0, 0]), int(self._pos[0, 1])

    def _info(self) -> dict[str, Any]:
        return {
            "success": bool(self._flags[2, 0]),
            "collision": bool(self._flags[3, 0]),
            "position": self._pos[0].copy(),
            "steps": int(self._steps[0]),
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode. ``options={"start": (row, col)}`` overrides the start cell."""
        super().reset(seed=seed)
        if options and options.get("start") is not None:
            start = check_start(self.maze, options["start"])
        elif self.random_start:
            start = draw_start(self.np_random, self._starts)
        else:
            start = self.maze.start
        self._pos[0] = start
        self._steps[0] = 0
        self._flags[:] = False
        self._needs_reset = False
        self._obs[0] = self._table[start[0] * self.maze.width + start[1]]
        return self._obs[0].copy(), self._info()

    def step(self, action: int | np.integer) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Take one action (0..7); see the class docstring for the rule.

        Raises:
            ValueError: the action is not an int in 0..7.
            RuntimeError: no episode is running (before the first ``reset`` or
                after the episode terminated or truncated).
        """
        a = check_action(action)
        if self._needs_reset:
            raise RuntimeError("no episode is running (it ended, or reset() was never called): call reset() first")
        self._action[0] = a
        terminated, truncated, success, collision, ended = self._flags
        step_batch(
            self._grid,
            self._table,
            self._goal,
            self._reward_table,
            self._limit,
            self._action,
            self._skip,
            self._pos,
            self._steps,
            self._obs,
            self._reward,
            terminated,
            truncated,
            success,
            collision,
            ended,
        )
        self._needs_reset = bool(terminated[0] or truncated[0])
        return (
            self._obs[0].copy(),
            float(self._reward[0]),
            bool(terminated[0]),
            bool(truncated[0]),
            self._info(),
        )

    def render(self) -> str | np.ndarray | None:
        """A frame in ``render_mode``: str for ``"ansi"``, uint8 [H*16, W*16, 3] for ``"rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                f'Pass render_mode="ansi" or "rgb_array" when making {type(self).__name__}.'
            )
            return None
        if self.render_mode == "ansi":
            return render.render_ansi(self.maze, self.position)
        return render.render_rgb(self.maze, self.position)
