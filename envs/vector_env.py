"""N mazes stepped in one kernel call: the native Gymnasium vector env."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from perdpp.envs import render
from perdpp.envs.catalog import load_map
from perdpp.envs.dynamics import OBS_SIZE, Rewards, actions_valid, observation_table, observe, step_batch
from perdpp.envs.maze_env import MAX_EPISODE_STEPS, RENDER_MODES, check_max_episode_steps, observation_space
from perdpp.envs.maze_map import MazeMap
from perdpp.envs.starts import draw_start, valid_starts


class MazeVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`envs.MazeEnv` on one map, stepped together.

    Every transition is the single env's (both call :func:`envs.dynamics.step_batch`),
    and env ``i`` seeded with ``seed + i`` draws the same random starts as a
    ``MazeEnv`` reset with that seed, so the vector env equals N single envs
    under Gymnasium's :class:`~gymnasium.vector.SyncVectorEnv` semantics.

    Spaces: ``observation_space`` Box float32 [N, 10]; ``action_space``
    ``MultiDiscrete([8] * N)``; rewards float64 [N]; terminations and
    truncations bool [N].

    Autoreset (``autoreset_mode``), as in Gymnasium:

    - ``NEXT_STEP`` (default): the step after an episode ends resets that env;
      its action is ignored, reward 0, flags False, obs the new start's.
    - ``SAME_STEP``: an ending env is reset within the step; the returned obs is
      the new episode's first. ``info["final_obs"]`` is float32 [N, 10] (rows
      valid where ``info["_final_obs"]``; Gymnasium's SyncVectorEnv uses an
      object array, indexing ``info["final_obs"][i]`` works with both) and
      ``info["final_info"]`` holds the ending step's info arrays, masked by
      ``info["_final_info"]``. Read episode outcomes there:
      ``info["final_info"]["success"]`` (False where no episode ended).
    - ``DISABLED``: no autoreset; call ``reset(options={"reset_mask": mask})``.

    ``info``: plain arrays over all N envs, no per-env Python work:
    ``success`` bool [N], ``collision`` bool [N], ``position`` int64 [N, 2],
    ``steps`` int64 [N], each with a Gymnasium ``_key`` mask (all True after a
    step; the reset mask after a partial reset). For envs reset in this call
    (``SAME_STEP``, or ``NEXT_STEP`` on the autoreset step) they hold the reset
    values, as Gymnasium's vector envs do.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        map: str | MazeMap = "map1",  # noqa: A002 - the issue's argument name
        max_episode_steps: int = MAX_EPISODE_STEPS,
        rewards: Rewards = Rewards(),
        random_start: bool = False,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
    ) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
        self.num_envs = int(num_envs)
        self.maze: MazeMap = load_map(map)
        self.max_episode_steps = check_max_episode_steps(max_episode_steps)
        self.rewards = rewards
        self.random_start = bool(random_start)
        self.render_mode = render_mode
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}

        self.single_observation_space = observation_space()
        self.single_action_space = spaces.Discrete(8)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        n = self.num_envs
        self._grid = np.ascontiguousarray(self.maze.grid)
        self._goal = np.array(self.maze.goal, dtype=np.int64)
        self._table = observation_table(self._grid, self.maze.goal)
        self._width = self.maze.width
        self._reward_table = rewards.as_array()
        self._starts = valid_starts(self.maze)
        self._start = np.array(self.maze.start, dtype=np.int64)
        self._rngs: list[np.random.Generator] | None = None
        self._pos = np.tile(self._start, (n, 1))
        self._steps = np.zeros(n, dtype=np.int64)
        self._obs = np.zeros((n, OBS_SIZE), dtype=np.float32)
        self._autoreset = np.zeros(n, dtype=bool)  # NEXT_STEP: reset on the next step
        self._pending = 0  # how many of _autoreset are set
        self._ended = np.zeros(n, dtype=bool)  # SAME_STEP / DISABLED: ended this step
        self._shape = (n,)
        self._next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        self._same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        self._no_skip = np.zeros(n, dtype=bool)
        self._all = np.ones(n, dtype=bool)
        self._all.setflags(write=False)

    # -- helpers -------------------------------------------------------------

    def _seed(self, seed: int | Sequence[int | None] | None) -> None:
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seeds)}")
        if self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        else:
            for i, s in enumerate(seeds):
                if s is not None:  # like Env.reset(seed=None): keep the generator
                    self._rngs[i] = seeding.np_random(s)[0]

    def _restart(self, idx: np.ndarray) -> None:
        """Put the envs ``idx`` (int array) at a start cell with 0 steps."""
        if self.random_start:
            assert self._rngs is not None
            for i in idx.tolist():  # resets are rare; one draw per env, as MazeEnv does
                self._pos[i] = draw_start(self._rngs[i], self._starts)
        else:
            self._pos[idx] = self._start
        self._steps[idx] = 0

    def _reset_info(self, mask: np.ndarray) -> dict[str, Any]:
        zeros = np.zeros(self.num_envs, dtype=bool)
        return {
            "success": zeros,
            "_success": mask,
            "collision": zeros.copy(),
            "_collision": mask,
            "position": self._pos.copy(),
            "_position": mask,
            "steps": self._steps.copy(),
            "_steps": mask,
        }

    # -- VectorEnv API -------------------------------------------------------

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all envs, or those in ``options["reset_mask"]`` (bool [N]).

        ``seed``: an int (env i gets ``seed + i``), a list of N ints/None, or None.
        Returns obs float32 [N, 10] and the info arrays (masked by the reset mask).
        """
        if self._rngs is None or seed is not None:
            self._seed(seed)
        mask = self._all
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},)")
        idx = np.flatnonzero(mask)
        self._restart(idx)
        self._autoreset[idx] = False
        self._pending = int(self._autoreset.sum())
        self._obs[:] = observe(self._table, self._width, self._pos)
        return self._obs.copy(), self._reset_info(mask.copy() if mask is not self._all else mask)

    def step(
        self, actions: np.ndarray | Sequence[int]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every env with ``actions`` int [N] in 0..7 (autoreset per the mode)."""
        acts = np.asarray(actions)
        if acts.dtype != np.int64:
            if not np.issubdtype(acts.dtype, np.integer):
                raise ValueError(f"actions must be integers, got dtype {acts.dtype}")
            acts = acts.astype(np.int64)
        if acts.shape != self._shape:
            raise ValueError(f"actions must have shape ({self.num_envs},), got {acts.shape}")
        if self._rngs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if not actions_valid(acts):  # before any autoreset draws a start cell
            raise ValueError("actions must be in 0..7")

        n = self.num_envs
        if self._next_step:
            # The flags of the envs that ended last step are this step's skip
            # mask; the kernel rewrites them in place as this step's ended mask.
            skip = ended = self._autoreset
            if self._pending:
                self._restart(np.flatnonzero(skip))
        else:
            skip, ended = self._no_skip, self._ended
        reward = np.empty(n, dtype=np.float64)
        terminated = np.empty(n, dtype=bool)
        truncated = np.empty(n, dtype=bool)
        success = np.empty(n, dtype=bool)
        collision = np.empty(n, dtype=bool)
        n_ended = step_batch(
            self._grid,
            self._table,
            self._goal,
            self._reward_table,
            self.max_episode_steps,
            acts,
            skip,
            self._pos,
            self._steps,
            self._obs,
            reward,
            terminated,
            truncated,
            success,
            collision,
            ended,
        )
        assert n_ended >= 0  # actions were checked above
        self._pending = n_ended
        info: dict[str, Any] = {
            "success": success,
            "_success": self._all,
            "collision": collision,
            "_collision": self._all,
            "position": self._pos.copy(),
            "_position": self._all,
            "steps": self._steps.copy(),
            "_steps": self._all,
        }
        if self._same_step and n_ended:
            done = ended.copy()
            info["final_obs"] = self._obs.copy()
            info["_final_obs"] = done
            info["final_info"] = {
                "success": success.copy(),
                "_success": done,
                "collision": collision.copy(),
                "_collision": done,
                "position": info["position"],
                "_position": done,
                "steps": info["steps"],
                "_steps": done,
            }
            info["_final_info"] = done
            self._restart(np.flatnonzero(done))
            self._obs[:] = observe(self._table, self._width, self._pos)
            # Reset envs report their reset info at the top level, as SyncVectorEnv does.
            info["success"] = success & ~done
            info["collision"] = collision & ~done
            info["position"] = self._pos.copy()
            info["steps"] = self._steps.copy()
        return self._obs.copy(), reward, terminated, truncated, info

    def render(self) -> tuple[Any, ...] | None:
        """One frame per env (see :meth:`envs.MazeEnv.render`), or None without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("You are calling render method without specifying any render mode.")
            return None
        frames: list[Any] = []
        for r, c in self._pos.tolist():
            if self.render_mode == "ansi":
                frames.append(render.render_ansi(self.maze, (r, c)))
            else:
                frames.append(render.render_rgb(self.maze, (r, c)))
        return tuple(frames)
