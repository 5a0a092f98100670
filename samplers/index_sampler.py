"""PER, DPP and PER-DPP over the slot indices of a storage someone else owns.

The rules of :mod:`samplers.per`, :mod:`samplers.dpp` and :mod:`samplers.per_dpp`
read transitions from the suite's own :class:`~samplers.storage.RingStorage`.
Other libraries keep their own arrays (Stable-Baselines3's ``ReplayBuffer``,
TorchRL's ``LazyTensorStorage``); these classes choose *which slots* to
replay and leave the gathering to the caller. They run on the same kernels
(the fan-out-8 sum tree, the stratified draw, the greedy MAP) and take the same
``Params`` dataclasses, so a parameter means the same thing everywhere.

Slots are ``0 .. capacity-1``; the filled slots are always a prefix (a ring
buffer fills from slot 0), whose length the sampler tracks from :meth:`add`.
What the rule needs from the storage comes through two callbacks on slot
arrays: ``features_fn(slots int64 [K]) -> float [K, F]`` (the DPP kernel's
features, e.g. :func:`samplers.transition_features`) and
``td_fn(slots int64 [K]) -> |TD| [K]`` (PER-DPP's candidate refresh).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from perdpp.samplers.base import check_td
from perdpp.samplers.dpp import DPPParams
from perdpp.samplers.greedy_map import greedy_map_stats
from perdpp.samplers.ieee_math import power_of
from perdpp.samplers.per import PERParams, annealed_beta, draw_kernel, on_add_kernel, update_kernel
from perdpp.samplers.per_dpp import PERDPPParams
from perdpp.samplers.sum_tree import SumTree

#: Slots int64 [K] -> DPP features float [K, F].
FeaturesFn = Callable[[np.ndarray], np.ndarray]
#: Slots int64 [K] -> |TD error| [K] of those transitions under the current networks.
SlotTdFn = Callable[[np.ndarray], np.ndarray]

_GROUP0 = np.zeros(1, dtype=np.int64)
# update_kernel reads slot generations only when asked to; these samplers do not track them.
_NO_META = np.zeros((1, 1, 4), dtype=np.int64)


def _check_batch_size(batch_size: Any) -> int:
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    return int(batch_size)


class PERIndexSampler:
    """Proportional PER over ``capacity`` slots: sum tree + min tree, stratified draws.

    Same rule as :class:`samplers.per.PERSampler` (priorities
    ``(|td| + eps) ** alpha``, new slots at the running maximum priority, beta
    annealed per :meth:`sample` call, weights ``(p_j / p_min) ** -beta``), with
    the gather left to the caller. ``rng`` draws every uniform.

    Cost: add O(N 8 log_8 C), sample O(B 8 log_8 C), update O(B 8 log_8 C).
    """

    def __init__(self, capacity: int, params: PERParams, rng: np.random.Generator) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self.params = params
        self.rng = rng
        self._norm = 0 if params.weight_norm == "buffer" else 1
        self.samples = 0
        self.beta = float(params.beta0)
        self.clear()

    def clear(self) -> None:
        """Forget every priority (an emptied storage); the beta schedule keeps its count."""
        self.tree = SumTree(1, self.capacity)
        self.max_prio = np.ones(1, dtype=np.float64)
        self.size = np.zeros(1, dtype=np.int64)

    def __len__(self) -> int:
        return int(self.size[0])

    # priorities ------------------------------------------------------------------

    def add(self, slots: np.ndarray) -> None:
        """Slots int64 [N] were (over)written: they get the running maximum priority."""
        slots = np.ascontiguousarray(slots, dtype=np.int64).reshape(-1)
        if slots.size == 0:
            return
        lo, hi = int(slots.min()), int(slots.max())
        if lo < 0 or hi >= self.capacity:
            raise ValueError(f"slots must lie in [0, {self.capacity}), got {lo}..{hi}")
        groups = _GROUP0 if slots.size == 1 else np.zeros(slots.size, dtype=np.int64)
        t = self.tree
        on_add_kernel(t.sums, t.mins, t.offsets, t.depth, groups, slots, self.max_prio)
        if hi >= self.size[0]:
            self.size[0] = hi + 1

    def update(self, slots: np.ndarray, td_errors: np.ndarray) -> int:
        """Priorities of ``slots`` int64 [B] from ``|TD|`` ``td_errors`` [B]; returns how many were set.

        NaN, inf, negative values or slots outside the filled prefix raise
        ValueError before anything is written.
        """
        idx = np.ascontiguousarray(slots, dtype=np.int64).reshape(1, -1)
        td = np.ascontiguousarray(td_errors, dtype=np.float64).reshape(1, -1)
        if td.shape != idx.shape:
            raise ValueError(f"td_errors must have {idx.shape[1]} entries (one per slot), got {td.shape[1]}")
        p = self.params
        prio = power_of(np.abs(td) + p.eps, p.alpha)
        # The same guard as per's: a priority the sum tree cannot add up without overflow is refused.
        limit = float(np.finfo(np.float64).max) / (2.0 * self.capacity)
        if prio.size and not prio.max() <= limit and np.isfinite(td).all() and (td >= 0).all():
            worst = int(np.argmax(prio))
            raise ValueError(
                f"update: td {float(td.reshape(-1)[worst])!r} gives priority {float(prio.reshape(-1)[worst]):.3g}, "
                f"which would overflow the sum tree (at most {limit:.3g} per slot with capacity {self.capacity}); "
                "the TD errors have diverged"
            )
        t = self.tree
        code, info = update_kernel(
            t.sums, t.mins, t.offsets, t.depth, _NO_META, self.size, False, idx, idx, td, prio, self.max_prio
        )
        if code == 1:
            check_td(td)
        if code == 2:
            raise ValueError(
                f"slot {int(idx[0, info])} is outside the filled part of the buffer [0, {int(self.size[0])})"
            )
        return int(info)

    def priorities(self, slots: np.ndarray) -> np.ndarray:
        """Stored priorities float64 [B] of ``slots``."""
        return self.tree.leaves(0)[np.asarray(slots, dtype=np.int64)]

    def probabilities(self, slots: np.ndarray) -> np.ndarray:
        """Sampling probabilities ``P(j)`` float64 [B] of ``slots``."""
        return self.priorities(slots) / self.tree.sums[0, 0]

    # sampling --------------------------------------------------------------------

    def _next_beta(self) -> float:
        self.beta = annealed_beta(self.params, self.samples)
        self.samples += 1
        return self.beta

    def _draw(self, count: int, beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``count`` stratified draws: slots int64, priorities float64, weights float32 (all [count])."""
        if self.size[0] == 0:
            raise ValueError("cannot sample from an empty buffer")
        u = np.empty((1, count), dtype=np.float64)
        self.rng.random(out=u[0])
        idx = np.empty((1, count), dtype=np.int64)
        prio = np.empty((1, count), dtype=np.float64)
        w = np.empty((1, count), dtype=np.float32)
        t = self.tree
        bad, _ = draw_kernel(t.sums, t.mins, t.offsets, t.depth, u, beta, self._norm, idx, prio, w)
        if bad >= 0:
            raise ValueError("the buffer has zero total priority (eps = 0 and all |td| = 0?)")
        return idx[0], prio[0], w[0]

    def sample(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """``batch_size`` slots drawn with replacement, and their IS weights: int64 [B], float32 [B]."""
        idx, _, w = self._draw(_check_batch_size(batch_size), self._next_beta())
        return idx, w

    # state -----------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Plain, picklable state: leaf priorities, running max, fill, schedule and generator."""
        return {
            "capacity": self.capacity,
            "leaves": self.tree.leaves(0).copy(),
            "max_priority": float(self.max_prio[0]),
            "size": int(self.size[0]),
            "samples": int(self.samples),
            "beta": float(self.beta),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output; the trees are rebuilt from the leaves."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"state is for capacity {state['capacity']}, this sampler has {self.capacity}")
        leaves = np.asarray(state["leaves"], dtype=np.float64)
        self.tree = SumTree(1, self.capacity)
        self.tree.set(np.zeros(self.capacity, dtype=np.int64), np.arange(self.capacity), leaves)
        self.max_prio = np.array([state["max_priority"]], dtype=np.float64)
        self.size = np.array([state["size"]], dtype=np.int64)
        self.samples = int(state["samples"])
        self.beta = float(state["beta"])
        self.rng.bit_generator.state = state["rng"]

    def stats(self) -> dict[str, Any]:
        return {
            "samples": self.samples,
            "beta": self.beta,
            "max_priority": float(self.max_prio[0]),
            "total_priority": float(self.tree.sums[0, 0]),
        }


class PERDPPIndexSampler(PERIndexSampler):
    """PER-DPP over slot indices: PER candidates, optional |TD| refresh, greedy-MAP selection, PER weights.

    The rule of :class:`samplers.per_dpp.PERDPPSampler`: ``K = c * B``
    stratified PER draws; with refresh="candidates" ``td_fn(candidates)``
    (duplicates included) gives their fresh ``|TD|``, stored before the DPP
    stage; duplicates are dropped (sorted by slot); greedy MAP keeps ``B`` of
    the distinct ones on ``features_fn``'s features; a shortfall of distinct
    candidates is filled with the highest-priority slots not drawn. Weights
    use the priorities the candidates were drawn with. Requires at least ``B``
    filled slots. Cost: the PER draw, the refresh (the caller's forward pass
    on K), greedy MAP O(B^2 K + B K F).
    """

    def __init__(self, capacity: int, params: PERDPPParams, rng: np.random.Generator) -> None:
        super().__init__(capacity, params, rng)
        self.map_filled = 0
        self.shortfall_filled = 0
        self.refreshed = 0

    @property
    def needs_td_fn(self) -> bool:
        """True when :meth:`sample` must be given ``td_fn`` (refresh="candidates")."""
        return self.params.refresh == "candidates"

    def sample(
        self,
        batch_size: int,
        features_fn: FeaturesFn | None = None,  # type: ignore[override]
        td_fn: SlotTdFn | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``batch_size`` distinct slots and their IS weights (int64 [B], float32 [B])."""
        b = _check_batch_size(batch_size)
        p = self.params
        if features_fn is None:
            raise ValueError("per_dpp needs features_fn (slots -> DPP features [K, F])")
        if self.needs_td_fn and td_fn is None:
            raise ValueError(
                "per_dpp with refresh='candidates' needs td_fn (the candidates' |TD|); pass one or use refresh='chosen'"
            )
        if self.size[0] < b:
            raise ValueError(f"per_dpp draws {b} distinct transitions but the buffer holds only {int(self.size[0])}")
        beta = self._next_beta()
        cand, drawn_prio, _ = self._draw(p.candidate_multiple * b, beta)
        drawn_min = float(self.tree.mins[0, 0])
        if self.needs_td_fn:
            td = np.asarray(td_fn(cand), dtype=np.float64).reshape(-1)
            if td.shape != cand.shape:
                raise ValueError(f"td_fn must return {cand.shape[0]} values (one per candidate), got {td.shape[0]}")
            check_td(td)
            self.update(cand, td)
            self.refreshed += td.size
        uniq, first = np.unique(cand, return_index=True)
        quality = None
        if p.kernel == "quality":
            now = self.tree.leaves(0)[uniq]
            quality = now / now.max()
        m = min(b, uniq.shape[0])
        feats = np.asarray(features_fn(uniq), dtype=np.float64)
        if feats.ndim != 2 or feats.shape[0] != uniq.shape[0]:
            raise ValueError(f"features_fn must return [{uniq.shape[0]}, F] features, got shape {feats.shape}")
        pos, filled = greedy_map_stats(feats, m, p.bandwidth or None, quality, p.map_eps)  # 0: median
        self.map_filled += filled
        chosen = np.empty(b, dtype=np.int64)
        prio = np.empty(b, dtype=np.float64)
        chosen[:m] = uniq[pos]
        prio[:m] = drawn_prio[first[pos]]
        if m < b:
            extra = self._top_priority_excluding(uniq, b - m)
            chosen[m:] = extra
            prio[m:] = self.tree.leaves(0)[extra]
            self.shortfall_filled += b - m
        p_min = min(drawn_min, float(prio.min())) if p.weight_norm == "buffer" else float(prio.min())
        return chosen, power_of(prio / p_min, -beta, np.float32)

    def _top_priority_excluding(self, exclude: np.ndarray, count: int) -> np.ndarray:
        """``count`` filled slots with the highest priority, not in ``exclude`` (ties: lowest slot)."""
        size = int(self.size[0])
        leaves = self.tree.leaves(0)[:size].copy()
        leaves[exclude] = -np.inf
        top = np.argpartition(-leaves, count - 1)[:count] if count < size else np.arange(size)
        order = np.lexsort((top, -leaves[top]))
        return top[order][:count]

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out.update(
            {
                "dpp_filled": self.map_filled + self.shortfall_filled,
                "map_filled": self.map_filled,
                "shortfall_filled": self.shortfall_filled,
                "refreshed": self.refreshed,
            }
        )
        return out


class DPPIndexSampler:
    """DPP over slot indices: ``K = c * B`` distinct uniform candidates, greedy MAP keeps ``B``; weights 1.

    The rule of :class:`samplers.dpp.DPPSampler`. No priorities. Cost O(B^2 K + B K F).
    """

    def __init__(self, params: DPPParams, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        self.samples = 0
        self.map_filled = 0

    def sample(self, batch_size: int, size: int, features_fn: FeaturesFn) -> tuple[np.ndarray, np.ndarray]:
        """``batch_size`` distinct slots of the filled prefix ``[0, size)``, and weights 1 (float32 [B])."""
        b = _check_batch_size(batch_size)
        if size < b:
            raise ValueError(f"dpp draws {b} distinct transitions but the buffer holds only {size}")
        k = min(self.params.candidate_multiple * b, int(size))
        cand = self.rng.choice(int(size), size=k, replace=False).astype(np.int64)
        feats = np.asarray(features_fn(cand), dtype=np.float64)
        pos, filled = greedy_map_stats(feats, b, self.params.bandwidth or None, None, self.params.map_eps)
        self.map_filled += filled
        self.samples += 1
        return cand[pos], np.ones(b, dtype=np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {"samples": self.samples, "map_filled": self.map_filled, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.samples = int(state["samples"])
        self.map_filled = int(state["map_filled"])
        self.rng.bit_generator.state = state["rng"]

    def stats(self) -> dict[str, Any]:
        return {"samples": self.samples, "dpp_filled": self.map_filled, "map_filled": self.map_filled}
