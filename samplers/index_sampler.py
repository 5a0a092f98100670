"""PER, rank-based PER, DPP, PER-DPP, LaBER and PER-LaBER over the slot indices of a storage someone else owns.

The rules of :mod:`samplers.per`, :mod:`samplers.dpp`, :mod:`samplers.per_dpp`,
:mod:`samplers.laber` and :mod:`samplers.per_laber` read transitions from the
suite's own :class:`~samplers.storage.RingStorage`. Other libraries keep their
own arrays (Stable-Baselines3's ``ReplayBuffer``, TorchRL's
``LazyTensorStorage``); these classes choose *which slots* to replay and leave
the gathering to the caller. They run on the same kernels (the fan-out-8 sum
tree, the stratified draw, the greedy MAP, LaBER's subsample) and take the
same ``Params`` dataclasses, so a parameter means the same thing everywhere.

Slots are ``0 .. capacity-1``; the filled slots are always a prefix (a ring
buffer fills from slot 0), whose length the sampler tracks from :meth:`add`.
What the rule needs from the storage comes through two callbacks on slot
arrays: ``features_fn(slots int64 [K]) -> float [K, F]`` (the DPP kernel's
features, e.g. :func:`samplers.transition_features`) and
``td_fn(slots int64 [K]) -> |TD| [K]`` (PER-DPP's candidate refresh, and the
candidates' scores LaBER and PER-LaBER subsample by).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from perdpp.samplers.base import check_real, check_td
from perdpp.samplers.dpp import DPPParams
from perdpp.samplers.greedy_map import greedy_map_stats
from perdpp.samplers.ieee_math import power_of
from perdpp.samplers.laber import LaBERParams, subsample
from perdpp.samplers.per import (
    PERParams,
    annealed_beta,
    draw_kernel,
    max_priority,
    on_add_kernel,
    unsaturated_priority,
    update_kernel,
)
from perdpp.samplers.per_dpp import PERDPPParams, _candidate_probability, _inclusion_weights, shuffle_pairs
from perdpp.samplers.per_laber import PERLaBERParams
from perdpp.samplers.per_rank import PERRankParams, rank_mass_prefix
from perdpp.samplers.per_rank import draw_kernel as rank_draw_kernel
from perdpp.samplers.per_rank import on_add_kernel as rank_add_kernel
from perdpp.samplers.per_rank import update_kernel as rank_update_kernel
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


def _check_capacity(capacity: Any) -> int:
    if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
        raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
    return int(capacity)


def _written_slots(slots: Any, capacity: int) -> np.ndarray:
    """Slots given to an ``add`` as int64 [N], each in ``[0, capacity)`` (else ValueError)."""
    out = np.ascontiguousarray(slots, dtype=np.int64).reshape(-1)
    if out.size:
        lo, hi = int(out.min()), int(out.max())
        if lo < 0 or hi >= capacity:
            raise ValueError(f"slots must lie in [0, {capacity}), got {lo}..{hi}")
    return out


def _unwritten(slot: int, size: int) -> str:
    """The refusal of a priority update on ``slot`` when only ``[0, size)`` has been written.

    A slot not yet written has no priority to change: it is drawn from once it is added, at the running
    maximum. TorchRL's own sampler accepts such an update and lets the write overwrite it; these samplers
    sample only what was written, so the update is refused instead of being silently lost.
    """
    return (
        f"slot {slot} is outside the filled part of the buffer [0, {size}): set a priority after the data is "
        "written (new data gets the running maximum priority)"
    )


def _fresh_td(td_fn: SlotTdFn, cand: np.ndarray) -> np.ndarray:
    """``td_fn(cand)`` as float64 [K], one finite value >= 0 per candidate, or ValueError."""
    td = np.asarray(td_fn(cand), dtype=np.float64).reshape(-1)
    if td.shape != cand.shape:
        raise ValueError(f"td_fn must return {cand.shape[0]} values (one per candidate), got {td.shape[0]}")
    check_td(td)
    return td


def _laber_pick(
    rng: np.random.Generator, cand: np.ndarray, td: np.ndarray, eps: float, count: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LaBER's subsample of ``count`` among ``cand`` [K] scored ``td`` [K], on ``count`` uniforms from ``rng``.

    Returns the slots int64 [count], their weights float32 [count] and their positions in ``cand``.
    """
    u = np.empty((1, count), dtype=np.float64)
    rng.random(out=u[0])
    positions, weights = subsample(td.reshape(1, -1), eps, u)
    return cand[positions[0]], weights[0], positions[0]


