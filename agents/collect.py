"""Step mechanisms: turning env steps into stored transitions (one step, fixed n steps, elastic segments).

A collector serves M = S * k agent streams of a lockstep group (stream ``s * k + i`` is
agent i of seed slot s; single-agent training is k = 1). Each env step it takes the
streams' arrays ``[M, ...]`` and an ``active [M]`` mask (an agent that is done sits out
the rest of a joint episode: it adds nothing, and any state kept for it is cleared), and
returns the rows to add to the grouped sampler as ``agents.elastic.Segments`` with
``groups`` = stream ids (:func:`seed_slots` maps them to the seeds' buffers) and
``steps`` = the number of rewards folded into ``rewards``. Episode ends flush:
terminated -> no bootstrap, truncated -> bootstrapped from the true final observation.

:data:`STEP_MECHANISMS` maps each learner (``agent.name``) to its collector and the most
env steps one stored transition can span; a new step mechanism is one entry there.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from perdpp.agents.discount import gamma_powers
from perdpp.agents.elastic import ClusterBank, Segmenter, Segments, same_cluster
from perdpp.agents.mechanisms import LEARNERS

if TYPE_CHECKING:
    from perdpp.agents.config import ExperimentConfig

N_ACTIONS = 8  # the maze's action count (envs.maze.ACTIONS): front, back, left, right and the four diagonals


def seed_slots(streams: np.ndarray, k: int) -> np.ndarray:
    """Buffer group (seed slot) of each stream id."""
    return streams // k


def _keep(rows: Segments | None, active: np.ndarray) -> Segments | None:
    """The rows of active streams only."""
    if rows is None:
        return None
    keep = active[rows.groups]
    if keep.all():
        return rows
    if not keep.any():
        return None
    return Segments(
        *(getattr(rows, f)[keep] for f in ("groups", "obs", "actions", "rewards", "next_obs", "terminated", "steps"))
    )


class Collector(Protocol):
    """What the training loop needs of a step mechanism."""

    clustering_s: float

    @property
    def noise_share(self) -> np.ndarray | None:
        """Elastic: per seed, the share of HDBSCAN noise labels in the last fit; None otherwise."""
        ...

    @property
    def clusters(self) -> np.ndarray | None:
        """Elastic: per seed, the number of HDBSCAN clusters in the last fit; None otherwise."""
        ...

    def step(
        self,
        active: np.ndarray,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        feat: torch.Tensor,
        next_feat: torch.Tensor,
    ) -> Segments | None:
        """The rows this env step stores (None: nothing)."""
        ...


class OneStep:
    """Plain DQN: every active agent's env step is one transition with ``steps = 1``."""

    def __init__(self, streams: int) -> None:
        self.ids = np.arange(streams, dtype=np.int64)
        self.ones = np.ones(streams, np.int32)
        self.clustering_s = 0.0
        self.noise_share: np.ndarray | None = None
        self.clusters: np.ndarray | None = None

    def step(
        self,
        active: np.ndarray,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        feat: torch.Tensor,
        next_feat: torch.Tensor,
    ) -> Segments | None:
        rows = Segments(self.ids, obs, actions, rewards.astype(np.float32), next_obs, terminated, self.ones)
        return rows if active.all() else _keep(rows, active)


