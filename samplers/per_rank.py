"""Rank-based prioritized experience replay (Schaul, Quan, Antonoglou and Silver, ICLR 2016).

Transition ``i`` is drawn with probability ``P(i) = p_i^alpha / sum_k p_k^alpha`` where
``p_i = 1 / rank(i)`` and ``rank(i)`` is its position when the buffer is sorted by stored
``|TD|`` descending (rank 1 the largest; equal values by ascending slot, so the order is a
function of the stored values alone). Its importance-sampling weight is
``w_i = (N P(i))^-beta / max_j (N P(j))^-beta = (rank(i) / N)^(alpha beta)``: the largest
weight any stored transition could get is rank ``N``'s (weight_norm="buffer"); with
weight_norm="batch" it is the batch's largest rank ``R``'s, ``(rank(i) / R)^(alpha beta)``.
``beta`` anneals as ``per``'s does (:func:`samplers.per.annealed_beta`).

The draw is stratified and exact. With ``H(r) = sum_{j <= r} j^-alpha``, draw ``k`` of ``B``
aims at ``t_k = (k + u_k) / B * H(N)``, ``u_k`` uniform in [0, 1) from the group's own
generator, and takes the rank ``r`` with ``H(r-1) <= t_k < H(r)`` (the inverse CDF of the
rank distribution); the transition drawn is the one at that rank. This is Schaul et al.'s
segment sampling with each of the ``B`` equal-probability segments cut exactly out of the
rank distribution, where theirs rounds the segments to whole ranks and draws a rank
uniformly inside one (a piecewise-constant approximation): every draw here has marginal
exactly ``P``. Draws are with replacement, as in ``per``.

The defaults of ``alpha`` (0.6) and ``beta0`` (0.4) are ``per``'s, because a config key has
one default across samplers; the rank-based values of the paper (alpha 0.7, beta0 0.5) are
set by presets, e.g. the run ``dqn:per_rank sampler.alpha=0.7 sampler.beta0=0.5``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from perdpp.samplers.base import GroupTdFn, Sampler, check_choice, check_int, check_real, check_td
from perdpp.samplers.batch import Batch
from perdpp.samplers.ieee_math import pow_scalar
from perdpp.samplers.per import PERParams, annealed_beta
from perdpp.samplers.registry import register
from perdpp.samplers.storage import GENERATION, RingStorage

_NORM_BUFFER, _NORM_BATCH = 0, 1
_CORRUPT = "per_rank: group {}'s rank order no longer matches its keys (were keys or order written from outside?)"
_PER_FIELDS = {f.name: f for f in dataclasses.fields(PERParams)}


def _per_field(name: str) -> Any:
    """``per``'s declaration of field ``name`` (default, doc and bounds): a config key has one of each."""
    f = _PER_FIELDS[name]
    return dataclasses.field(default=f.default, metadata=f.metadata)


@dataclass(frozen=True)
class PERRankParams:
    """Parameters of ``per_rank`` (config keys ``sampler.<field>``), declared as ``per``'s.

    ``per``'s ``eps`` has no counterpart: a rank does not depend on the scale of ``|TD|``.
    """

    alpha: float = _per_field("alpha")
    beta0: float = _per_field("beta0")
    beta_steps: int = _per_field("beta_steps")
    weight_norm: str = _per_field("weight_norm")

    def __post_init__(self) -> None:
        check_real("alpha", self.alpha, low=0.0)
        check_real("beta0", self.beta0, low=0.0, high=1.0)
        check_int("beta_steps", self.beta_steps, low=1)
        check_choice("weight_norm", self.weight_norm, ("buffer", "batch"))


@njit(cache=True)
def rank_mass_prefix(capacity, alpha):  # pragma: no cover - numba
    """float64 [capacity + 1]: ``H[0] = 0``, ``H[r] = H[r-1] + r^-alpha`` (``samplers.ieee_math``'s pow,
    summed in rank order, so the same bits on every machine). O(capacity)."""
    h = np.empty(capacity + 1, np.float64)
    h[0] = 0.0
    total = 0.0
    for r in range(1, capacity + 1):
        total += pow_scalar(np.float64(r), -alpha)
        h[r] = total
    return h


