"""PER-DPP (the seed paper's section 3.1, Table 3.1 steps 6-10).

Stage 1 draws ``K = c * B`` candidates by PER; stage 2 keeps the ``B`` most
diverse by greedy DPP MAP; the batch carries the PER importance weights of
the transitions kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from perdpp.samplers.base import GroupTdFn, check_choice, check_int, check_real
from perdpp.samplers.batch import Batch
from perdpp.samplers.dpp import check_bandwidth
from perdpp.samplers.features import batch_features_t
from perdpp.samplers.greedy_map import _EXACT_PAIRS_MAX_K, _SAMPLED_PAIRS, RADIX_HIST_SIZE, greedy_map_t
from perdpp.samplers.grouped_map import greedy_map_grouped_t
from perdpp.samplers.ieee_math import power_of
from perdpp.samplers.pair_median import column_groups, median_of_groups, representatives
from perdpp.samplers.per import PERParams, PERSampler
from perdpp.samplers.registry import param, register
from perdpp.samplers.storage import RingStorage


@dataclass(frozen=True)
class PERDPPParams(PERParams):
    """Parameters of ``per_dpp``: those of :class:`~samplers.per.PERParams` and the DPP stage's."""

    candidate_multiple: int = param(
        4, "dpp / per_dpp / laber / per_laber: candidates K = multiple * batch_size (at most 64)", lo=1, hi=64
    )
    refresh: str = param(
        "candidates",
        "per_dpp priority refresh: candidates (Table 3.1: fresh TD errors of all K "
        "candidates before the DPP stage; sample needs td_fn) | chosen (only the B chosen, after "
        "learning)",
        choices=("candidates", "chosen"),
    )
    kernel: str = param(
        "diversity",
        "DPP kernel: diversity (q = 1, the paper) | quality (q = sampling "
        "probability over the candidates, after the refresh)",
        choices=("diversity", "quality"),
    )
    bandwidth: float = param(
        0.0,
        "DPP Gaussian kernel bandwidth on the standardised features (0 = median pairwise distance of the candidates)",
        lo=0.0,
    )
    map_eps: float = param(
        1e-10, "DPP greedy MAP: gain d^2 below which it stops and fills the rest by quality (then priority)", lo=0.0
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int("candidate_multiple", self.candidate_multiple, low=1)
        check_choice("refresh", self.refresh, ("candidates", "chosen"))
        check_choice("kernel", self.kernel, ("diversity", "quality"))
        check_bandwidth(self.bandwidth)
        check_real("map_eps", self.map_eps, low=0.0)


@njit(cache=True)
def _choose_kernel(
    obs,
    next_obs,
    rewards,
    actions,
    cand,
    drawn_prio,
    leaves,
    use_quality,
    batch_size,
    bandwidth,
    eps,
    chosen,
    prio,
    positions,
    n_distinct,
    map_filled,
):  # pragma: no cover - numba
    """Stage 2 for every group: distinct candidates, then greedy MAP keeps ``min(B, distinct)`` of them.

    Group s: the distinct slots of ``cand[s]`` [K] ascending, each with its first
    draw (a stable sort, as ``np.unique(return_index=True)``); quality
    ``leaves[s, slot] / max`` when ``use_quality`` else 1; features from the
    candidates' gathered rows ``obs``, ``next_obs`` [S, K, D], ``rewards``,
    ``actions`` [S, K] (:func:`samplers.features.batch_features_t`, equal to the
    storage's :func:`~samplers.features.storage_features_t`); bandwidth the median pairwise
    distance when ``bandwidth`` is 0 (over the distinct feature columns with their
    multiplicities, :mod:`samplers.pair_median`); then :func:`samplers.greedy_map.greedy_map_t`
    (with the diversity kernel and repeated columns, its equal over the column groups,
    :mod:`samplers.grouped_map`).
    Writes ``chosen[s, :m]`` (slots in selection order), ``prio[s, :m]`` (their
    ``drawn_prio`` at the first draw), ``positions[s, :m]`` (that first draw's
    position in ``cand[s]``), ``n_distinct[s]``, adds the quality fills to
    ``map_filled[s]``; the caller fills ``m:B`` where fewer than B were distinct.
    O(S (K log K + B^2 K + B K F + K^2 F)).
    """
    num_groups, k = cand.shape
    n_pairs = _SAMPLED_PAIRS if k > _EXACT_PAIRS_MAX_K else max(k * (k - 1) // 2, 1)
    sq = np.empty(n_pairs, dtype=np.float64)
    pw = np.empty(n_pairs, dtype=np.int64)
    keys = np.empty(n_pairs, dtype=np.int64)
    kw = np.empty(n_pairs, dtype=np.int64)
    hist = np.empty(RADIX_HIST_SIZE, dtype=np.int64)
    rep = np.empty(k, dtype=np.int64)
    weight = np.empty(k, dtype=np.int64)
    group = np.empty(k, dtype=np.int64)
    uniq = np.empty(k, dtype=np.int64)
    first = np.empty(k, dtype=np.int64)
    quality = np.empty(k, dtype=np.float64)
    out = np.empty(batch_size, dtype=np.int64)
    ascending = np.arange(k)
    for s in range(num_groups):
        row = cand[s]
        ordered = True  # stratified draws come in slot order: then the stable sort is the identity
        for t in range(1, k):
            if row[t] < row[t - 1]:
                ordered = False
                break
        order = ascending if ordered else np.argsort(row, kind="mergesort")
        u = 0
        for t in range(k):
            j = order[t]
            v = cand[s, j]
            if u == 0 or v != uniq[u - 1]:
                uniq[u] = v
                first[u] = j
                u += 1
        n_distinct[s] = u
        slots = uniq[:u]
        q = quality[:u]
        if use_quality:
            top = -np.inf
            for t in range(u):
                q[t] = leaves[s, slots[t]]
                top = max(top, q[t])
            for t in range(u):
                q[t] = q[t] / top
        else:
            q[:] = 1.0
        xt = batch_features_t(obs, next_obs, rewards, actions, s, first[:u])
        n_groups = column_groups(xt, rep, weight, group) if 2 <= u <= _EXACT_PAIRS_MAX_K else -1
        xu = representatives(xt, n_groups if 0 < n_groups < u else 0, rep)  # used only where columns repeat
        h = bandwidth if bandwidth > 0.0 else median_of_groups(xt, n_groups, xu, weight, sq, pw, keys, kw, hist)
        m = min(batch_size, u)
        pos = out[:m]
        if 0 < n_groups < u and not use_quality:
            map_filled[s] += greedy_map_grouped_t(xu, weight, group[:u], m, h, eps, pos)
        else:
            map_filled[s] += greedy_map_t(xt, q, m, h, eps, pos)
        for t in range(m):
            chosen[s, t] = slots[pos[t]]
            positions[s, t] = first[pos[t]]
            prio[s, t] = drawn_prio[s, positions[s, t]]


@njit(cache=True)
def _take_rows_kernel(
    positions, idx, obs, act, rew, nobs, term, steps, gen, o_idx, o_obs, o_act, o_rew, o_nobs, o_term, o_steps, o_gen
):  # pragma: no cover - numba
    """Row ``positions[s, b]`` of every field of a grouped batch ``[S, K, ...]`` into ``[S, B, ...]`` outputs."""
    d = obs.shape[2]
    for s in range(positions.shape[0]):
        for b in range(positions.shape[1]):
            j = positions[s, b]
            o_idx[s, b] = idx[s, j]
            src, dst = obs[s, j], o_obs[s, b]  # 1-D views and a loop over their range: vectorised copies
            for c in range(d):
                dst[c] = src[c]
            o_act[s, b] = act[s, j]
            o_rew[s, b] = rew[s, j]
            src, dst = nobs[s, j], o_nobs[s, b]
            for c in range(d):
                dst[c] = src[c]
            o_term[s, b] = term[s, j]
            o_steps[s, b] = steps[s, j]
            o_gen[s, b] = gen[s, j]


def take_candidates(storage: RingStorage, cand: Batch, positions: np.ndarray) -> Batch:
    """The candidates at ``positions`` [S, B] (weights 1): what ``storage.gather`` of their slots gives
    (nothing was written since the draw), copied from the batch the draw gathered."""
    s, b = positions.shape
    k = cand.indices.shape[1]
    out = storage.empty_batch(s, b)
    out.weights[...] = 1.0
    _take_rows_kernel(
        positions,
        cand.indices,
        cand.obs.reshape(s, k, -1),
        cand.actions,
        cand.rewards,
        cand.next_obs.reshape(s, k, -1),
        cand.terminated,
        cand.steps,
        cand.generations,
        out.indices,
        out.obs,
        out.actions,
        out.rewards,
        out.next_obs,
        out.terminated,
        out.steps,
        out.generations,
    )
    return storage.shape_obs(out)


@register("per_dpp")
class PERDPPSampler(PERSampler):
    """PER candidates, DPP selection, PER weights.

    Per call and group: ``K = c * B`` stratified PER draws (with replacement);
    with refresh="candidates", ``td_fn(candidates)`` (a grouped Batch
    ``[S, K]``, duplicates included so the shape is fixed) returns ``|TD|``
    ``[S, K]`` and the candidates' priorities are updated first; duplicates
    are removed (sorted by slot); greedy MAP keeps ``B`` of the distinct ones.
    If fewer than ``B`` distinct candidates were drawn, all of them are kept
    and the rest is filled by the highest-priority transitions not drawn
    (lowest slot on ties). Both kinds of fill (greedy-MAP gain below
    ``map_eps``, and this shortfall) are counted in ``stats()["dpp_filled"]``.

    Weights: ``(p_j / p_min) ** -beta`` with the priorities the candidates were
    drawn with (Table 3.1 step 7, before the step-8 refresh): ``p_min`` is the
    buffer minimum at draw time (weight_norm="buffer") or the minimum over the
    chosen (weight_norm="batch"). Requires at least ``B`` transitions.

    Cost: PER draw O(K log_8 C) + refresh (the learner's forward pass on K) +
    greedy MAP O(B^2 K + B K F), F = 2D + 1 + A.

    Parameters: see :class:`PERDPPParams`.
    """

    Params = PERDPPParams

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: PERDPPParams) -> None:
        super().__init__(storage, rngs, params)
        s = storage.num_groups
        self.map_filled = np.zeros(s, dtype=np.int64)
        self.shortfall_filled = np.zeros(s, dtype=np.int64)
        self.refreshed = 0

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        self._check_can_sample(batch_size, distinct=True)
        p = self.params
        if p.refresh == "candidates" and td_fn is None:
            raise ValueError(
                "per_dpp with refresh='candidates' needs td_fn (the candidates' |TD|); "
                "pass td_fn to sample() or use refresh='chosen'"
            )
        st = self.storage
        num_groups = st.num_groups
        beta = self._next_beta()
        cand, drawn_prio = self._draw(p.candidate_multiple * batch_size, beta)
        drawn_min = self.tree.min()
        if p.refresh == "candidates":
            td = np.asarray(td_fn(cand), dtype=np.float64)
            if td.shape != cand.indices.shape:
                raise ValueError(f"td_fn must return shape {cand.indices.shape}, got {td.shape}")
            # update_priorities rejects a NaN, infinite or negative td (check_td's error) before it writes.
            self.update_priorities(cand.indices, cand.generations, np.ascontiguousarray(td))
            self.refreshed += td.size
        chosen = np.empty((num_groups, batch_size), dtype=np.int64)
        prio = np.empty((num_groups, batch_size), dtype=np.float64)
        positions = np.empty((num_groups, batch_size), dtype=np.int64)
        n_distinct = np.empty(num_groups, dtype=np.int64)
        t = self.tree
        leaves = t.sums[:, t.offsets[t.depth] :]
        k = cand.indices.shape[1]
        _choose_kernel(
            cand.obs.reshape(num_groups, k, -1),
            cand.next_obs.reshape(num_groups, k, -1),
            cand.rewards,
            cand.actions,
            cand.indices,
            drawn_prio,
            leaves,
            p.kernel == "quality",
            batch_size,
            float(p.bandwidth or 0.0),
            float(p.map_eps),
            chosen,
            prio,
            positions,
            n_distinct,
            self.map_filled,
        )
        # Every chosen row is a candidate unless a shortfall fill adds transitions that were not drawn.
        all_distinct = int(n_distinct.min()) >= batch_size
        self.candidate_rows = positions if p.refresh == "candidates" and all_distinct else None
        for s in [] if all_distinct else np.flatnonzero(n_distinct < batch_size):
            m = int(n_distinct[s])
            extra = self._top_priority_excluding(s, np.unique(cand.indices[s]), batch_size - m)
            chosen[s, m:] = extra
            prio[s, m:] = self.tree.leaves(s)[extra]
            self.shortfall_filled[s] += batch_size - m
        if p.weight_norm == "buffer":
            p_min = np.minimum(drawn_min, prio.min(axis=1))[:, None]
        else:
            p_min = prio.min(axis=1, keepdims=True)
        out = self._take_candidates(cand, positions) if all_distinct else st.gather(chosen)
        out.weights[...] = power_of(prio / p_min, -beta, np.float32)
        return out

    def _take_candidates(self, cand: Batch, positions: np.ndarray) -> Batch:
        return take_candidates(self.storage, cand, positions)

    def _top_priority_excluding(self, s: int, exclude: np.ndarray, count: int) -> np.ndarray:
        """``count`` slots of group ``s`` with the highest priority, not in ``exclude`` (ties: lowest slot)."""
        size = int(self.storage.size[s])
        leaves = self.tree.leaves(s)[:size].copy()
        leaves[exclude] = -np.inf
        top = np.argpartition(-leaves, count - 1)[:count] if count < size else np.arange(size)
        order = np.lexsort((top, -leaves[top]))
        return top[order][:count]

    def stats(self) -> dict:
        out = super().stats()
        out.update(
            {
                "dpp_filled": self.map_filled + self.shortfall_filled,
                "map_filled": self.map_filled.copy(),
                "shortfall_filled": self.shortfall_filled.copy(),
                "refreshed": self.refreshed,
            }
        )
        return out