class NStep:
    """Fixed n-step returns over a sliding window per stream (one transition per env step, Eq. 3.1).

    A transition is emitted once n rewards follow its state; at an episode end every
    pending state is emitted with the rewards it has (fewer than n).
    """

    def __init__(self, streams: int, n: int, gamma: float) -> None:
        self.n, self.gamma = int(n), float(gamma)
        self._gamma_pow = gamma_powers(self.gamma, self.n)
        self.windows: list[deque[tuple[np.ndarray, int, float]]] = [deque() for _ in range(streams)]
        self.clustering_s = 0.0
        self.noise_share: np.ndarray | None = None
        self.clusters: np.ndarray | None = None

    def step(
        self,
        active: np.ndarray,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        feat: torch.Tensor,
        next_feat: torch.Tensor,
    ) -> Segments | None:
        rows = self._windows(obs, actions, rewards, next_obs, terminated & active, truncated & active)
        for i in np.flatnonzero(~active):
            self.windows[i].clear()
        return _keep(rows, active)

    def _windows(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> Segments | None:
        rows: list[tuple[int, np.ndarray, int, float, np.ndarray, bool, int]] = []
        for s, win in enumerate(self.windows):
            win.append((obs[s].copy(), int(actions[s]), float(rewards[s])))
            ended = bool(terminated[s] or truncated[s])
            if not ended and len(win) < self.n:
                continue
            # Emit the oldest (full window), or every pending start at an episode end.
            while win and (ended or len(win) == self.n):
                ret = sum(self._gamma_pow[i] * r for i, (_, _, r) in enumerate(win))
                o, a, _ = win[0]
                rows.append((s, o, a, ret, next_obs[s], bool(terminated[s]), len(win)))
                win.popleft()
                if not ended:
                    break
        if not rows:
            return None
        return Segments(
            groups=np.array([r[0] for r in rows], np.int64),
            obs=np.stack([r[1] for r in rows]).astype(np.float32),
            actions=np.array([r[2] for r in rows], np.int64),
            rewards=np.array([r[3] for r in rows], np.float32),
            next_obs=np.stack([r[4] for r in rows]).astype(np.float32),
            terminated=np.array([r[5] for r in rows], bool),
            steps=np.array([r[6] for r in rows], np.int32),
        )


class Elastic:
    """Elastic segments per agent stream; a memory bank + HDBSCAN labels decide where a segment closes.

    The bank is per seed and shared by its k agents, as they share the Q-network whose
    vectors it clusters: every active agent's vector is pushed, ``bank_size`` points
    are clustered, and the bank refits every ``refit_every * k`` pushes (every
    ``refit_every`` env steps with all agents on the grid). With k = 1 the S banks are
    one batched :class:`agents.elastic.ClusterBank`.
    """

    def __init__(self, num_seeds: int, k: int, obs_dim: int, feat_dim: int, gamma: float, cfg: ElasticSettings) -> None:
        self.k, self.cfg = int(k), cfg
        self.segmenter = Segmenter(num_seeds * self.k, obs_dim, feat_dim, gamma, cfg.rule, cfg.max_d)
        self.clustering_s = 0.0
        if self.k == 1:
            self.bank = ClusterBank(
                num_seeds, feat_dim, cfg.bank_size, cfg.min_cluster_size, cfg.min_samples, cfg.refit_every
            )
            self.banks: list[ClusterBank] = []
        else:
            shared = replace(cfg, refit_every=cfg.refit_every * self.k)
            self.banks = [
                ClusterBank(
                    1, feat_dim, shared.bank_size, shared.min_cluster_size, shared.min_samples, shared.refit_every
                )
                for _ in range(num_seeds)
            ]

    @property
    def noise_share(self) -> np.ndarray:
        """Per seed: share of HDBSCAN noise labels in the last fit (1.0 before any fit)."""
        if self.k == 1:
            return self.bank.noise_share
        return np.array([b.noise_share[0] for b in self.banks])

    @property
    def clusters(self) -> np.ndarray:
        """Per seed: number of HDBSCAN clusters in the last fit (0 before any fit)."""
        if self.k == 1:
            return self.bank.clusters
        return np.array([b.clusters[0] for b in self.banks])

    @property
    def fits(self) -> int:
        """HDBSCAN fits so far, over all seeds."""
        return self.bank.fits if self.k == 1 else sum(b.fits for b in self.banks)

    def step(
        self,
        active: np.ndarray,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        feat: torch.Tensor,
        next_feat: torch.Tensor,
    ) -> Segments | None:
        """``feat``/``next_feat`` ``[M, D]``: features of ``obs`` (visited now) and of the state reached."""
        seg = self.segmenter
        seg.open(obs, actions, feat.numpy())
        t0 = time.perf_counter()
        if self.k == 1:
            same = self._same_batched(feat, next_feat)
        else:
            same = self._same_shared(active, feat, next_feat)
        self.clustering_s += time.perf_counter() - t0
        if active.all():  # single-agent tasks: every stream acts at every step
            return seg.advance(rewards, next_obs, terminated, truncated, same)
        rows = seg.advance(
            np.where(active, rewards, 0.0), next_obs, terminated & active, truncated & active, same & active
        )
        idle = ~active
        seg.k[idle] = 0
        seg.ret[idle] = 0.0
        return _keep(rows, active)

    def _same_batched(self, feat: torch.Tensor, next_feat: torch.Tensor) -> np.ndarray:
        """One agent per seed (always active): one batched push and label query over the S banks."""
        self.bank.push(feat)  # Table 3.1 step 3: the visited state's vector, as computed now
        pair = torch.stack([torch.from_numpy(self.segmenter.start_feat), next_feat], dim=1)  # [S, 2, D]
        labels, nearest = self.bank.labels(pair)
        return same_cluster(labels[:, 0], labels[:, 1], self.cfg.noise, nearest[:, 0], nearest[:, 1])

    def _same_shared(self, active: np.ndarray, feat: torch.Tensor, next_feat: torch.Tensor) -> np.ndarray:
        """k agents per seed: each seed's bank takes its active agents' vectors one by one."""
        k = self.k
        start = torch.from_numpy(self.segmenter.start_feat)
        la = np.full(len(active), -1, np.int64)
        lb = np.full(len(active), -1, np.int64)
        na = np.full(len(active), -1, np.int64)
        nb = np.full(len(active), -1, np.int64)
        for s, bank in enumerate(self.banks):
            mine = slice(s * k, (s + 1) * k)
            for i in np.flatnonzero(active[mine]):
                bank.push(feat[s * k + i].unsqueeze(0))  # Table 3.1 step 3, for every agent on the grid
            pair = torch.cat([start[mine], next_feat[mine]]).unsqueeze(0)  # [1, 2k, D]
            labels, nearest = bank.labels(pair)
            la[mine], lb[mine] = labels[0, :k], labels[0, k:]
            na[mine], nb[mine] = nearest[0, :k], nearest[0, k:]
        return same_cluster(la, lb, self.cfg.noise, na, nb)


class ElasticSettings(Protocol):
    """The ``elastic.*`` keys the collector reads (``agents.config.ElasticConfig``)."""

    rule: str
    bank_size: int
    min_cluster_size: int
    min_samples: int
    refit_every: int
    noise: str
    max_d: int
    features: str


@dataclass(frozen=True)
class StepMechanism:
    """How a learner stores its experience.

    ``make(cfg, num_seeds, k, obs_dim, n_actions)`` builds the collector; ``max_steps(cfg)`` is the
    most env steps one stored transition can span (the length histograms' size);
    ``filled_after(cfg, k, n)``: env steps after which every seed's buffer is sure to hold
    n transitions, whatever the seed did (every env step has an acting agent; an agent's
    transitions cover its steps, each at most ``max_steps`` long, and at most
    ``max_steps - 1`` steps per agent are still pending).
    """

    make: Callable[[ExperimentConfig, int, int, int, int], Collector]
    max_steps: Callable[[ExperimentConfig], int]
    filled_after: Callable[[ExperimentConfig, int, int], int]


def _elastic(cfg: ExperimentConfig, num_seeds: int, k: int, obs_dim: int, n_actions: int) -> Collector:
    feat_dim = n_actions if cfg.elastic.features == "q" else cfg.agent.hidden[-1]
    return Elastic(num_seeds, k, obs_dim, feat_dim, cfg.agent.gamma, cfg.elastic)


STEP_MECHANISMS: dict[str, StepMechanism] = {
    # One transition per acting agent-step.
    "dqn": StepMechanism(lambda cfg, s, k, d, a: OneStep(s * k), lambda cfg: 1, lambda cfg, k, n: n),
    # One transition per agent-step once n rewards follow it (an episode end flushes the rest).
    "nstep": StepMechanism(
        lambda cfg, s, k, d, a: NStep(s * k, cfg.agent.n_step, cfg.agent.gamma),
        lambda cfg: cfg.agent.n_step,
        lambda cfg, k, n: n + k * (cfg.agent.n_step - 1),
    ),
    # One segment per at most max_d agent-steps.
    "elastic": StepMechanism(
        _elastic, lambda cfg: cfg.elastic.max_d, lambda cfg, k, n: n * cfg.elastic.max_d + k * (cfg.elastic.max_d - 1)
    ),
}


if tuple(STEP_MECHANISMS) != LEARNERS:  # pragma: no cover - a learner named without a collector, or the reverse
    raise ImportError(
        f"agents.collect has step mechanisms {tuple(STEP_MECHANISMS)}, agents.mechanisms names {LEARNERS}"
    )


def make_collector(
    cfg: ExperimentConfig, num_seeds: int, k: int, obs_dim: int, n_actions: int = N_ACTIONS
) -> Collector:
    """The step mechanism of ``cfg.agent.name`` over ``num_seeds * k`` agent streams (``n_actions``: the
    length of a Q-value vector, which elastic clusters with ``elastic.features = q``)."""
    return STEP_MECHANISMS[cfg.agent.name].make(cfg, num_seeds, k, obs_dim, n_actions)


def first_update_step(cfg: ExperimentConfig, k: int) -> int:
    """The env step (0-based) of a run's first update: ``agent.learning_starts``, or later if a seed's
    buffer might not hold ``agent.batch_size`` transitions by then.

    It depends on the configuration alone, never on what a seed or its group did, so a seed
    trains the same alone, in any lockstep group, and across a resume that splits a group.
    """
    filled = STEP_MECHANISMS[cfg.agent.name].filled_after(cfg, k, cfg.agent.batch_size)
    return max(cfg.agent.learning_starts, filled - 1)


def max_stored_steps(cfg: ExperimentConfig) -> int:
    """The most env steps one stored transition can span under ``cfg``'s step mechanism."""
    return STEP_MECHANISMS[cfg.agent.name].max_steps(cfg)