@njit(inline="always")
def _before(key, a, b, kb):  # pragma: no cover - numba
    """Whether slot ``a`` ranks before slot ``b`` of key ``kb``: a larger key, or an equal one and a smaller slot."""
    ka = key[a]
    return ka > kb or (ka == kb and a < b)


@njit(inline="always")
def _lower_bound(key, order, lo, hi, b, kb):  # pragma: no cover - numba
    """The first position in ``order[lo:hi]`` (sorted) whose slot does not rank before ``(kb, b)``; O(log)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if _before(key, order[mid], b, kb):
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _resort(key, order, count, slots, values, scratch):  # pragma: no cover - numba
    """Give the distinct slots ``slots`` (int64 [M], ascending) the keys ``values`` and restore ``order`` (slots
    by key descending, ties by ascending slot); returns the new length, or -1 if the order did not match the keys.

    The first ``count`` entries of ``order`` are the current order, which holds exactly the slots
    ``0 .. count - 1`` (a ring fills from slot 0); a slot at or beyond ``count`` is new. Under the old keys,
    binary search finds each changed slot's position and where each new key goes. Only the span from the
    first to the last of those positions changes (to the end if the length grows): it is copied to
    ``scratch`` (int64 [>= count]) and written back in one merge pass, the removed entries dropped and the
    changed slots, sorted by their new keys, let in. Keys are read only by the O(M log N) searches, the
    rest is block copies. O(N + M log N).
    """
    m = slots.shape[0]
    rem = np.empty(m, np.int64)
    q = 0
    for j in range(m):
        c = slots[j]
        if c < count:
            p = _lower_bound(key, order, 0, count, c, key[c])
            if p >= count or order[p] != c:
                return -1
            rem[q] = p
            q += 1
    rem = np.sort(rem[:q])
    neg = np.empty(m, np.float64)
    for j in range(m):
        neg[j] = -values[j]
    perm = np.argsort(neg, kind="mergesort")  # stable over ascending slots: ties by slot
    ins = slots[perm]
    # at[j]: ins[j] goes just before old position at[j] (the old entries ranking before it come first).
    at = np.empty(m, np.int64)
    lo = 0
    for j in range(m):
        lo = _lower_bound(key, order, lo, count, ins[j], values[perm[j]])
        at[j] = lo
    first = at[0] if q == 0 or at[0] < rem[0] else rem[0]
    last = count
    if q == m:  # the length stays: past the last change every entry keeps its place
        last = at[m - 1] if at[m - 1] > rem[q - 1] + 1 else rem[q - 1] + 1
    for o in range(first, last):
        scratch[o - first] = order[o]
    w = first
    o = first
    j = 0
    r = 0
    while o < last or j < m:
        if j < m and at[j] <= o:
            order[w] = ins[j]
            w += 1
            j += 1
            continue
        stop = last
        if r < q and rem[r] < stop:
            stop = rem[r]
        if j < m and at[j] < stop:
            stop = at[j]
        for t in range(o, stop):
            order[w + t - o] = scratch[t - first]
        w += stop - o
        o = stop
        if r < q and rem[r] == o:
            o += 1
            r += 1
    for j in range(m):
        key[slots[j]] = values[j]
    return count - q + m


@njit(cache=True)
def _distinct_last(slots, values, m):  # pragma: no cover - numba
    """The distinct slots of ``slots[:m]`` ascending and, for each, its last value in ``values[:m]``. O(m log m)."""
    perm = np.argsort(slots[:m], kind="mergesort")  # stable: a slot's entries stay in call order
    out_s = np.empty(m, np.int64)
    out_v = np.empty(m, np.float64)
    u = 0
    for j in range(m):
        k = perm[j]
        if u and out_s[u - 1] == slots[k]:
            out_v[u - 1] = values[k]
        else:
            out_s[u] = slots[k]
            out_v[u] = values[k]
            u += 1
    return out_s[:u], out_v[:u]


@njit(cache=True)
def on_add_kernel(key, order, count, max_key, groups, slots, scratch):  # pragma: no cover - numba
    """New transitions in ``slots`` of ``groups`` (int64 [N]) get their group's running maximum key and move to
    their place in the order (an overwritten slot leaves its old place; a slot written twice in one call, when
    a call holds more rows than the ring, moves once). Returns the first group whose order did not match its
    keys, or -1. O(S N + sum_s (count_s + N_s log N_s)) for the N_s rows of group s.
    """
    num_groups = key.shape[0]
    n = slots.shape[0]
    mine = np.empty(n, np.int64)
    vals = np.empty(n, np.float64)
    for s in range(num_groups):
        m = 0
        for k in range(n):
            if groups[k] == s:
                mine[m] = slots[k]
                vals[m] = max_key[s]
                m += 1
        if m:
            us, uv = _distinct_last(mine, vals, m)
            c = _resort(key[s], order[s], count[s], us, uv, scratch)
            if c < 0:
                return s
            count[s] = c
    return -1


@njit(cache=True)
def update_kernel(key, order, count, max_key, meta, check_gen, indices, generations, td, scratch):  # pragma: no cover
    """Store the keys ``td`` [S, B] of slots ``indices`` [S, B] and restore each group's order.

    Validates everything first (returns ``(1, flat_pos)`` for a NaN/inf/negative td, ``(2, flat_pos)`` for
    an index outside ``[0, count_s)``) so a rejected call changes nothing. With ``check_gen`` a slot whose
    generation differs from ``generations`` (overwritten since sampling) is skipped. A slot given twice
    keeps its last value. Raises the running maximum ``max_key`` [S]. Returns ``(0, applied)``, or
    ``(3, group)`` if a group's order did not match its keys. O(sum_s (count_s + B log count_s)).
    """
    num_groups, b = indices.shape
    for s in range(num_groups):
        for k in range(b):
            v = td[s, k]
            if not (v >= 0.0 and v < np.inf):
                return 1, s * b + k
            i = indices[s, k]
            if i < 0 or i >= count[s]:
                return 2, s * b + k
    mine = np.empty(b, np.int64)
    vals = np.empty(b, np.float64)
    applied = 0
    for s in range(num_groups):
        m = 0
        for k in range(b):
            i = indices[s, k]
            if check_gen and meta[s, i, GENERATION] != generations[s, k]:
                continue
            mine[m] = i
            vals[m] = td[s, k]
            if td[s, k] > max_key[s]:
                max_key[s] = td[s, k]
            m += 1
        applied += m
        if m:
            us, uv = _distinct_last(mine, vals, m)
            if _resort(key[s], order[s], count[s], us, uv, scratch) < 0:
                return 3, s
    return 0, applied


# error_model="numpy": no zero-divisor checks (the divisors are ranks >= 1), so the weight loop stays simple.
@njit(cache=True, error_model="numpy")
def draw_kernel(hsum, order, count, u, exponent, norm, out_idx, out_rank, out_w):  # pragma: no cover - numba
    """Stratified rank draw (see the module docstring) for uniforms ``u`` float64 [S, B] in [0, 1).

    Group ``s`` holds ``N = count[s]`` transitions; draw ``k`` targets ``t = (k + u[s, k]) / B * hsum[N]`` and
    takes the first rank ``r`` in ``[1, N]`` with ``hsum[r] > t`` (``N`` if rounding puts ``t`` at ``hsum[N]``),
    by binary search. Outputs [S, B]: ``out_rank`` int64 ``r``, ``out_idx`` int64 the slot ``order[s, r - 1]``,
    ``out_w`` float32 ``(r / N_w)^exponent`` (``exponent = alpha beta``; ``N_w`` is ``N`` for ``norm == 0``,
    the batch's largest rank for ``norm == 1``), computed in float64 with ``samplers.ieee_math``'s pow and
    rounded once. O(S B log N).
    """
    num_groups, b = u.shape
    for s in range(num_groups):
        n = count[s]
        total = hsum[n]
        top = 0
        for k in range(b):
            t = (k + u[s, k]) / b * total
            lo = 1
            hi = n
            while lo < hi:
                mid = (lo + hi) >> 1
                if hsum[mid] > t:
                    hi = mid
                else:
                    lo = mid + 1
            out_rank[s, k] = lo
            out_idx[s, k] = order[s, lo - 1]
            top = lo if lo > top else top
        scale = np.float64(n if norm == 0 else top)
        for k in range(b):
            out_w[s, k] = np.float32(pow_scalar(out_rank[s, k] / scale, exponent))


@register("per_rank")
class PERRankSampler(Sampler):
    """Rank-based PER (the module docstring gives the rule, the draw and the weights).

    Each group keeps the stored ``|TD|`` of every slot (its key) and the slots sorted by key,
    maintained exactly after every add and priority update: the changed slots leave their
    places and are merged back in sorted position. New transitions get the group's running
    maximum key (initially 1, as ``per``'s maximum priority), so each ranks at the top until
    it is replayed; an overwritten slot moves with its new transition. ``td_fn`` is ignored.
    ``update_priorities`` rejects NaN, inf and negative values (pass ``|delta|``) before
    writing anything and skips slots overwritten since they were sampled when given their
    generations.

    Cost: sample O(B (log N + D)); add and update O(N + M log N) per group for M changed
    slots: binary searches, then block copies over the part of the order between the first
    and the last change, which for random keys is most of it (where ``per``'s sum tree costs
    O(M log N), so at capacities near 1e6 this pass is the replay's main cost). Memory: 16
    bytes a slot of each group, ``8 C`` of scratch and ``8 (C + 1)`` of rank masses, computed
    once in O(C).

    Parameters: see :class:`PERRankParams`.
    """

    source = "Schaul et al. 2016, rank-based"

    Params = PERRankParams

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: PERRankParams) -> None:
        super().__init__(storage, rngs, params)
        shape = (storage.num_groups, storage.capacity)
        self.keys = np.zeros(shape, np.float64)
        self.order = np.zeros(shape, np.int64)
        self.count = np.zeros(storage.num_groups, np.int64)
        self._scratch = np.empty(storage.capacity, np.int64)  # the span a call rewrites; groups take turns
        self.max_key = np.ones(storage.num_groups, np.float64)
        self.rank_mass = rank_mass_prefix(storage.capacity, float(params.alpha))
        self._norm = _NORM_BUFFER if params.weight_norm == "buffer" else _NORM_BATCH
        self.beta = float(params.beta0)

    # priorities ------------------------------------------------------------------

    def on_add(self, groups: np.ndarray, slots: np.ndarray) -> None:
        bad = on_add_kernel(
            self.keys,
            self.order,
            self.count,
            self.max_key,
            np.ascontiguousarray(groups, np.int64),
            np.ascontiguousarray(slots, np.int64),
            self._scratch,
        )
        if bad >= 0:
            raise RuntimeError(_CORRUPT.format(bad))

    def update_priorities(self, indices: np.ndarray, generations: np.ndarray | None, td_errors: np.ndarray) -> int:
        check_gen = generations is not None
        code, info = update_kernel(
            self.keys,
            self.order,
            self.count,
            self.max_key,
            self.storage.meta,
            check_gen,
            indices,
            generations if check_gen else indices,
            td_errors,
            self._scratch,
        )
        if code == 1:
            check_td(td_errors)  # builds the message
        if code == 2:
            raise ValueError(f"update_priorities: index out of the filled range at flat position {info}")
        if code == 3:
            raise RuntimeError(_CORRUPT.format(info))
        return int(info)

    def sorted_slots(self, group: int = 0) -> np.ndarray:
        """int64 [N]: group ``group``'s slots by rank (rank ``r`` at position ``r - 1``), a copy."""
        return self.order[group, : self.count[group]].copy()

    # sampling --------------------------------------------------------------------

    def draw(self, u: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slots, ranks (int64 [S, B]) and IS weights (float32 [S, B]) of the draws for uniforms ``u`` float64 [S, B]
        in [0, 1) (every group non-empty: :meth:`sample` checks that)."""
        shape = u.shape
        idx = np.empty(shape, np.int64)
        rank = np.empty(shape, np.int64)
        w = np.empty(shape, np.float32)
        exponent = float(self.params.alpha) * float(beta)
        draw_kernel(self.rank_mass, self.order, self.count, u, exponent, self._norm, idx, rank, w)
        return idx, rank, w

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        self._check_can_sample(batch_size, distinct=False)
        self.beta = annealed_beta(self.params, self.samples)
        self.samples += 1
        idx, _, w = self.draw(self._uniforms(batch_size), self.beta)
        out = self.storage.gather(idx)
        out.weights[...] = w
        return out

    def weight_exponent(self) -> float:
        return self.beta

    def stats(self) -> dict:
        return {"samples": self.samples, "beta": self.beta, "max_key": self.max_key.copy()}


__all__ = ["PERRankParams", "PERRankSampler", "rank_mass_prefix"]
