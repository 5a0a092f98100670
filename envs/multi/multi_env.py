"""The paper's grid maze with k agents moving at once, as a PettingZoo ``ParallelEnv``."""

from __future__ import annotations

import os
import sys
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from perdpp.envs.dynamics import OBS_SIZE, Rewards, observation_table, step_batch
from perdpp.envs.maze_env import check_max_episode_steps
from perdpp.envs.maze_map import MazeMap
from perdpp.envs.multi import render
from perdpp.envs.multi.catalog import load_multi_map
from perdpp.envs.multi.moves import LEAVE, MOVE, STAY, resolve
from perdpp.envs.multi.multi_map import MultiMap
from perdpp.envs.multi.observation import obs_size, observe_agents
from perdpp.envs.multi.placement import place_agents

RENDER_MODES = ("human", "ansi", "rgb_array")
_NO_LIMIT = np.iinfo(np.int64).max  # the probe never truncates: the episode limit is the env's


def agent_name(i: int) -> str:
    """The PettingZoo id of agent ``i``: ``"agent_<i>"``."""
    return f"agent_{i}"


class MultiMazeEnv(ParallelEnv[str, np.ndarray, np.int64]):
    """k agents in the grid maze of PER-DPP-Elastic DQN (Ma et al., arXiv 2503.07411, 3.3), moving at once.

    ## Description
    Each agent walks from its own start to its own goal on one shared grid, one
    cell per step in one of 8 directions, all agents at the same time. Alone on
    the map, an agent's transitions and rewards are exactly :class:`envs.MazeEnv`'s
    (the single-agent kernel :func:`envs.dynamics.step_batch` computes them);
    the other agents add one rule: a move that another agent stops keeps the
    agent in its cell with the stationary penalty. Maps are letters maps (``A``
    walks to ``a``, :mod:`envs.multi.multi_map`) or single-agent maps on which k
    starts and goals are drawn (:mod:`envs.multi.placement`).

    Agents are ``"agent_0"`` .. ``"agent_<k-1>"``; ``agent_i`` carries the
    i-th letter of the map (``self.maze.labels[i]``). Coordinates are (row, col)
    from the top-left, 0-based; "front" is up.

    ## Action Space
    ``Discrete(8)`` per agent, in the paper's order: 0 front (up), 1 back (down),
    2 left, 3 right, 4 left-front, 5 left-back, 6 right-front, 7 right-back.
    ``step`` needs an action for every agent in ``self.agents`` (and only those).

    ## Observation Space
    ``Box(-1, 1, (18 + k,), float32)`` per agent (21 for the default k = 3):

    - 0, 1: ``dx, dy`` to the agent's own goal, divided by ``width - 1`` and ``height - 1``;
    - 2..9: the paper's 8 neighbour bits in action order, where another agent on
      the grid counts as blocked (obstacle, outside the grid, or an agent);
    - 10..17: agent bits in action order (1 where that neighbour holds another agent);
    - 18..18+k-1: one-hot identity of the agent, for parameter sharing.

    (See :mod:`envs.multi.observation`.)

    ## Rewards
    Per agent and step, the paper's eq. 3.2 (values from ``rewards``, the
    defaults of :class:`envs.Rewards` shown):

    - -500 (``obstacle``): the destination is an obstacle; the agent is done and
      leaves the grid (failure).
    - +500 (``goal``): the agent reaches its goal; it is done and leaves the grid.
    - -200 (``stationary``): the move would leave the grid, or another agent
      stops it: two or more agents head for one cell (all of them stay), two
      agents head for each other's cells (a swap: both stay), or the destination
      holds an agent that keeps its cell this step. A chain of moves into cells
      being vacated goes through, as does a rotation of three or more agents;
      an agent that leaves the grid this step frees its cell at once. Only
      destination cells are checked, so diagonal moves may cross
      (:mod:`envs.multi.moves` has the exact rule).
    - +100 (``closer``) / -100 (``farther``): otherwise, whether the Euclidean
      distance to the agent's goal strictly decreased.

    ## Starting State
    The map's starts. On a single-agent map the starts and goals are drawn once,
    from ``placement_seed``, so every episode is the same task; with
    ``placement_seed=None`` they are redrawn at every reset with the env's own
    generator (``self.np_random``, seeded by ``reset(seed=...)``).

    ## Episode End
    An agent's episode ends when it reaches its goal (``info["success"]``) or
    hits an obstacle (``info["collision"]``): it is dropped from ``self.agents``
    and no longer blocks anyone. Truncation: ``max_episode_steps`` env steps
    (default 100) end every agent still on the grid. The episode ends when
    ``self.agents`` is empty.

    ``info`` per agent (reset and step): ``success``, ``collision`` (obstacle),
    ``blocked`` (this step's move was stopped by another agent), ``position``
    int64 [2] (row, col; the cell an agent left the grid from, for a collision),
    ``steps`` (env steps this episode), ``conflicts`` (blocked moves this episode).

    ## Arguments
    - ``map``: a multi-agent map name (``"multi_cross"``, ``"multi_pair"``), a
      letters map file, a single-agent map name or file (``"map1"``,
      ``"sparse16@3"``), a :class:`MultiMap` or a :class:`envs.MazeMap`.
    - ``k``: number of agents (default: all of a letters map's agents, 3 on a
      single-agent map). A letters map uses its first k letters.
    - ``placement_seed``: seed of the starts and goals on a single-agent map
      (default 0); None draws them anew each reset.
    - ``max_episode_steps``: truncation limit in env steps (default 100).
    - ``rewards``: a :class:`envs.Rewards` (default: the paper's values).
    - ``render_mode``: None, ``"ansi"`` (text: agents as capitals, goals as small
      letters), ``"rgb_array"`` (uint8 [16 H, 16 W, 3], one colour per agent) or
      ``"human"`` (the text frame printed to stdout).

    ## Version History
    - v0: initial version.
    """

    metadata = {
        "render_modes": list(RENDER_MODES),
        "name": "perdpp_multimaze_v0",
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        map: str | os.PathLike[str] | MultiMap | MazeMap = "multi_cross",  # noqa: A002 - the single env's name
        k: int | None = None,
        placement_seed: int | None = 0,
        max_episode_steps: int = 100,
        rewards: Rewards = Rewards(),
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
        self.redraw = placement_seed is None
        self.maze: MultiMap = load_multi_map(map, k, 0 if placement_seed is None else placement_seed)
        # Redraws place agents on the grid alone; the task name says they change each reset.
        stem = (
            self.maze.name.rsplit("@", 1)[0] if "@" in self.maze.name else f"{self.maze.name}+k{self.maze.num_agents}"
        )
        self._redraw_name = f"{stem}@reset"
        self._grid_maze = self.maze.agent_maze(0)  # the grid as a single-agent map (placement caches by it)
        self.max_episode_steps = check_max_episode_steps(max_episode_steps)
        self.rewards = rewards
        self.render_mode = render_mode
        n = self.maze.num_agents
        self.possible_agents: list[str] = [agent_name(i) for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        size = obs_size(n)
        self._obs_spaces = {a: spaces.Box(-1.0, 1.0, (size,), np.float32) for a in self.possible_agents}
        self._act_spaces = {a: spaces.Discrete(8) for a in self.possible_agents}
        self.np_random, _ = seeding.np_random(None)

        self._grid = np.ascontiguousarray(self.maze.grid)
        self._reward_table = rewards.as_array()
        self._set_task(self.maze)
        self._pos = np.zeros((n, 2), dtype=np.int64)
        self._on_grid = np.zeros(n, dtype=bool)
        self._steps = 0
        self._obs = np.zeros((n, size), dtype=np.float32)
        self._flags = np.zeros((3, n), dtype=bool)  # success, collision, blocked (this step)
        self._conflicts = np.zeros(n, dtype=np.int64)
        # Batch-of-one buffers for the single-agent kernel (one call per agent).
        self._p1 = np.zeros((1, 2), dtype=np.int64)
        self._s1 = np.zeros(1, dtype=np.int64)
        self._a1 = np.zeros(1, dtype=np.int64)
        self._skip1 = np.zeros(1, dtype=bool)
        self._o1 = np.zeros((1, OBS_SIZE), dtype=np.float32)
        self._r1 = np.zeros(1, dtype=np.float64)
        self._f1 = np.zeros((5, 1), dtype=bool)  # terminated, truncated, success, collision, ended

    # -- spaces -----------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the same object on every call)."""
        return self._obs_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Discrete:
        """``Discrete(8)`` (the same object on every call)."""
        return self._act_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r} (agents: {', '.join(self.possible_agents)})")
        return agent

    # -- state ------------------------------------------------------------------
    def _set_task(self, maze: MultiMap) -> None:
        self.maze = maze
        self._goal_rows = [np.ascontiguousarray(maze.goals[i]) for i in range(maze.num_agents)]
        self._tables = [observation_table(self._grid, (int(g[0]), int(g[1]))) for g in maze.goals]

    @property
    def positions(self) -> np.ndarray:
        """int64 [k, 2] (row, col) of every agent (the last cell of an agent that is done); a copy."""
        return self._pos.copy()

    def _info(self, i: int) -> dict[str, Any]:
        return {
            "success": bool(self._flags[0, i]),
            "collision": bool(self._flags[1, i]),
            "blocked": bool(self._flags[2, i]),
            "position": self._pos[i].copy(),
            "steps": self._steps,
            "conflicts": int(self._conflicts[i]),
        }

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode: every agent at its start; ``seed`` reseeds ``self.np_random``."""
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        if self.redraw:
            placed = place_agents(self._grid_maze, self.maze.num_agents, self.np_random)
            self._set_task(
                MultiMap(
                    name=self._redraw_name,
                    grid=placed.grid,
                    starts=placed.starts,
                    goals=placed.goals,
                    labels=placed.labels,
                    source=placed.source,
                )
            )
        self._pos[:] = self.maze.starts
        self._on_grid[:] = True
        self._steps = 0
        self._flags[:] = False
        self._conflicts[:] = 0
        self.agents = list(self.possible_agents)
        every = list(range(self.maze.num_agents))
        observe_agents(self._tables, self.maze.width, self._pos, self._on_grid, every, self._obs)
        obs = {a: self._obs[i].copy() for i, a in enumerate(self.possible_agents)}
        return obs, {a: self._info(i) for i, a in enumerate(self.possible_agents)}

    def _probe(self, i: int, action: int) -> tuple[int, np.ndarray, float, bool]:
        """Agent i's single-agent outcome (kind, destination, reward, goal reached) from the shared kernel."""
        self._p1[0] = self._pos[i]
        self._s1[0] = 0
        self._a1[0] = action
        terminated, truncated, success, collision, ended = self._f1
        step_batch(
            self._grid,
            self._tables[i],
            self._goal_rows[i],
            self._reward_table,
            _NO_LIMIT,
            self._a1,
            self._skip1,
            self._p1,
            self._s1,
            self._o1,
            self._r1,
            terminated,
            truncated,
            success,
            collision,
            ended,
        )
        dest, reward = self._p1[0].copy(), float(self._r1[0])
        if collision[0]:
            return LEAVE, dest, reward, False
        if dest[0] == self._pos[i, 0] and dest[1] == self._pos[i, 1]:
            return STAY, dest, reward, False
        return MOVE, dest, reward, bool(success[0])

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        """Move every agent in ``self.agents`` at once; see the class docstring for the rule.

        Returns observations, rewards, terminations, truncations and infos for the
        agents that were on the grid before the step (agents that end now included).
        """
        live = list(self.agents)
        if set(actions) != set(live):
            missing = sorted(set(live) - set(actions))
            extra = sorted(set(actions) - set(live))
            raise ValueError(
                f"step needs one action for each agent in self.agents; missing {missing}, not on the grid {extra}"
            )
        idx = [self._index[a] for a in live]
        n = len(idx)
        kinds = np.empty(n, dtype=np.int64)
        dests = np.empty((n, 2), dtype=np.int64)
        base_reward = np.empty(n, dtype=np.float64)
        reaches = np.zeros(n, dtype=bool)
        for j, (agent, i) in enumerate(zip(live, idx)):
            a = actions[agent]
            if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)) or not 0 <= int(a) < 8:
                raise ValueError(f"action of {agent} must be an int in 0..7, got {a!r}")
            kinds[j], dests[j], base_reward[j], reaches[j] = self._probe(i, int(a))
        blocked = resolve(self._pos[idx], kinds, dests)

        self._steps += 1
        self._flags[:] = False
        rewards: dict[str, float] = {}
        terminations: dict[str, bool] = {}
        for j, (agent, i) in enumerate(zip(live, idx)):
            done = False
            if blocked[j]:
                rewards[agent] = float(self.rewards.stationary)
                self._flags[2, i] = True
                self._conflicts[i] += 1
            else:
                rewards[agent] = float(base_reward[j])
                if kinds[j] == LEAVE:
                    self._flags[1, i] = done = True
                elif kinds[j] == MOVE:
                    self._pos[i] = dests[j]
                    if reaches[j]:
                        self._flags[0, i] = done = True
            terminations[agent] = done
            if done:
                self._on_grid[i] = False
        out_of_time = self._steps >= self.max_episode_steps
        truncations = {agent: out_of_time and not terminations[agent] for agent in live}
        observe_agents(self._tables, self.maze.width, self._pos, self._on_grid, idx, self._obs)
        if out_of_time:
            self._on_grid[:] = False
        obs = {agent: self._obs[i].copy() for agent, i in zip(live, idx)}
        infos = {agent: self._info(i) for agent, i in zip(live, idx)}
        self.agents = [agent for agent, i in zip(live, idx) if self._on_grid[i]]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    # -- drawing ----------------------------------------------------------------
    def render(self) -> str | np.ndarray | None:
        """A frame: str for ``"ansi"``, uint8 [16 H, 16 W, 3] for ``"rgb_array"``, printed text for ``"human"``."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "You are calling render method without specifying any render mode. "
                f'Pass render_mode="ansi", "rgb_array" or "human" when making {type(self).__name__}.'
            )
            return None
        if self.render_mode == "rgb_array":
            return render.render_rgb(self.maze, self._pos, self._on_grid)
        text = render.render_text(self.maze, self._pos, self._on_grid)
        if self.render_mode == "ansi":
            return text
        sys.stdout.write(text + "\n")
        return None

    def close(self) -> None:
        """Nothing to release (no window, no files)."""
