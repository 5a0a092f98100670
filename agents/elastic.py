"""The elastic step: segments of variable length closed by HDBSCAN cluster labels.

Two parts, both vectorised over the S seeds of a lockstep group:

``Segmenter`` (pure, no clustering): holds each seed's open segment
``(s_t, a_t, R_t, k)`` with ``k`` env steps so far (the paper's d+1 once the latest
reward is in). Each env step adds ``gamma**(k) * r`` to R and then decides, given
whether the labels of the segment's first state s_t and the current state s_{t+d+1}
are the same cluster:

- rule ``table`` (Table 3.1 as written): same -> store ``(s_t, a_t, R_t, s_{t+d+1}, k)``
  and open a new segment at s_{t+d+1}; different -> keep accumulating;
- rule ``section`` (section 2.4, the original Elastic Step DQN): similar states are
  aggregated into one update, so same -> keep accumulating; different -> store.

A segment is also stored when it reaches ``max_d`` steps (bootstrapped), and at episode
end: terminated -> ``terminated=True`` (no bootstrap), truncated -> bootstrapped.

``ClusterBank``: per seed, a ring of the most recent visited-state feature vectors
(Q-vectors as computed when the state was visited, Table 3.1 step 3, or hidden
features). HDBSCAN (``agents.hdbscan``: scikit-learn's labels, computed for all seeds in
one pass) is refitted on the bank every ``refit_every`` env steps; between refits a
vector takes the label of its nearest neighbour among the points of the last fit, for
all seeds in one numba pass (``agents.nearest``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numba import njit

from perdpp.agents.discount import gamma_powers
from perdpp.agents.hdbscan import (
    check_params,
    core_distances_stack,
    distance_rows_stack,
    hdbscan_labels_stack,
    labels_from_distances,
    update_core_distances,
)
from perdpp.agents.nearest import nearest_labels, transposed

RULES = ("table", "section")
NOISE_RULES = ("different", "same", "own-cluster")


@dataclass(frozen=True)
class Segments:
    """Segments closed at one env step, rows for the seeds in ``groups`` (ready for ``group.add``)."""

    groups: np.ndarray  # int64 [N] seed slot in the lockstep group
    obs: np.ndarray  # float32 [N, obs_dim] segment start s_t
    actions: np.ndarray  # int64 [N] a_t
    rewards: np.ndarray  # float32 [N] R_t = sum_i gamma**i r_{t+i}
    next_obs: np.ndarray  # float32 [N, obs_dim] s_{t+k}
    terminated: np.ndarray  # bool [N] episode terminated inside the segment (no bootstrap)
    steps: np.ndarray  # int32 [N] k = number of rewards in R_t (the paper's d+1)


class Segmenter:
    """Open elastic segments of S seeds; see the module docstring for the rules."""

    def __init__(
        self, num_seeds: int, obs_dim: int, feat_dim: int, gamma: float, rule: str = "table", max_d: int = 16
    ) -> None:
        if rule not in RULES:
            raise ValueError(f"elastic.rule: unknown rule {rule!r} (valid: {', '.join(RULES)})")
        if max_d < 1:
            raise ValueError("elastic.max_d must be >= 1")
        self.gamma, self.rule, self.max_d = float(gamma), rule, int(max_d)
        self.k = np.zeros(num_seeds, np.int32)  # 0 = no open segment
        self.ret = np.zeros(num_seeds, np.float64)
        self.start_obs = np.zeros((num_seeds, obs_dim), np.float32)
        self.start_act = np.zeros(num_seeds, np.int64)
        self.start_feat = np.zeros((num_seeds, feat_dim), np.float32)
        # gamma ** k for k = 0..max_d as repeated products (agents.discount: the same on every CPU).
        self._gamma_pow = gamma_powers(self.gamma, self.max_d + 1)

    def open(self, obs: np.ndarray, actions: np.ndarray, feats: np.ndarray) -> None:
        """Start a segment at ``obs`` (state s_t, its action, its feature vector) for seeds with none open."""
        idle = self.k == 0
        if idle.all():
            self.start_obs[:] = obs
            self.start_act[:] = actions
            self.start_feat[:] = feats
        elif idle.any():
            self.start_obs[idle] = obs[idle]
            self.start_act[idle] = actions[idle]
            self.start_feat[idle] = feats[idle]

    def advance(
        self, rewards: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, same: np.ndarray
    ) -> Segments | None:
        """Add this step's rewards ``[S]`` and close segments by the rule.

        ``same[s]``: labels of the segment's first state and of ``next_obs[s]`` (the
        current state s_{t+d+1}) are the same cluster; ignored where the episode ended.
        ``next_obs`` must be the true final observation where an episode ended.
        Returns the closed segments (None if none closed).
        """
        m = self.k.shape[0]
        out = Segments(
            groups=np.empty(m, np.int64),
            obs=np.empty_like(self.start_obs),
            actions=np.empty(m, np.int64),
            rewards=np.empty(m, np.float32),
            next_obs=np.empty((m, self.start_obs.shape[1]), np.float32),
            terminated=np.empty(m, np.bool_),
            steps=np.empty(m, np.int32),
        )
        n = _advance_kernel(
            self.ret,
            self.k,
            self._gamma_pow,
            np.ascontiguousarray(rewards, np.float64),
            np.ascontiguousarray(terminated, np.bool_),
            np.ascontiguousarray(truncated, np.bool_),
            np.ascontiguousarray(same, np.bool_),
            self.rule == "table",
            self.max_d,
            self.start_obs,
            self.start_act,
            np.ascontiguousarray(next_obs),
            out.groups,
            out.obs,
            out.actions,
            out.rewards,
            out.next_obs,
            out.terminated,
            out.steps,
        )
        if n == 0:
            return None
        if n == m:
            return out
        return Segments(
            *(getattr(out, f)[:n] for f in ("groups", "obs", "actions", "rewards", "next_obs", "terminated", "steps"))
        )


@njit(cache=True)
def _advance_kernel(
    ret,
    k,
    gamma_pow,
    rewards,
    terminated,
    truncated,
    same,
    table_rule,
    max_d,
    start_obs,
    start_act,
    next_obs,
    o_groups,
    o_obs,
    o_act,
    o_rew,
    o_nobs,
    o_term,
    o_steps,
):  # pragma: no cover - numba
    """:meth:`Segmenter.advance` for every seed in one pass; the closed segments go to the outputs in seed order.

    ``ret += gamma_pow[k] * rewards`` (float64), ``k += 1``; a segment closes where the rule
    says (table: same cluster; section: different), the episode ended or ``k >= max_d``;
    a closed one is written out (start obs/action, ``float32(ret)``, ``next_obs``,
    terminated, ``k``) and reset. Returns how many closed.
    """
    n = 0
    for s in range(k.shape[0]):
        ret[s] = ret[s] + gamma_pow[k[s]] * rewards[s]
        k[s] += 1
        close = same[s] if table_rule else not same[s]
        if close or terminated[s] or truncated[s] or k[s] >= max_d:
            o_groups[n] = s
            o_obs[n, :] = start_obs[s, :]
            o_act[n] = start_act[s]
            o_rew[n] = np.float32(ret[s])
            o_nobs[n, :] = next_obs[s, :]
            o_term[n] = terminated[s]
            o_steps[n] = k[s]
            k[s] = 0
            ret[s] = 0.0
            n += 1
    return n


def same_cluster(
    la: np.ndarray | torch.Tensor,
    lb: np.ndarray | torch.Tensor,
    noise: str,
    na: np.ndarray | torch.Tensor | None = None,
    nb: np.ndarray | torch.Tensor | None = None,
) -> np.ndarray:
    """Whether label pairs ``la[s], lb[s]`` count as the same cluster under the noise rule.

    ``na``/``nb`` are the indices of the bank points the labels came from (needed by
    ``own-cluster``, where a noise point is a cluster of its own: two noise labels match
    only if they come from the same bank point; -1 = no point).
    """
    la, lb = np.asarray(la), np.asarray(lb)
    eq = la == lb
    noise_a, noise_b = la < 0, lb < 0
    if noise == "same":
        return eq
    if noise == "different":
        return eq & ~noise_a
    if noise == "own-cluster":
        if na is None or nb is None:
            raise ValueError("own-cluster noise rule needs the bank indices of the labels")
        na, nb = np.asarray(na), np.asarray(nb)
        return np.where(noise_a | noise_b, noise_a & noise_b & (na == nb) & (na >= 0), eq)
    raise ValueError(f"elastic.noise: unknown rule {noise!r} (valid: {', '.join(NOISE_RULES)})")


def cluster_labels(
    banks: np.ndarray,
    min_cluster_size: int,
    min_samples: int | None,
    dist: np.ndarray | None = None,
    core: np.ndarray | None = None,
) -> np.ndarray:
    """HDBSCAN labels int64 ``[S, n]`` of the banks float64 ``[S, n, D]`` (what every refit calls).

    ``dist``: the banks' pairwise distances ``[S, >= n, >= n]`` when the caller keeps
    them up to date (``agents.hdbscan.distance_rows``); None computes them. ``core``:
    their core distances ``[S, n]`` where the caller keeps those too (with ``dist`` only).
    """
    if dist is None:
        return hdbscan_labels_stack(banks, min_cluster_size, min_samples)
    return labels_from_distances(dist, banks.shape[1], min_cluster_size, min_samples, core)


class ClusterBank:
    """Per-seed memory banks of feature vectors, HDBSCAN refits and nearest-neighbour labels."""

    def __init__(
        self,
        num_seeds: int,
        feat_dim: int,
        bank_size: int = 256,
        min_cluster_size: int = 5,
        min_samples: int = 0,
        refit_every: int = 10,
    ) -> None:
        self.S, self.D, self.size = num_seeds, feat_dim, int(bank_size)
        self.min_cluster_size = int(min_cluster_size)
        self.min_samples = int(min_samples) or None
        self.refit_every = int(refit_every)
        if self.min_cluster_size < 2 or (self.min_samples is not None and self.min_samples < 1):
            raise ValueError("elastic.min_cluster_size must be >= 2 and elastic.min_samples >= 0")
        self.bank = torch.zeros(num_seeds, self.size, feat_dim)
        self.count = 0
        self.pos = 0
        self.steps = 0
        # The last fit: its points and labels (empty before the first fit -> everything is noise).
        self.fit_points = torch.zeros(num_seeds, 0, feat_dim)
        self.fit_labels = torch.zeros(num_seeds, 0, dtype=torch.int64)
        self._fit_points_t = transposed(self.fit_points)
        self.fits = 0
        self.noise_share = np.ones(num_seeds)  # per seed: share of noise labels in the last fit
        self.clusters = np.zeros(num_seeds, np.int64)  # per seed: clusters (non-noise labels) in the last fit
        # Pairwise distances of the bank slots, kept between refits: a refit recomputes only the rows
        # of the slots written since the last one (refit_every of bank_size), the rest are unchanged.
        self._dist = np.zeros((num_seeds, self.size, self.size))
        self._written: list[int] = []
        self._core: np.ndarray | None = None  # core distances [S, count] of the last fit's points

    def push(self, feats: torch.Tensor) -> None:
        """Store this step's feature vector ``[S, D]`` of each seed; refit every ``refit_every`` pushes."""
        self.bank[:, self.pos] = feats
        self._written.append(self.pos)
        self.pos = (self.pos + 1) % self.size
        self.count = min(self.count + 1, self.size)
        self.steps += 1
        if self.steps % self.refit_every == 0 and self.count > self.min_cluster_size:
            self.refit()

    def refit(self) -> None:
        """Fit HDBSCAN on each seed's bank (``sklearn.cluster.HDBSCAN``'s labels, all seeds in one call).

        Between fits of a full bank only the core distances that the new points can move
        are recomputed (``agents.hdbscan.update_core_distances``).
        """
        n = self.count
        pts = self.bank[:, :n].clone()
        rows = np.unique(np.array(self._written[-self.size :], dtype=np.int64))
        keep_core = self._core is not None and self._core.shape[1] == n
        old_cols = np.ascontiguousarray(self._dist[:, :n][:, :, rows]) if keep_core else None
        distance_rows_stack(pts.numpy(), rows, self._dist)
        self._written.clear()
        k = check_params(n, self.min_cluster_size, self.min_samples)
        if keep_core:
            update_core_distances(self._dist, n, k, self._core, rows, old_cols)
        else:
            self._core = np.empty((self.S, n), dtype=np.float64)
            core_distances_stack(self._dist, n, k, self._core)
        labels = cluster_labels(
            pts.numpy().astype(np.float64), self.min_cluster_size, self.min_samples, self._dist, self._core
        )
        self.fit_points = pts
        self._fit_points_t = transposed(pts)
        self.fit_labels = torch.from_numpy(labels)
        self.noise_share = (labels < 0).mean(axis=1)
        self.clusters = labels.max(axis=1) + 1  # HDBSCAN numbers its clusters 0..n-1
        self.fits += 1

    def labels(self, queries: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """Cluster labels ``[S, Q]`` of ``queries [S, Q, D]`` and the bank index each came from.

        Label of the nearest point of the last fit (exact for points that were in it);
        (-1, -1) before the first fit.
        """
        s, q = queries.shape[0], queries.shape[1]
        if self.fit_points.shape[1] == 0:
            neg = np.full((s, q), -1, np.int64)
            return neg, neg.copy()
        return nearest_labels(queries, self.fit_points, self.fit_labels, self._fit_points_t)
