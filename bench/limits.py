"""Size and value bounds of a run, checked when it is planned: before a store is touched or a
step is trained, so a value no machine can hold is one line (exit 2) instead of a MemoryError
after the cell is recorded, the OOM killer after minutes, or a run that never ends.

The limits and why:

- ``MAX_SEED`` = 2**31 - 1: seeds become numpy and torch seeds and SQLite integers, and the
  environment's reset seeds are taken modulo 2**31.
- ``MAX_SEEDS`` = 100000 seeds in one command: each seed is a stored cell (the paper uses
  5 to 10); the list is counted before it is built, so ``0-1000000000`` costs nothing.
- ``MAX_ENV_STEPS`` = 10**10 env steps per seed (``train.epochs * train.epoch_steps``): about
  ten days at 10**4 steps per second; the paper's budget is 5 * 10**4.
- ``MAX_MAPS`` = 10000 maps in one grid (ranges ``family@a-b`` counted before they are
  expanded): every map is read and digested when the grid is planned; the largest shipped
  grid has 60.
- ``MAX_VARIANTS`` = 10000 sweep variants (the product of the value lists, counted first).
- ``MAX_CELLS`` = 10**6 cells (agent-sampler pairs x maps x variants x seeds): each is a
  row of the store and a line of ``--dry-run``.
- integer configuration values fit SQLite's and numpy's int64; float values are finite.
- memory: a lockstep group's replay storage (``samplers.storage.storage_bytes`` plus the
  priority trees) and networks (online, target, gradient and Adam's two moments) must fit
  the machine's memory (``samplers._aligned.memory_limit``). It is a lower bound of what
  training allocates, so a refused value could never have run.
"""

from __future__ import annotations

import math
import re
from typing import Any

from perdpp.samplers._aligned import format_bytes, memory_limit

MAX_SEED = 2**31 - 1
MAX_SEEDS = 100_000
MAX_ENV_STEPS = 10**10
MAX_MAPS = 10_000
MAX_VARIANTS = 10_000
MAX_CELLS = 10**6
INT64_MAX = 2**63 - 1
NET_COPIES = 5  # online, target, gradient, Adam m, Adam v

_PART = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")


def parse_seeds(text: str) -> list[int]:
    """``agents.parse_seeds`` after checking the count and the values without building the list."""
    from perdpp.agents.seeds import parse_seeds as parse

    count, top = 0, 0
    for part in str(text).split(","):
        m = _PART.match(part)
        if m is None:
            continue  # not a plain number or range: parse() names what is wrong
        lo = int(m[1])
        hi = int(m[2]) if m[2] is not None else lo
        top = max(top, lo, hi)
        count += max(0, hi - lo + 1)
    if top > MAX_SEED:
        raise ValueError(f"seeds: {top} is too large (seeds are at most {MAX_SEED})")
    if count > MAX_SEEDS:
        raise ValueError(f"seeds: {count} seeds given, at most {MAX_SEEDS} seeds per command")
    return parse(text)


def check_config(cfg: Any, group: int = 1) -> None:
    """``ValueError`` (one line naming the key) if ``cfg`` is past a limit for a lockstep group of ``group`` seeds."""
    for key, value in cfg.flat().items():
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if isinstance(v, bool):
                continue
            if isinstance(v, int) and abs(v) > INT64_MAX:
                raise ValueError(f"config key {key}: {v} is too large (integers are at most {INT64_MAX})")
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"config key {key}: must be finite, got {v}")
    steps = cfg.train.epochs * cfg.train.epoch_steps
    if steps > MAX_ENV_STEPS:
        raise ValueError(
            f"config key train.epochs: {cfg.train.epochs} epochs x {cfg.train.epoch_steps} steps is "
            f"{steps:.3g} env steps per seed, at most {MAX_ENV_STEPS:.0e}"
        )
    replay, nets = group_bytes(cfg, group)
    limit = memory_limit()
    if replay + nets > limit:
        key = "sampler.capacity" if replay >= nets else "agent.hidden"
        hint = "; use fewer seeds per group (--group-size)" if group > 1 else ""
        raise ValueError(
            f"config key {key}: a lockstep group of {group} seed(s) needs at least "
            f"{format_bytes(replay + nets)} (replay {format_bytes(replay)}, networks "
            f"{format_bytes(nets)}), more than the {format_bytes(limit)} of memory here{hint}"
        )


def group_bytes(cfg: Any, group: int) -> tuple[int, int]:
    """``(replay, networks)``: bytes a lockstep group of ``group`` seeds allocates at least."""
    import numpy as np

    from perdpp.agents import qnet
    from perdpp.envs.dynamics import ACTIONS, OBS_SIZE
    from perdpp.samplers.storage import storage_bytes
    from perdpp.samplers.sum_tree import tree_layout

    obs_dim, n_actions, obs_dtype = OBS_SIZE, len(ACTIONS), np.float32
    obs_shape: tuple[int, ...] = (OBS_SIZE,)
    if cfg.env.kind == "gym":
        from perdpp.envs.gym_spec import load_gym_task

        task = load_gym_task(cfg.env.map)
        obs_dim, n_actions, obs_shape = task.obs_dim, task.n_actions, task.obs_shape
        obs_dtype = np.bool_ if task.obs_bool else np.float32
    capacity = int(cfg.sampler.capacity)
    replay = storage_bytes(group, capacity, obs_dim, obs_dtype)
    if cfg.sampler.name in ("per", "per_dpp", "per_laber"):
        replay += group * 2 * 8 * int(tree_layout(capacity)[1][-1])  # sum and min trees, float64
    if cfg.agent.network == "minatar":
        from perdpp.agents import convnet

        shapes = convnet.param_shapes(convnet.image_shape(obs_shape), n_actions, hidden=cfg.agent.hidden[0])
    else:
        shapes = qnet.param_shapes(obs_dim, list(cfg.agent.hidden), n_actions)
    params = sum(r * c for r, c in shapes)
    return replay, group * NET_COPIES * 4 * params
