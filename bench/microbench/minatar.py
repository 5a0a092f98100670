"""``perdpp microbench minatar``: training throughput on MinAtar Breakout against Stable-Baselines3's DQN.

Both sides train the MinAtar paper's DQN (its network: a 3x3 convolution to 16 channels,
dense 128, one output per action; centred RMSProp lr 2.5e-4, smoothing 0.95, eps 0.01;
Huber loss; batch 32; one update per frame; target copy every 1000 updates; gamma 0.99;
replay 100k) on ``MinAtar/Breakout-v0``, with learning from frame 500 so that almost every
measured frame updates. Ours: the whole ``agents.train`` of ``minatar-dqn``'s settings
(env, acting, boolean replay, updates, per-epoch greedy episode) at S seeds in lockstep;
SB3: ``DQN.learn`` with that network as a features extractor, one seed, one torch thread.
Throughput = env frames per wall second, aggregated over a lockstep group's seeds. Rows
are measured in one process, interleaved, repeated; the page reports medians and each
row's ratio to SB3's median. Needs the ``minatar`` extra, and stable-baselines3 for the
ratio.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import Any

import torch

from perdpp import agents
from perdpp.bench.executors.provenance import version_of
from perdpp.bench.microbench._page import medians, ratio_rows, when_and_where

PAGE = "microbench-minatar"
ENV_ID = "MinAtar/Breakout-v0"
#: The settings of both sides (the minatar-dqn preset's, learning from frame 500).
COMMON = {
    "env.kind": "gym",
    "env.map": ENV_ID,
    "agent.network": "minatar",
    "agent.hidden": "128",
    "agent.optimizer": "rmsprop",
    "agent.lr": 2.5e-4,
    "agent.rmsprop_alpha": 0.95,
    "agent.rmsprop_eps": 0.01,
    "agent.rmsprop_centered": True,
    "agent.loss": "huber",
    "agent.max_grad_norm": 0.0,
    "agent.gamma": 0.99,
    "agent.batch_size": 32,
    "sampler.capacity": 100000,
    "agent.learning_starts": 500,
    "agent.train_freq": 1,
    "agent.target_period": 1000,
    "agent.eps_start": 1.0,
    "agent.eps_end": 0.1,
    "agent.eps_decay_steps": 100000,
    "agent.reward_scale": 1.0,
    "train.epoch_steps": 1000,
}
ROWS = (("sb3 dqn", 0), ("dqn S=1", 1), ("dqn S=10", 10))
#: Throughput target as a multiple of SB3 DQN's frames per second.
TARGETS = {"dqn S=10": 5.0}


def _ours(seeds: int, steps: int) -> dict[str, Any]:
    cfg = agents.build("dqn", "uniform", {**COMMON, "train.epochs": max(1, steps // 1000)})
    t0 = time.perf_counter()
    results = agents.train(cfg, list(range(seeds)), threads=1)
    wall = time.perf_counter() - t0
    return {"steps_per_s": sum(r.env_steps for r in results) / wall, "wall_s": wall, "timing": results[0].timing}


def _sb3(steps: int) -> dict[str, Any] | None:
    try:
        import gymnasium as gym
        from stable_baselines3 import DQN
        from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
    except ImportError:
        return None
    from perdpp.envs.gym_spec import load_gym_task, make_env

    class MinAtarNet(BaseFeaturesExtractor):  # the paper's network up to its last hidden layer
        def __init__(self, observation_space: gym.spaces.Box) -> None:
            super().__init__(observation_space, features_dim=128)
            h, w, c = observation_space.shape
            self.conv = torch.nn.Conv2d(c, 16, kernel_size=3, stride=1)
            self.fc = torch.nn.Linear(16 * (h - 2) * (w - 2), 128)

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            x = torch.relu(self.conv(obs.float().permute(0, 3, 1, 2)))
            return torch.relu(self.fc(x.flatten(1)))

    torch.set_num_threads(1)
    model = DQN(
        "MlpPolicy",
        make_env(load_gym_task(ENV_ID)),
        learning_rate=2.5e-4,
        buffer_size=100000,
        learning_starts=500,
        batch_size=32,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=1000,
        exploration_fraction=100000 / steps,
        exploration_final_eps=0.1,
        max_grad_norm=1e10,  # the paper's DQN clips nothing
        policy_kwargs={
            "features_extractor_class": MinAtarNet,
            "net_arch": [],
            "optimizer_class": torch.optim.RMSprop,
            "optimizer_kwargs": {"alpha": 0.95, "eps": 0.01, "centered": True},
        },
        device="cpu",
        verbose=0,
        seed=0,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    return {"steps_per_s": steps / wall, "wall_s": wall}


def measure(quick: bool = False, repeats: int | None = None) -> dict[str, list[dict[str, Any]]]:
    """Interleaved repeats of every row; ``{row: [measurement, ...]}`` (SB3 absent -> no sb3 row)."""
    steps = 1000 if quick else 3000
    repeats = repeats if repeats is not None else (1 if quick else 3)
    t0 = time.perf_counter()
    _ours(2, 1000)  # warm-up: numba kernels compiled or loaded from their cache, torch's first calls
    warm = time.perf_counter() - t0
    out: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in ROWS}
    out["warm-up"] = [{"wall_s": warm}]
    for _ in range(repeats):
        for name, seeds in ROWS:
            m = _sb3(steps) if seeds == 0 else _ours(seeds, steps)
            if m is not None:
                out[name].append(m)
    return {k: v for k, v in out.items() if v}


def page(data: dict[str, list[dict[str, Any]]], quick: bool) -> str:
    sb3 = medians(data).get("sb3 dqn")
    lines = [
        "# Training throughput on MinAtar Breakout: our DQN against Stable-Baselines3 DQN",
        "",
        *when_and_where(),
        f"- versions: python {platform.python_version()}, torch {torch.__version__}, numba {version_of('numba')}, "
        f"minatar {version_of('minatar')}, stable-baselines3 {version_of('stable-baselines3')}",
        "- settings: the MinAtar paper's DQN on MinAtar/Breakout-v0 (network 3x3 conv 16 - dense 128; centred "
        "RMSProp lr 2.5e-4, alpha 0.95, eps 0.01; Huber; batch 32; one update per frame; target every 1000 "
        "updates; replay 100k), learning from frame 500, one torch thread.",
        f"- {'QUICK run (smoke test, not for reporting)' if quick else 'full run'}: "
        f"{len(data.get('dqn S=1', []))} interleaved repeat(s) per row; medians. Warm-up (compile or cache load, "
        f"in no row): {data.get('warm-up', [{'wall_s': float('nan')}])[0]['wall_s']:.1f} s.",
        "- command: `perdpp microbench minatar --out leaderboards/`",
        "",
        "`x sb3 dqn` is the median row over the median SB3 run; `per repeat` the range of row / SB3 within each "
        "interleaved repeat.",
        "",
        *ratio_rows(data, (name for name, _ in ROWS), "sb3 dqn", TARGETS, "frames/s"),
    ]
    if sb3 is None:
        lines += ["", "stable-baselines3 is not installed (`pip install stable-baselines3`): no ratios."]
    return "\n".join(lines) + "\n"


def run(out: Path, quick: bool = False) -> str:
    """Measure, write the markdown page to ``out`` and return it."""
    text = page(measure(quick), quick)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(text)
    return text
