"""PER-DPP (the seed paper's section 3.1, Table 3.1 steps 6-10), and a correction of its weights.

Stage 1 draws ``K = c * B`` candidates by PER; stage 2 keeps ``B`` of the distinct ones
by greedy DPP MAP, over the candidates in a random order drawn from the group's own
generator: the greedy gains tie often (with the diversity kernel every first gain is 1),
and the paper does not order ties, so no slot may win them by its position.

Importance weights (``weights``):

``paper``
    Table 3.1 step 7: PER's stage-one weights ``(p_j / p_min) ** -beta`` of the
    transitions kept. They correct the PER draw but neither the DPP's selection nor
    the removal of duplicates: a transition the DPP keeps rarely (one near the
    candidates' centroid) is under-replayed with no compensation. When fewer than ``B``
    distinct transitions were drawn, the rest of the batch is filled by the
    highest-priority transitions not drawn (lowest slot on ties), which were never
    drawn and carry PER weights as if they had been; the paper has no rule for this
    case.
``inclusion``
    Weights from each transition's actual inclusion rate. A call includes
    transition ``j`` with expectation ``pi_j = c_j r_j``: ``c_j`` is the probability
    that the stratified PER draw makes it a candidate (``1 - prod_i (1 - f_i)`` over
    the strata its cumulative-priority interval overlaps by the fractions ``f_i``:
    ``K P_j`` when it lies inside one, ``P_j = p_j / total`` at the draw), and ``r_j``
    the expected number of times a candidate ``j`` is kept. ``r_j`` is estimated from
    the slot's own history since it was written: ``(kept_j + A r_0) / (candidate_j +
    A)``, with ``r_0 = B / K`` the mean keep rate and ``A`` = :data:`INCLUSION_PRIOR`
    pseudo-observations of it, so that a new transition starts at PER's weight. PER's
    target is ``B P_j`` per call, so the
    weight is ``(pi_j / (B P_min)) ** -beta`` = ``(p_j / p_min) ** -beta *
    (r_j / r_0) ** -beta`` where ``c_j = K P_j``: PER's weight times the correction of
    the DPP's selection, normalised like PER's (``weight_norm``). Where a transition
    is kept as often as an average candidate the weight is PER's; one kept less often
    gets more, which can exceed 1. With ``beta = 1`` the expected IS-weighted number of
    inclusions is the same for every transition, as it is for PER. The estimate uses
    the counts before the current call, so a draw never sets its own weight. The
    shortfall fill is part of the rule: when fewer than ``B`` distinct transitions
    were drawn, every distinct one is kept and the remaining rows are stage-one draws
    taken again uniformly (each a PER draw, so counted and weighted like any other).

``inclusion`` is the default: weights that ignore the selection do not correct the
sampler that makes it. The paper's preset sets ``paper``, the weights its Table 3.1
prescribes.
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
from perdpp.samplers.ieee_math import pow_scalar, power_of
from perdpp.samplers.pair_median import column_groups, median_of_groups, representatives
from perdpp.samplers.per import PERParams, PERSampler
from perdpp.samplers.registry import param, register
from perdpp.samplers.storage import RingStorage
from perdpp.samplers.sum_tree import prefix_before


@dataclass(frozen=True)
class PERDPPParams(PERParams):
    """Parameters of ``per_dpp``: those of :class:`~samplers.per.PERParams` and the DPP stage's."""

    candidate_multiple: int = param(
        4, "dpp / per_dpp / laber / per_laber: candidates K = multiple * batch_size, multiple <= 64", lo=1, hi=64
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
        "DPP kernel: diversity (q = 1; the paper names no quality term) | quality (q = sampling "
        "probability over the candidates, after the refresh)",
        choices=("diversity", "quality"),
    )
    bandwidth: float = param(
        0.0,
        "DPP Gaussian kernel bandwidth on the standardised features (0 = median pairwise distance of the candidates)",
        lo=0.0,
    )
    map_eps: float = param(
        1e-10,
        "DPP greedy MAP: gain d^2 below which it stops and fills the rest by quality (ties: the first in the "
        "candidates' random order)",
        lo=0.0,
    )
    weights: str = param(
        "inclusion",
        "per_dpp IS weights: inclusion (PER's weight corrected by each transition's estimated keep rate; "
        "shortfall rows are stage-one draws) | paper (Table 3.1 step 7: PER's stage-one weights; shortfall "
        "filled by the highest priorities not drawn)",
        choices=("inclusion", "paper"),
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int("candidate_multiple", self.candidate_multiple, low=1)
        check_choice("refresh", self.refresh, ("candidates", "chosen"))
        check_choice("kernel", self.kernel, ("diversity", "quality"))
        check_bandwidth(self.bandwidth)
        check_real("map_eps", self.map_eps, low=0.0)
        check_choice("weights", self.weights, ("inclusion", "paper"))


#: Pseudo-observations of the mean keep rate ``B / K`` in the ``inclusion`` weights' estimate of a
#: transition's keep rate. A new transition starts at PER's weight whatever the value; fewer let the
#: first kept events of a rarely kept transition swing its weight, more hold it near PER's too long.
#: Four gave the smallest spread of IS-corrected inclusion among 0.05 to 64 in the simulation of
#: ``tests/samplers/test_sampler_per_dpp_weights.py`` (N = 200, B = 16, K = 64, beta = 1).
INCLUSION_PRIOR = 4.0


#: Columns of the per-group selection counters (``diag`` of :func:`_choose_kernel`).
DIAG_CALLS, DIAG_FIRST_LOWEST, DIAG_N, DIAG_SX, DIAG_SY, DIAG_SXX, DIAG_SYY, DIAG_SXY = range(8)


@njit(cache=True)
def shuffle_pairs(a, b, n, u):  # pragma: no cover - numba
    """Put ``a[:n]`` and ``b[:n]`` in one random order, in place: Fisher-Yates driven by ``u[1:n]``
    (uniforms in [0, 1)), step ``t`` swapping entry ``t`` with entry ``floor(u[t] (t + 1))``. O(n)."""
    for t in range(n - 1, 0, -1):
        j = min(int(u[t] * (t + 1)), t)
        a[t], a[j] = a[j], a[t]
        b[t], b[j] = b[j], b[t]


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
    shuffle_u,
    resample_fill,
    chosen,
    prio,
    positions,
    n_distinct,
    distinct,
    map_filled,
    diag,
):  # pragma: no cover - numba
    """Stage 2 for every group: distinct candidates in a random order, then greedy MAP keeps ``min(B, distinct)``.

    Group s: the distinct slots of ``cand[s]`` [K], each with its first draw (a stable
    sort, as ``np.unique(return_index=True)``), put in a random order by
    :func:`shuffle_pairs` on ``shuffle_u[s]`` (uniforms in [0, 1) from the group's
    generator), so that ties of the greedy gains, which go to the first candidate in
    that order, fall at random; quality ``leaves[s, slot] / max`` when ``use_quality``
    else 1; features from the candidates' gathered rows ``obs``, ``next_obs`` [S, K, D],
    ``rewards``, ``actions`` [S, K] (:func:`samplers.features.batch_features_t`, equal to
    the storage's :func:`~samplers.features.storage_features_t`); bandwidth the median
    pairwise distance when ``bandwidth`` is 0 (over the distinct feature columns with
    their multiplicities, :mod:`samplers.pair_median`); then
    :func:`samplers.greedy_map.greedy_map_t` (with the diversity kernel and repeated
    columns, its equal over the column groups, :mod:`samplers.grouped_map`).
    Writes ``chosen[s, :m]`` (slots in selection order), ``prio[s, :m]`` (their
    ``drawn_prio`` at the first draw), ``positions[s, :m]`` (that first draw's position
    in ``cand[s]``), ``n_distinct[s]``, ``distinct[s, :n_distinct[s]]`` (the distinct
    slots), adds the quality fills to ``map_filled[s]``. Where fewer than B were
    distinct: with ``resample_fill`` row ``t`` of ``m:B`` is the stage-one draw at
    position ``floor(shuffle_u[s, t] K)`` (uniforms the shuffle did not use), else the
    caller fills them.
    Adds to ``diag[s]`` (float64 [S, 8], columns ``DIAG_*``): the call; whether the
    first pick is the lowest-slot candidate; and, over the distinct candidates, the
    sums of a Pearson correlation between x = the candidate's distance from the
    candidates' feature centroid (standardised features, divided by the call's mean
    distance) and y = 1 if kept.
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
    dist = np.empty(k, dtype=np.float64)
    kept = np.empty(k, dtype=np.bool_)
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
        lowest = uniq[0]
        shuffle_pairs(uniq, first, u, shuffle_u[s])
        for t in range(u):
            distinct[s, t] = uniq[t]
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
        if resample_fill:
            for t in range(m, batch_size):
                j = min(int(shuffle_u[s, t] * k), k - 1)
                chosen[s, t] = cand[s, j]
                positions[s, t] = j
                prio[s, t] = drawn_prio[s, j]
        _selection_counters(xt, u, pos, slots[pos[0]] == lowest, dist, kept, diag[s])


@njit(cache=True)
def _selection_counters(xt, u, pos, first_is_lowest, dist, kept, diag):  # pragma: no cover - numba
    """Add one call's counters to ``diag`` [8] (see :func:`_choose_kernel`); ``dist``, ``kept`` [>= u] scratch."""
    f = xt.shape[0]
    diag[DIAG_CALLS] += 1.0
    if first_is_lowest:
        diag[DIAG_FIRST_LOWEST] += 1.0
    if u < 2:
        return
    total = 0.0
    for j in range(u):
        dist[j] = 0.0
        kept[j] = False
    for c in range(f):
        mean = 0.0
        for j in range(u):
            mean += xt[c, j]
        mean /= u
        for j in range(u):
            dev = xt[c, j] - mean
            dist[j] += dev * dev
    for j in range(u):
        dist[j] = np.sqrt(dist[j])
        total += dist[j]
    if not total > 0.0:
        return
    scale = u / total
    for t in range(pos.shape[0]):
        kept[pos[t]] = True
    for j in range(u):
        x = dist[j] * scale
        y = 1.0 if kept[j] else 0.0
        diag[DIAG_N] += 1.0
        diag[DIAG_SX] += x
        diag[DIAG_SY] += y
        diag[DIAG_SXX] += x * x
        diag[DIAG_SYY] += y * y
        diag[DIAG_SXY] += x * y