class PERIndexSampler:
    """Proportional PER over ``capacity`` slots: sum tree + min tree, stratified draws.

    Same rule as :class:`samplers.per.PERSampler` (priorities
    ``(|td| + eps) ** alpha``, new slots at the running maximum priority, beta
    annealed per :meth:`sample` call, weights ``(p_j / p_min) ** -beta``), with
    the gather left to the caller. ``rng`` draws every uniform.

    Cost: add O(N 8 log_8 C), sample O(B 8 log_8 C), update O(B 8 log_8 C).
    """

    def __init__(self, capacity: int, params: PERParams, rng: np.random.Generator) -> None:
        self.capacity = _check_capacity(capacity)
        self.params = params
        self.rng = rng
        self._norm = 0 if params.weight_norm == "buffer" else 1
        self.samples = 0
        self.beta = float(params.beta0)
        self.beta_fixed: float | None = None  # set_beta: a value a caller's schedule drives, in place of ours
        self.clear()

    def set_beta(self, value: float) -> None:
        """From now on every draw uses IS exponent ``value`` (in [0, 1]) instead of the beta0 -> 1 schedule."""
        check_real("beta", value, low=0.0, high=1.0)
        self.beta_fixed = self.beta = float(value)

    def set_alpha(self, value: float) -> bool:
        """Priority exponent ``value`` (>= 0) from now on. Stored priorities ``(|td| + eps) ** alpha`` are raised to
        ``value / alpha`` so they follow it at once; from alpha 0 they cannot be (every priority is 1 there) and
        keep that until updated, while new data gets the running maximum of the raw ``|td|`` kept at alpha 0,
        raised to ``value``. Returns False in that case."""
        check_real("alpha", value, low=0.0)
        old = float(self.params.alpha)
        if float(value) == old:
            return True
        if float(value) == 0.0:
            self.zero_alpha_max = self.raw_max()
        self.params = dataclasses.replace(self.params, alpha=float(value))
        if old == 0.0:
            # New data still gets the running maximum: the raw maximum kept while alpha was 0, raised to the new alpha.
            self.max_prio[0] = float(power_of(np.array([self.zero_alpha_max + self.params.eps]), float(value))[0])
            return False
        n = int(self.size[0])
        ratio = float(value) / old
        leaves = power_of(self.tree.leaves(0)[:n].copy(), ratio)
        self.tree.set(np.zeros(n, dtype=np.int64), np.arange(n, dtype=np.int64), leaves)
        self.max_prio[0] = float(power_of(self.max_prio.copy(), ratio)[0])
        return True

    def clear(self) -> None:
        """Forget every priority (an emptied storage); the beta schedule keeps its count."""
        self.tree = SumTree(1, self.capacity)
        self.max_prio = np.ones(1, dtype=np.float64)
        self.size = np.zeros(1, dtype=np.int64)
        # At alpha 0 every priority is 1, so the running maximum of the raw |td| is kept here instead.
        self.zero_alpha_max = 1.0

    def __len__(self) -> int:
        return int(self.size[0])

    def raw_max(self) -> float:
        """The running maximum as a raw ``|td|``: the value whose ``(|td| + eps) ** alpha`` new data gets."""
        if self.params.alpha == 0:
            return self.zero_alpha_max
        return max(float(self.max_prio[0]) ** (1.0 / self.params.alpha) - self.params.eps, 0.0)

    # priorities ------------------------------------------------------------------

    def add(self, slots: np.ndarray) -> None:
        """Slots int64 [N] were (over)written: they get the running maximum priority."""
        slots = _written_slots(slots, self.capacity)
        if slots.size == 0:
            return
        groups = _GROUP0 if slots.size == 1 else np.zeros(slots.size, dtype=np.int64)
        t = self.tree
        on_add_kernel(t.sums, t.mins, t.offsets, t.depth, groups, slots, self.max_prio)
        self.size[0] = max(int(self.size[0]), int(slots.max()) + 1)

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
        limit = max_priority(self.capacity)
        if prio.size and not prio.max() <= limit and np.isfinite(td).all() and (td >= 0).all():
            worst = float(td.reshape(-1)[int(np.argmax(prio))])
            raise ValueError(
                f"update: td {worst!r} gives priority {unsaturated_priority(worst, p.eps, p.alpha):.3g}, "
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
            raise ValueError(_unwritten(int(idx[0, info]), int(self.size[0])))
        if p.alpha == 0 and td.size:
            self.zero_alpha_max = max(self.zero_alpha_max, float(np.abs(td).max()))
        return int(info)

    def priorities(self, slots: np.ndarray) -> np.ndarray:
        """Stored priorities float64 [B] of ``slots``."""
        return self.tree.leaves(0)[np.asarray(slots, dtype=np.int64)]

    def probabilities(self, slots: np.ndarray) -> np.ndarray:
        """Sampling probabilities ``P(j)`` float64 [B] of ``slots``."""
        return self.priorities(slots) / self.tree.sums[0, 0]

    # sampling --------------------------------------------------------------------

    def _next_beta(self) -> float:
        self.beta = annealed_beta(self.params, self.samples) if self.beta_fixed is None else self.beta_fixed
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
            "beta_fixed": self.beta_fixed,
            "alpha": float(self.params.alpha),
            "zero_alpha_max": self.zero_alpha_max,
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
        self.beta_fixed = None if state.get("beta_fixed") is None else float(state["beta_fixed"])
        if "alpha" in state and float(state["alpha"]) != float(self.params.alpha):  # the leaves already follow it
            self.params = dataclasses.replace(self.params, alpha=float(state["alpha"]))
        self.zero_alpha_max = float(state.get("zero_alpha_max", 1.0))
        self.rng.bit_generator.state = state["rng"]

    def stats(self) -> dict[str, Any]:
        return {
            "samples": self.samples,
            "beta": self.beta,
            "max_priority": float(self.max_prio[0]),
            "total_priority": float(self.tree.sums[0, 0]),
        }


class PERRankIndexSampler:
    """Rank-based PER over ``capacity`` slots: the rule of :class:`samplers.per_rank.PERRankSampler` on its kernels.

    Each slot's key is its stored ``|TD|`` (new and overwritten slots get the running
    maximum key, initially 1); the slots are kept sorted by key, exactly; a draw takes
    ``B`` stratified ranks of ``P(r) ~ r^-alpha`` and weights ``(r / N)^(alpha beta)``
    (``weight_norm="batch"``: over the batch's largest rank). ``rng`` draws every
    uniform, ``B`` per :meth:`sample`. Cost: add and update O(N + M log N), sample
    O(B log N).
    """

    def __init__(self, capacity: int, params: PERRankParams, rng: np.random.Generator) -> None:
        self.capacity = _check_capacity(capacity)
        self.params = params
        self.rng = rng
        self._norm = 0 if params.weight_norm == "buffer" else 1
        self.samples = 0
        self.beta = float(params.beta0)
        self.beta_fixed: float | None = None
        self.rank_mass = rank_mass_prefix(self.capacity, float(params.alpha))
        self.clear()

    def set_beta(self, value: float) -> None:
        """From now on every draw uses IS exponent ``value`` (in [0, 1]) instead of the beta0 -> 1 schedule."""
        check_real("beta", value, low=0.0, high=1.0)
        self.beta_fixed = self.beta = float(value)

    def set_alpha(self, value: float) -> bool:
        """Rank exponent ``value`` (>= 0) from now on: the ranks' masses are recomputed (a rank does not depend on
        alpha, so nothing stored changes). Returns True."""
        check_real("alpha", value, low=0.0)
        if float(value) != float(self.params.alpha):
            self.params = dataclasses.replace(self.params, alpha=float(value))
            self.rank_mass = rank_mass_prefix(self.capacity, float(value))
        return True

    @property
    def needs_td_fn(self) -> bool:
        """False: the rank draw needs no fresh |TD| of candidates."""
        return False

    def clear(self) -> None:
        """Forget every key (an emptied storage); the beta schedule keeps its count."""
        self.keys = np.zeros((1, self.capacity), dtype=np.float64)
        self.order = np.zeros((1, self.capacity), dtype=np.int64)
        self.count = np.zeros(1, dtype=np.int64)
        self.max_key = np.ones(1, dtype=np.float64)
        self._scratch = np.empty(self.capacity, dtype=np.int64)

    def __len__(self) -> int:
        return int(self.count[0])

    def add(self, slots: np.ndarray) -> None:
        """Slots int64 [N] were (over)written: they get the running maximum key and move to rank 1's side."""
        slots = _written_slots(slots, self.capacity)
        if slots.size == 0:
            return
        groups = np.zeros(slots.size, dtype=np.int64)
        if rank_add_kernel(self.keys, self.order, self.count, self.max_key, groups, slots, self._scratch) >= 0:
            raise RuntimeError("per_rank: the rank order no longer matches its keys")

    def update(self, slots: np.ndarray, td_errors: np.ndarray) -> int:
        """Keys of ``slots`` int64 [B] from ``|TD|`` ``td_errors`` [B]; returns how many were set.

        NaN, inf, negative values or slots outside the filled part raise ValueError before anything is written.
        """
        idx = np.ascontiguousarray(slots, dtype=np.int64).reshape(1, -1)
        td = np.ascontiguousarray(td_errors, dtype=np.float64).reshape(1, -1)
        if td.shape != idx.shape:
            raise ValueError(f"td_errors must have {idx.shape[1]} entries (one per slot), got {td.shape[1]}")
        code, info = rank_update_kernel(
            self.keys, self.order, self.count, self.max_key, _NO_META, False, idx, idx, td, self._scratch
        )
        if code == 1:
            check_td(td)
        if code == 2:
            raise ValueError(_unwritten(int(idx[0, info]), len(self)))
        if code == 3:
            raise RuntimeError("per_rank: the rank order no longer matches its keys")
        return int(info)

    def priorities(self, slots: np.ndarray) -> np.ndarray:
        """Stored keys (the ``|TD|`` the ranks sort) float64 [B] of ``slots``."""
        return self.keys[0, np.asarray(slots, dtype=np.int64)]

    def sample(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """``batch_size`` slots drawn with replacement, and their IS weights: int64 [B], float32 [B]."""
        b = _check_batch_size(batch_size)
        if self.count[0] == 0:
            raise ValueError("cannot sample from an empty buffer")
        self.beta = annealed_beta(self.params, self.samples) if self.beta_fixed is None else self.beta_fixed
        self.samples += 1
        u = np.empty((1, b), dtype=np.float64)
        self.rng.random(out=u[0])
        idx = np.empty((1, b), dtype=np.int64)
        rank = np.empty((1, b), dtype=np.int64)
        w = np.empty((1, b), dtype=np.float32)
        exponent = float(self.params.alpha) * self.beta
        rank_draw_kernel(self.rank_mass, self.order, self.count, u, exponent, self._norm, idx, rank, w)
        return idx[0], w[0]

    def state_dict(self) -> dict[str, Any]:
        """Plain, picklable state: keys, order, fill, running maximum, schedule and generator."""
        n = len(self)
        return {
            "capacity": self.capacity,
            "keys": self.keys[0].copy(),
            "order": self.order[0, :n].copy(),
            "count": n,
            "max_key": float(self.max_key[0]),
            "samples": int(self.samples),
            "beta": float(self.beta),
            "beta_fixed": self.beta_fixed,
            "alpha": float(self.params.alpha),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"state is for capacity {state['capacity']}, this sampler has {self.capacity}")
        self.clear()
        n = int(state["count"])
        self.keys[0] = np.asarray(state["keys"], dtype=np.float64)
        self.order[0, :n] = np.asarray(state["order"], dtype=np.int64)
        self.count[0] = n
        self.max_key[0] = float(state["max_key"])
        self.samples = int(state["samples"])
        self.beta = float(state["beta"])
        self.beta_fixed = None if state.get("beta_fixed") is None else float(state["beta_fixed"])
        if "alpha" in state:
            self.set_alpha(float(state["alpha"]))
        self.rng.bit_generator.state = state["rng"]

    def stats(self) -> dict[str, Any]:
        return {"samples": self.samples, "beta": self.beta, "max_key": float(self.max_key[0])}


class PERDPPIndexSampler(PERIndexSampler):
    """PER-DPP over slot indices: PER candidates, optional |TD| refresh, greedy-MAP selection, PER or inclusion weights.

    The rule of :class:`samplers.per_dpp.PERDPPSampler`, on the same uniforms: ``K = c * B``
    stratified PER draws, then ``K`` uniforms that shuffle the distinct candidates; with
    refresh="candidates" ``td_fn(candidates)`` (duplicates included) gives their fresh
    ``|TD|``, stored before the DPP stage; duplicates are dropped, the distinct candidates
    put in that random order, and greedy MAP keeps ``B`` of them on ``features_fn``'s
    features. A shortfall of distinct candidates and the weights follow ``weights``: with
    ``inclusion`` the rest of the batch is stage-one draws taken again and the weights are
    corrected by each slot's keep rate (counts per slot since it was written); with
    ``paper`` the rest is the highest-priority slots not drawn and the weights are PER's
    with the priorities the candidates were drawn with. With fewer than ``B`` filled slots
    the batch still has ``B`` rows, as a uniform replay buffer's would: every filled slot
    can be kept, and the shortfall rule fills the rest (``paper``: the top-priority slots
    not drawn run out, then stage-one draws are taken again, each with PER's weight). Cost:
    the PER draw, the refresh (the caller's forward pass on K), greedy MAP
    O(B^2 K + B K F).
    """

    def __init__(self, capacity: int, params: PERDPPParams, rng: np.random.Generator) -> None:
        super().__init__(capacity, params, rng)
        self.map_filled = 0
        self.shortfall_filled = 0
        self.refreshed = 0
        self._inclusion = params.weights == "inclusion"

    def clear(self) -> None:
        super().clear()
        self.cand_count = np.zeros((1, self.capacity), dtype=np.float64)  # the inclusion weights' counts
        self.kept_count = np.zeros((1, self.capacity), dtype=np.float64)

    @property
    def needs_td_fn(self) -> bool:
        """True when :meth:`sample` must be given ``td_fn`` (refresh="candidates")."""
        return self.params.refresh == "candidates"

    def state_dict(self) -> dict[str, Any]:
        """:meth:`PERIndexSampler.state_dict` with the counters and the inclusion weights' per-slot counts."""
        return {
            **super().state_dict(),
            "map_filled": self.map_filled,
            "shortfall_filled": self.shortfall_filled,
            "refreshed": self.refreshed,
            "cand_count": self.cand_count[0].copy(),
            "kept_count": self.kept_count[0].copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.map_filled = int(state.get("map_filled", 0))
        self.shortfall_filled = int(state.get("shortfall_filled", 0))
        self.refreshed = int(state.get("refreshed", 0))
        zeros = np.zeros(self.capacity)
        self.cand_count = np.asarray(state.get("cand_count", zeros), dtype=np.float64).reshape(1, -1).copy()
        self.kept_count = np.asarray(state.get("kept_count", zeros), dtype=np.float64).reshape(1, -1).copy()

    def add(self, slots: np.ndarray) -> None:
        super().add(slots)
        written = np.ascontiguousarray(slots, dtype=np.int64).reshape(-1)
        self.cand_count[0, written] = 0.0  # another transition: its counts restart
        self.kept_count[0, written] = 0.0

    def sample(
        self,
        batch_size: int,
        features_fn: FeaturesFn | None = None,  # type: ignore[override]
        td_fn: SlotTdFn | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``batch_size`` slots (distinct unless a shortfall repeats draws) and their IS weights: int64, float32 [B]."""
        b = _check_batch_size(batch_size)
        p = self.params
        if features_fn is None:
            raise ValueError("per_dpp needs features_fn (slots -> DPP features [K, F])")
        if self.needs_td_fn and td_fn is None:
            raise ValueError(
                "per_dpp with refresh='candidates' needs td_fn (the candidates' |TD|); pass one or use refresh='chosen'"
            )
        if self.size[0] == 0:
            raise ValueError("cannot sample from an empty buffer")
        beta = self._next_beta()
        k = p.candidate_multiple * b
        cand, drawn_prio, _ = self._draw(k, beta)
        shuffle_u = np.empty(k, dtype=np.float64)
        self.rng.random(out=shuffle_u)
        t = self.tree
        drawn_min = float(t.mins[0, 0])
        drawn_total = np.array([t.sums[0, 0]])
        if self._inclusion:
            cprob = np.empty((1, k), dtype=np.float64)
            _candidate_probability(t.sums, t.offsets, t.depth, cand.reshape(1, -1), cprob)
        if self.needs_td_fn:
            td = _fresh_td(td_fn, cand)
            self.update(cand, td)
            self.refreshed += td.size
        uniq, first = np.unique(cand, return_index=True)
        first = first.astype(np.int64)
        shuffle_pairs(uniq, first, uniq.shape[0], shuffle_u)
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
        positions = np.empty(b, dtype=np.int64)
        prio = np.empty(b, dtype=np.float64)
        chosen[:m] = uniq[pos]
        positions[:m] = first[pos]
        prio[:m] = drawn_prio[positions[:m]]
        if m < b:
            self.shortfall_filled += b - m
            if self._inclusion:  # stage-one draws again, at the positions the unused uniforms give
                positions[m:] = np.minimum((shuffle_u[m:b] * k).astype(np.int64), k - 1)
                chosen[m:] = cand[positions[m:]]
                prio[m:] = drawn_prio[positions[m:]]
            else:  # the highest-priority slots not drawn, then (fewer than B filled) stage-one draws again
                top = min(b - m, int(self.size[0]) - uniq.shape[0])
                if top:
                    extra = self._top_priority_excluding(uniq, top)
                    chosen[m : m + top] = extra
                    prio[m : m + top] = self.tree.leaves(0)[extra]
                if m + top < b:
                    again = np.minimum((shuffle_u[m + top : b] * k).astype(np.int64), k - 1)
                    chosen[m + top :] = cand[again]
                    prio[m + top :] = drawn_prio[again]
        p_min = min(drawn_min, float(prio.min())) if p.weight_norm == "buffer" else float(prio.min())
        if not self._inclusion:
            return chosen, power_of(prio / p_min, -beta, np.float32)
        weights = np.empty((1, b), dtype=np.float32)
        _inclusion_weights(
            chosen.reshape(1, -1),
            positions.reshape(1, -1),
            cprob,
            drawn_total,
            np.array([p_min]),
            k,
            beta,
            uniq.reshape(1, -1),
            np.array([uniq.shape[0]], dtype=np.int64),
            self.cand_count,
            self.kept_count,
            weights,
        )
        return chosen, weights[0]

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


class LaBERIndexSampler:
    """LaBER over slot indices: ``K = m * B`` uniform candidates, their fresh |TD|, ``B`` subsampled by it.

    The rule of :class:`samplers.laber.LaBERSampler`: ``K = candidate_multiple * B``
    slots drawn uniformly with replacement from the filled prefix
    (``rng.integers``); ``td_fn(candidates)`` (duplicates included) gives their
    ``|TD|``; :func:`samplers.laber.subsample` draws ``B`` of them with
    replacement in proportion to ``|TD| + eps`` (``B`` uniforms from ``rng``),
    with weights ``mean_j(p_j) / p_i`` (float32; they may exceed 1). No
    priorities are kept: :meth:`update` validates its arguments and ignores
    them. After a :meth:`sample`, ``candidate_rows`` int64 [B] are the batch's
    positions among the candidates given to ``td_fn``. Parameters:
    :class:`samplers.laber.LaBERParams`.

    Cost: add O(N), sample O(K) + the caller's pass over the K candidates + O(K + B log K).
    """

    #: LaBER cannot sample without the candidates' |TD|.
    needs_td_fn = True

    def __init__(self, capacity: int, params: LaBERParams, rng: np.random.Generator) -> None:
        self.capacity = _check_capacity(capacity)
        self.params = params
        self.rng = rng
        self.samples = 0
        self.candidate_rows: np.ndarray | None = None
        self.clear()

    def clear(self) -> None:
        """Forget the fill (an emptied storage)."""
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, slots: np.ndarray) -> None:
        """Slots int64 [N] were (over)written; the filled prefix grows to cover them."""
        slots = _written_slots(slots, self.capacity)
        if slots.size == 0:
            return
        self.size = max(self.size, int(slots.max()) + 1)

    def update(self, slots: np.ndarray, td_errors: np.ndarray) -> int:
        """Validates ``slots`` [B] and ``|TD|`` ``td_errors`` [B] as PER's update does; stores nothing, returns 0."""
        idx = np.ascontiguousarray(slots, dtype=np.int64).reshape(-1)
        td = np.ascontiguousarray(td_errors, dtype=np.float64).reshape(-1)
        if td.shape != idx.shape:
            raise ValueError(f"td_errors must have {idx.shape[0]} entries (one per slot), got {td.shape[0]}")
        check_td(td)
        if idx.size and (int(idx.min()) < 0 or int(idx.max()) >= self.size):
            bad = int(idx[(idx < 0) | (idx >= self.size)][0])
            raise ValueError(_unwritten(bad, self.size))
        return 0

    def sample(self, batch_size: int, td_fn: SlotTdFn | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``batch_size`` slots drawn with replacement, and their LaBER weights: int64 [B], float32 [B]."""
        b = _check_batch_size(batch_size)
        if td_fn is None:
            raise ValueError("laber needs td_fn (slots -> the candidates' |TD| [K]); pass td_fn to sample()")
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        cand = self.rng.integers(0, self.size, size=self.params.candidate_multiple * b)
        td = _fresh_td(td_fn, cand)
        slots, weights, self.candidate_rows = _laber_pick(self.rng, cand, td, self.params.eps, b)
        self.samples += 1
        return slots, weights

    def state_dict(self) -> dict[str, Any]:
        """Plain, picklable state: fill, sample count and generator."""
        return {
            "capacity": self.capacity,
            "size": self.size,
            "samples": self.samples,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"state is for capacity {state['capacity']}, this sampler has {self.capacity}")
        self.size = int(state["size"])
        self.samples = int(state["samples"])
        self.rng.bit_generator.state = state["rng"]

    def stats(self) -> dict[str, Any]:
        return {"samples": self.samples}


class PERLaBERIndexSampler(PERIndexSampler):
    """PER-LaBER over slot indices: PER candidates, their priorities refreshed, LaBER's subsample and weights.

    The rule of :class:`samplers.per_laber.PERLaBERSampler`: ``K = c * B``
    stratified PER draws (beta annealed per call, as :class:`PERIndexSampler`);
    ``td_fn(candidates)`` (duplicates included) gives their fresh ``|TD|``,
    stored as their priorities; :func:`samplers.laber.subsample` then draws
    ``B`` of the candidates with replacement in proportion to ``|TD| + eps``,
    with LaBER's weights ``mean_j(p_j) / p_i`` (float32; they may exceed 1;
    PER's stage-one weights are not used). ``candidate_rows`` as
    :class:`LaBERIndexSampler`. Parameters:
    :class:`samplers.per_laber.PERLaBERParams`.

    Cost: the PER draw O(K 8 log_8 C), the caller's pass over the K candidates,
    the refresh O(K 8 log_8 C), the subsample O(K + B log K).
    """

    #: PER-LaBER cannot sample without the candidates' |TD|.
    needs_td_fn = True

    def __init__(self, capacity: int, params: PERLaBERParams, rng: np.random.Generator) -> None:
        super().__init__(capacity, params, rng)
        self.refreshed = 0
        self.candidate_rows: np.ndarray | None = None

    def sample(  # type: ignore[override]
        self, batch_size: int, td_fn: SlotTdFn | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``batch_size`` slots drawn with replacement, and their LaBER weights: int64 [B], float32 [B]."""
        b = _check_batch_size(batch_size)
        if td_fn is None:
            raise ValueError("per_laber needs td_fn (slots -> the candidates' |TD| [K]); pass td_fn to sample()")
        if self.size[0] == 0:
            raise ValueError("cannot sample from an empty buffer")
        cand, _, _ = self._draw(self.params.candidate_multiple * b, self._next_beta())
        td = _fresh_td(td_fn, cand)
        self.update(cand, td)
        self.refreshed += td.size
        slots, weights, self.candidate_rows = _laber_pick(self.rng, cand, td, self.params.eps, b)
        return slots, weights

    def state_dict(self) -> dict[str, Any]:
        """:meth:`PERIndexSampler.state_dict` and the count of refreshed candidates."""
        return {**super().state_dict(), "refreshed": self.refreshed}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.refreshed = int(state["refreshed"])

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["refreshed"] = self.refreshed
        return out