@njit(cache=True)
def _candidate_probability(sums, offsets, depth, cand, out):
    """``out[s, j]``: the probability that a stratified draw of ``K`` (``cand``'s width) from group ``s``'s
    tree draws slot ``cand[s, j]`` at least once, ``1 - prod_i (1 - f_i)`` over the strata ``i`` that the
    slot's cumulative interval overlaps by the fraction ``f_i`` of a stratum (``K P_j`` inside one). O(S K 8 depth)."""
    num_groups, k = cand.shape
    leaf_off = offsets[depth]
    for s in range(num_groups):
        seg = sums[s, 0] / k
        for j in range(k):
            slot = cand[s, j]
            lo = prefix_before(sums, offsets, depth, s, slot) / seg
            hi = lo + sums[s, leaf_off + slot] / seg
            miss = 1.0
            a = lo
            while a < hi:
                end = min(hi, np.floor(a) + 1.0)
                miss *= 1.0 - (end - a)
                a = end
            out[s, j] = min(1.0, max(0.0, 1.0 - miss))


@njit(cache=True)
def _inclusion_weights(
    chosen, positions, cprob, total, p_min, k, beta, distinct, n_distinct, cand_count, kept_count, out_w
):  # pragma: no cover - numba
    """The ``inclusion`` weights float32 ``out_w`` [S, B] (module docstring), then this call's counts.

    ``chosen``/``positions`` [S, B] the batch's slots and their positions among the
    candidates, ``cprob`` [S, K] each candidate's probability of being drawn
    (:func:`_candidate_probability`), ``total``/``p_min`` [S] the draw's total priority
    and the weights' normaliser, ``k`` the candidates per group;
    ``cand_count``/``kept_count`` float64 [S, C] the per-slot counts since each slot
    was written, read for the weights and then incremented: every distinct candidate
    (``distinct[s, :n_distinct[s]]``) once, every batch row once. The power is
    ``samplers.ieee_math``'s. O(S (B + K)).
    """
    num_groups, b = chosen.shape
    r0 = b / k
    neg_beta = -beta
    for s in range(num_groups):
        for t in range(b):
            j = chosen[s, t]
            r = (kept_count[s, j] + INCLUSION_PRIOR * r0) / (cand_count[s, j] + INCLUSION_PRIOR)
            c = cprob[s, positions[s, t]]
            out_w[s, t] = np.float32(pow_scalar(c * r * total[s] / (b * p_min[s]), neg_beta))
        for t in range(n_distinct[s]):
            cand_count[s, distinct[s, t]] += 1.0
        for t in range(b):
            kept_count[s, chosen[s, t]] += 1.0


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
    """PER candidates, DPP selection over them in a random order, PER or inclusion weights.

    Per call and group: ``K = c * B`` stratified PER draws (with replacement);
    with refresh="candidates", ``td_fn(candidates)`` (a grouped Batch
    ``[S, K]``, duplicates included so the shape is fixed) returns ``|TD|``
    ``[S, K]`` and the candidates' priorities are updated first; duplicates
    are removed, the distinct candidates shuffled (``K`` uniforms from the
    group's generator), and greedy MAP keeps ``B`` of them. Fewer than ``B``
    distinct candidates: all are kept and the rest of the batch is filled as
    ``weights`` says (module docstring). Greedy-MAP gains below ``map_eps`` and
    the shortfall are counted in ``stats()["dpp_filled"]`` (``map_filled`` and
    ``shortfall_filled`` apart).

    Weights (``weights``, the module docstring derives them): ``paper``, PER's
    ``(p_j / p_min) ** -beta`` with the priorities the candidates were drawn with
    (Table 3.1 step 7, before the step-8 refresh); ``inclusion``, those times
    ``(r_j / r_0) ** -beta`` for the transition's estimated keep rate. ``p_min``
    is the buffer minimum at draw time (weight_norm="buffer") or the minimum over
    the chosen (weight_norm="batch"). Requires at least ``B`` transitions.

    ``stats()`` also counts, per group, the calls whose first pick was the
    lowest-slot candidate (``first_pick_lowest``, about ``1 / distinct`` of the
    calls when ties fall at random) and the sums of the correlation between a
    candidate's distance from the candidates' centroid and its being kept
    (``keep_centroid_sums``, columns ``n, sx, sy, sxx, syy, sxy``).

    Cost: PER draw O(K log_8 C) + refresh (the learner's forward pass on K) +
    greedy MAP O(B^2 K + B K F), F = 2D + 1 + A; ``inclusion`` adds two float64
    counts per slot and O(K) per call.

    Parameters: see :class:`PERDPPParams`.
    """

    source = "the seed paper, Table 3.1"

    Params = PERDPPParams

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: PERDPPParams) -> None:
        super().__init__(storage, rngs, params)
        s = storage.num_groups
        self.map_filled = np.zeros(s, dtype=np.int64)
        self.shortfall_filled = np.zeros(s, dtype=np.int64)
        self.diag = np.zeros((s, 8), dtype=np.float64)
        self.refreshed = 0
        self._inclusion = params.weights == "inclusion"
        if self._inclusion:
            self.cand_count = np.zeros((s, storage.capacity), dtype=np.float64)
            self.kept_count = np.zeros((s, storage.capacity), dtype=np.float64)

    def on_add(self, groups: np.ndarray, slots: np.ndarray) -> None:
        super().on_add(groups, slots)
        if self._inclusion:  # a written slot holds another transition: its counts restart
            self.cand_count[groups, slots] = 0.0
            self.kept_count[groups, slots] = 0.0

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        # Distinct where it can be: a buffer holding fewer than B transitions still gives B rows (the shortfall fill).
        self._check_can_sample(batch_size, distinct=False)
        p = self.params
        if p.refresh == "candidates" and td_fn is None:
            raise ValueError(
                "per_dpp with refresh='candidates' needs td_fn (the candidates' |TD|); "
                "pass td_fn to sample() or use refresh='chosen'"
            )
        st = self.storage
        num_groups = st.num_groups
        beta = self._next_beta()
        k = p.candidate_multiple * batch_size
        cand, drawn_prio = self._draw(k, beta)
        shuffle_u = self._uniforms(k)
        drawn_min = self.tree.min()
        drawn_total = self.tree.total()
        if self._inclusion:
            t = self.tree
            cprob = np.empty((num_groups, k), dtype=np.float64)
            _candidate_probability(t.sums, t.offsets, t.depth, cand.indices, cprob)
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
        distinct = np.empty((num_groups, k), dtype=np.int64)
        t = self.tree
        leaves = t.sums[:, t.offsets[t.depth] :]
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
            shuffle_u,
            self._inclusion,
            chosen,
            prio,
            positions,
            n_distinct,
            distinct,
            self.map_filled,
            self.diag,
        )
        short = np.flatnonzero(n_distinct < batch_size)
        self.shortfall_filled[short] += batch_size - n_distinct[short]
        # Every row is a candidate unless the paper's fill added transitions that were not drawn.
        all_candidates = self._inclusion or short.size == 0
        self.candidate_rows = positions if p.refresh == "candidates" and all_candidates else None
        if not all_candidates:
            for s in short:
                # The highest-priority transitions not drawn; where the buffer runs out of them (fewer than B
                # stored), stage-one draws again at the positions the unused shuffle uniforms give.
                m = int(n_distinct[s])
                top = min(batch_size - m, int(st.size[s]) - m)
                if top:
                    extra = self._top_priority_excluding(s, distinct[s, :m], top)
                    chosen[s, m : m + top] = extra
                    prio[s, m : m + top] = self.tree.leaves(s)[extra]
                if m + top < batch_size:
                    again = np.minimum((shuffle_u[s, m + top : batch_size] * k).astype(np.int64), k - 1)
                    chosen[s, m + top :] = cand.indices[s, again]
                    prio[s, m + top :] = drawn_prio[s, again]
        if p.weight_norm == "buffer":
            p_min = np.minimum(drawn_min, prio.min(axis=1))
        else:
            p_min = prio.min(axis=1)
        out = self._take_candidates(cand, positions) if all_candidates else st.gather(chosen)
        if self._inclusion:
            _inclusion_weights(
                chosen,
                positions,
                cprob,
                drawn_total,
                p_min,
                k,
                beta,
                distinct,
                n_distinct,
                self.cand_count,
                self.kept_count,
                out.weights,
            )
        else:
            out.weights[...] = power_of(prio / p_min[:, None], -beta, np.float32)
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
                "selection_calls": self.diag[:, DIAG_CALLS].copy(),
                "first_pick_lowest": self.diag[:, DIAG_FIRST_LOWEST].copy(),
                "keep_centroid_sums": self.diag[:, DIAG_N:].copy(),
            }
        )
        return out
