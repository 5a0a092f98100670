"""PER, PER-DPP, DPP, LaBER and PER-LaBER samplers for TorchRL replay buffers.

Drop-in ``sampler=`` for a ``TensorDictReplayBuffer``::

    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from perdpp.integrations.torchrl import PERDPPSampler

    sampler = PERDPPSampler(100_000, alpha=0.6, candidate_multiple=4, td_fn=candidate_td)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000), sampler=sampler, batch_size=32)
    batch = rb.sample()                  # carries "index" and "priority_weight"
    loss = loss_module(batch)            # DQNLoss writes batch["td_error"]
    rb.update_tensordict_priority(batch)

:class:`PERSampler`, :class:`PERDPPSampler` and :class:`PERLaBERSampler`
subclass TorchRL's ``PrioritizedSampler``, because TorchRL forwards priority updates
(``update_tensordict_priority``, ``update_priority``) only to such samplers;
they do not use its C++ segment trees: slots are chosen by the suite's
kernels (:mod:`perdpp.samplers.index_sampler`). As in TorchRL, the priority
given to an update is turned into ``(priority + eps) ** alpha``; pass
``|TD|`` (TorchRL's ``DQNLoss`` writes the squared TD error: take its square
root for the paper's rule). New and overwritten slots get the running
maximum priority.

PER-DPP's DPP stage reads its features from named keys of the stored
tensordict (``feature_keys``, each flattened and concatenated, then every
column standardised over the candidates, as :mod:`perdpp.samplers.features`
does); with one-hot actions the default keys give the paper's
``[obs, next_obs, reward, one-hot action]``; a storage of plain tensors (a
``LazyTensorStorage`` or a ``ListStorage`` of same-size tensors) gives each item,
flattened, as its features instead. The candidate refresh
(``refresh="candidates"``, the paper's order) calls ``td_fn(candidates)``
with the tensordict of the K candidates and expects their ``|TD|`` [K].
:class:`LaBERSampler` and :class:`PERLaBERSampler` score their K candidates
with the same ``td_fn`` and always need it; their ``priority_weight`` is
LaBER's ``mean(p) / p_i``, which may exceed 1 (nothing here clips it).
:class:`LaBERSampler`, like :class:`DPPSampler`, keeps no priorities.

Only 1-D storages (``LazyTensorStorage(N)``, ``LazyMemmapStorage(N)``) are
supported.
"""

from __future__ import annotations

import pickle
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase, is_tensor_collection
from torchrl.data.replay_buffers.samplers import PrioritizedSampler, Sampler
from torchrl.data.replay_buffers.storages import Storage

from perdpp.samplers import DPPIndexSampler, PERDPPIndexSampler, PERIndexSampler
from perdpp.samplers.features import standardise_rows
from perdpp.samplers.index_sampler import LaBERIndexSampler, PERLaBERIndexSampler, PERRankIndexSampler, SlotTdFn
from perdpp.samplers.registry import build_params

NestedKey = str | tuple[str, ...]
#: Candidates (a tensordict [K]) -> their |TD| under the current networks, [K].
TdFn = Callable[[TensorDictBase], torch.Tensor | np.ndarray]

DEFAULT_FEATURE_KEYS: tuple[NestedKey, ...] = ("observation", ("next", "observation"), ("next", "reward"), "action")


def _rng(seed: int | None) -> np.random.Generator:
    return np.random.default_rng(seed)


def _number(value: Any) -> Any:
    """A one-element tensor (what TorchRL's ``ParameterScheduler`` sets) as a Python number; anything else as is."""
    if isinstance(value, torch.Tensor) and value.numel() == 1 and value.dtype != torch.bool:
        return value.item()
    return value


def _as_slots(index: Any) -> np.ndarray:
    # A storage with ndim > 1 names an item by its coordinates: a tuple, or rows of a [N, ndim] tensor.
    if isinstance(index, tuple) or (getattr(index, "ndim", 1) >= 2 and index.shape[-1] > 1):
        shape = "a tuple" if isinstance(index, tuple) else f"shape {tuple(index.shape)}"
        raise ValueError(
            f"these samplers support 1-D storages only (e.g. LazyTensorStorage(N)), got a multi-dimensional index "
            f"({shape}) from a storage with ndim > 1"
        )
    if isinstance(index, torch.Tensor):
        return index.detach().to("cpu", torch.int64).numpy().reshape(-1)
    return np.asarray(index, dtype=np.int64).reshape(-1)


def _written(index: Any) -> np.ndarray:
    """The slots of an ``add``/``extend``/``mark_update`` call; index -1 (an item a writer did not keep, as
    ``TensorDictMaxValueWriter`` marks it) is dropped."""
    slots = _as_slots(index)
    return slots[slots >= 0] if slots.size and slots.min() < 0 else slots


class EmptyStorageError(RuntimeError, ValueError):
    """Sampling an empty storage: TorchRL's own samplers raise ``RuntimeError`` (this message), the suite's a
    ``ValueError``; this is both."""


def _begin_sample(sampler: Any, storage: Storage) -> None:
    """What every ``sample`` does first: a 1-D storage that holds something; slots it holds that the sampler
    never saw get the running maximum; and, when the replay buffer was given a ``generator`` (TorchRL sets
    it as the sampler's ``_rng``), the sampler's draws follow it: its numpy generator is seeded from one draw
    of that generator per call."""
    _check_storage(type(sampler).__name__, storage)
    if len(storage) == 0:
        raise EmptyStorageError(_EMPTY_STORAGE)
    sync = getattr(sampler, "_sync", None)
    if sync is not None:
        sync(storage)
    gen = getattr(sampler, "_rng", None)
    if isinstance(gen, torch.Generator):
        seed = int(torch.randint(0, 2**62, (1,), generator=gen, device=gen.device).item())
        sampler.index.rng = np.random.default_rng(seed)


#: TorchRL's reductions of a priority per step of a stored trajectory to one per item (its buffers read
#: ``sampler.reduction``).
_REDUCTIONS = ("max", "min", "mean", "median", "sum")

#: TorchRL's message for sampling an empty storage.
_EMPTY_STORAGE = "Cannot sample from an empty storage (an empty buffer)."


def _check_storage(owner: str, storage: Storage) -> None:
    if getattr(storage, "ndim", 1) != 1:
        raise ValueError(f"{owner} supports 1-D storages only (e.g. LazyTensorStorage(N)), got ndim={storage.ndim}")


def _slot_priorities(index: Any, priority: Any) -> tuple[np.ndarray, np.ndarray]:
    """Slots int64 [B] and float64 values [B] of an ``update_priority`` call (a scalar is broadcast; index -1
    is dropped)."""
    slots = _as_slots(index)
    prio = torch.as_tensor(priority).detach().to("cpu", torch.float64).reshape(-1).numpy()
    if prio.shape[0] == 1 and slots.shape[0] != 1:
        prio = np.broadcast_to(prio, slots.shape)
    if prio.shape != slots.shape:
        raise ValueError(f"priority must be a number or one value per index ({slots.shape[0]}), got {prio.shape[0]}")
    keep = slots >= 0
    if not keep.all():
        slots, prio = slots[keep], prio[keep]
    return slots, prio


def _slot_td_fn(storage: Storage, fn: TdFn) -> SlotTdFn:
    """``fn`` on slots: the stored tensordict of the slots [K] in, |TD| float64 [K] out."""

    def slot_td(slots: np.ndarray) -> np.ndarray:
        td = fn(storage.get(torch.from_numpy(slots)))
        if isinstance(td, torch.Tensor):
            td = td.detach().to("cpu", torch.float64).numpy()
        return np.asarray(td, dtype=np.float64).reshape(-1)

    return slot_td


def storage_features(storage: Storage, slots: np.ndarray, keys: Sequence[NestedKey]) -> np.ndarray:
    """Standardised DPP features float64 [K, F] of ``slots``: ``keys`` of the stored tensordicts (or
    tensorclasses), flattened; for a storage of plain tensors, each stored item flattened.

    Each column is centred and scaled over the K rows (a constant column becomes 0).
    """
    data = storage.get(torch.from_numpy(slots))
    if isinstance(data, list) and data and all(is_tensor_collection(item) for item in data):
        data = torch.stack(data)  # a ListStorage of tensordicts gives its items as a list
    elif isinstance(data, list) and data and all(isinstance(item, torch.Tensor) for item in data):
        if len({item.numel() for item in data}) == 1:  # a ListStorage of tensors of one size
            data = torch.stack([item.reshape(-1) for item in data])
    k = slots.shape[0]
    if isinstance(data, torch.Tensor):  # a storage of plain tensors: each item, flattened, is its features
        xt = np.ascontiguousarray(data.detach().to("cpu", torch.float64).reshape(k, -1).numpy().T)
        standardise_rows(xt)
        return np.ascontiguousarray(xt.T)
    if is_tensor_collection(data) and not isinstance(data, TensorDictBase):
        data = data.to_tensordict()  # a tensorclass
    if not isinstance(data, TensorDictBase):
        raise ValueError(
            f"the DPP features are named keys of stored tensordicts (or the items of a tensor storage), but this "
            f"storage holds {type(data).__name__} items: store tensors or tensordicts"
        )
    cols = []
    for key in keys:
        value = data.get(key, None)
        if value is None:
            raise ValueError(
                f"feature key {key!r} is not in the stored tensordict; keys: "
                f"{sorted(map(str, data.keys(include_nested=True, leaves_only=True)))}"
            )
        cols.append(value.detach().to("cpu", torch.float64).reshape(k, -1))
    xt = np.ascontiguousarray(torch.cat(cols, dim=1).numpy().T)
    standardise_rows(xt)
    return np.ascontiguousarray(xt.T)


_STATE_FILE = "sampler_state.pkl"


def _dump_state(state: dict[str, Any], path: str | Path) -> None:
    """Write a sampler's ``state_dict`` into folder ``path`` (TorchRL's ``dumps``)."""
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / _STATE_FILE, "wb") as f:
        pickle.dump(state, f)


def _load_state(path: str | Path) -> dict[str, Any]:
    """The ``state_dict`` that :func:`_dump_state` wrote into folder ``path``."""
    with open(Path(path) / _STATE_FILE, "rb") as f:
        return pickle.load(f)


class _IndexState:
    """State of a sampler whose rule lives in ``self.index`` (an index sampler) and whose name is ``self.rule``:
    emptied, saved and restored through the index; ``td_fn``, a closure over the learner, is not pickled."""

    rule: str
    index: Any

    def _empty(self) -> None:
        self.index.clear()

    def _written(self, index: Any) -> np.ndarray:
        """The slots a write names (index -1 dropped), refused in one line when the storage is larger than
        this sampler: TorchRL's own trees, rounded up to a power of two, may take such a slot silently."""
        slots = _written(index)
        if slots.size and int(slots.max()) >= self._max_capacity:
            raise ValueError(
                f"{type(self).__name__}(max_capacity={self._max_capacity}) was given slot {int(slots.max())}: the "
                "storage holds more items than the sampler; build the sampler with the storage's size "
                "(max_capacity=storage.max_size)"
            )
        return slots

    def state_dict(self) -> dict[str, Any]:
        return {"rule": self.rule, "index": self.index.state_dict()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if state_dict.get("rule") != self.rule:
            raise ValueError(f"state is of a {state_dict.get('rule')!r} sampler, this one is {self.rule!r}")
        self.index.load_state_dict(state_dict["index"])
        self.params = getattr(self.index, "params", getattr(self, "params", None))  # an alpha set before saving

    def dumps(self, path: str | Path) -> None:
        _dump_state(self.state_dict(), path)

    def loads(self, path: str | Path) -> None:
        self.load_state_dict(_load_state(path))

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()  # type: ignore[misc]
        state.pop("td_fn", None)  # set it again after unpickling
        return state


class PERSampler(_IndexState, PrioritizedSampler):
    """Proportional PER (Schaul et al. 2016) for TorchRL on the suite's sum-tree kernels.

    Args:
        max_capacity: slots of the storage.
        alpha, beta0, beta_steps, eps, weight_norm: as :class:`perdpp.samplers.per.PERParams`
            (beta anneals from ``beta0`` to 1 over ``beta_steps`` samples).
        beta: one fixed IS exponent instead of the annealed one, as TorchRL's ``PrioritizedSampler`` takes it.
        reduction: how TorchRL's buffers reduce a priority per step of a stored trajectory to one per item
            (``max``, ``min``, ``mean``, ``median`` or ``sum``; they read ``sampler.reduction``).
        device: ``None`` or the CPU, where these samplers run.
        seed: seed of the sampler's own generator.

    ``sample`` returns the slots and ``{"priority_weight": w}``, float32 IS weights in (0, 1].
    ``alpha`` and ``beta`` can be set (TorchRL's ``ParameterScheduler`` anneals them); the
    replay buffer's ``generator`` drives the draws when given; items a writer did not keep
    (index -1) are skipped; an empty storage raises TorchRL's ``RuntimeError`` (also a
    ``ValueError``). ``max_priority_within_buffer=True`` is refused (see ``__init__``).
    """

    rule = "per"

    # PrioritizedSampler.__init__ is not called: it builds TorchRL's C++ segment
    # trees (whose extension may not load); these samplers keep their own.
    def __init__(
        self,
        max_capacity: int,
        *,
        seed: int | None = None,
        beta: float | None = None,
        reduction: str = "max",
        device: Any = None,
        **params: Any,
    ) -> None:
        if beta is not None and ({"beta0", "beta_steps"} & set(params)):
            raise ValueError(
                f"{type(self).__name__}: give beta (one fixed IS exponent, as TorchRL's PrioritizedSampler) or "
                "beta0/beta_steps (annealed from beta0 to 1), not both"
            )
        if reduction not in _REDUCTIONS:
            raise ValueError(
                f"{type(self).__name__}: reduction {reduction!r} is not one of {', '.join(_REDUCTIONS)} "
                "(how a priority per step of a stored trajectory becomes one per item)"
            )
        if device is not None and torch.device(device).type != "cpu":
            raise ValueError(f"{type(self).__name__}: device {str(device)!r}: these samplers run on the CPU only")
        if params.pop("max_priority_within_buffer", False):
            raise ValueError(
                f"{type(self).__name__}: max_priority_within_buffer=True is not supported: new data gets the running "
                "maximum priority (Schaul et al.'s rule); the maximum over the items held now would need a max tree "
                "beside the sum and min trees, which these samplers do not keep"
            )
        self._max_capacity = int(max_capacity)
        self.params = build_params(self.rule, {k: _number(v) for k, v in params.items()})
        self.index = self._make_index(_rng(seed))
        if beta is not None:
            self.beta = beta
        self.reduction = reduction
        self.dtype = torch.float
        self._max_priority_within_buffer = False
        self._device = None

    def _make_index(self, rng: np.random.Generator) -> PERIndexSampler:
        return PERIndexSampler(self._max_capacity, self.params, rng)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(max_capacity={self._max_capacity}, {self.params})"

    @property
    def device(self) -> torch.device:
        return torch.device("cpu")

    @property
    def alpha(self) -> float:
        return float(self.params.alpha)

    @alpha.setter
    def alpha(self, value: float) -> None:
        """As TorchRL's: the stored priorities follow the new exponent at once (from alpha 0 they cannot, and
        keep their value until updated, with a warning), so ``ParameterScheduler`` can anneal it."""
        value = _number(value)
        if not self.index.set_alpha(value) and len(self.index):
            warnings.warn(
                f"{type(self).__name__}: alpha moved away from 0 (to {value}); the stored priorities (all equal at "
                "alpha 0) keep their value until they are next updated",
                stacklevel=2,
            )
        self.params = self.index.params

    @property
    def beta(self) -> float:
        """The IS exponent of the last sample (annealed from beta0 to 1)."""
        return float(self.index.beta)

    @beta.setter
    def beta(self, value: float) -> None:
        """A value set here (by ``ParameterScheduler``, say) is used by every later draw in place of the
        sampler's own beta0 -> 1 schedule."""
        self.index.set_beta(_number(value))

    @property
    def default_priority(self) -> float:
        """The raw priority whose ``(p + eps) ** alpha`` is the running maximum (new data's priority)."""
        return self.index.raw_max()

    def _maybe_init_from_storage(self, storage: Storage | None) -> None:
        pass

    def _sync(self, storage: Storage | None) -> None:
        # Slots the storage holds but this sampler never saw (a buffer built on
        # filled storage) get the running maximum, like new data.
        if storage is not None:
            n = len(storage)
            if n > len(self.index):
                self.index.add(self._written(np.arange(len(self.index), n, dtype=np.int64)))

    # writes ------------------------------------------------------------------------

    def add(self, index: int | torch.Tensor) -> None:
        self.index.add(self._written(index))

    def extend(self, index: torch.Tensor | tuple) -> None:
        self.index.add(self._written(index))

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        self.index.add(self._written(index))

    @torch.no_grad()
    def update_priority(
        self, index: int | torch.Tensor, priority: float | torch.Tensor, *, storage: Storage | None = None
    ) -> None:
        """Priorities of ``index`` from ``priority`` (|TD|, scalar or one per index); index -1 is skipped."""
        if storage is not None:
            _begin_sample(self, storage)
        slots, prio = _slot_priorities(index, priority)
        if slots.size:
            self.index.update(slots, prio)

    # sampling ----------------------------------------------------------------------

    def _sampleable_count(self, storage: Storage, batch_size: int) -> int:
        return len(storage)

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        _begin_sample(self, storage)
        slots, weights = self.index.sample(batch_size)
        return torch.from_numpy(slots), {"priority_weight": torch.from_numpy(weights)}


class PERRankSampler(PERSampler):
    """TorchRL sampler with rank-based PER (Schaul et al. 2016) over its own exact rank order.

    ``P(i) ~ rank(i)^-alpha`` over the slots sorted by stored ``|TD|`` (``update_priority``
    stores ``|TD|``; new data gets the running maximum), stratified draws,
    ``priority_weight`` ``(rank / N)^(alpha beta)`` (float32, in (0, 1]). Parameters:
    :class:`perdpp.samplers.per_rank.PERRankParams` (no ``eps``: a rank does not depend on
    the scale of ``|TD|``) and ``seed``.
    """

    rule = "per_rank"

    def _make_index(self, rng: np.random.Generator) -> PERRankIndexSampler:  # type: ignore[override]
        return PERRankIndexSampler(self._max_capacity, self.params, rng)

    @property
    def default_priority(self) -> float:
        """The |TD| key new data gets: the running maximum."""
        return float(self.index.max_key[0])


class PERDPPSampler(PERSampler):
    """PER-DPP (the seed paper's section 3.1) for TorchRL: PER candidates, |TD| refresh, greedy DPP MAP.

    Args:
        max_capacity: slots of the storage.
        alpha, beta0, beta_steps, eps, weight_norm, candidate_multiple, refresh, kernel, bandwidth, map_eps: as
            :class:`perdpp.samplers.per_dpp.PERDPPParams`.
        feature_keys: stored keys whose values (flattened) are the DPP features.
        td_fn: ``candidates tensordict [K] -> |TD| [K]``; required with
            refresh="candidates" (the default), set here or with :meth:`set_td_fn`.
        seed: seed of the sampler's own generator.

    Each batch holds ``B`` distinct slots; weights are the PER weights of the
    candidates' draw. Requires at least ``B`` stored transitions.
    """

    rule = "per_dpp"

    def __init__(
        self,
        max_capacity: int,
        *,
        feature_keys: Sequence[NestedKey] = DEFAULT_FEATURE_KEYS,
        td_fn: TdFn | None = None,
        seed: int | None = None,
        **params: Any,
    ) -> None:
        super().__init__(max_capacity, seed=seed, **params)
        self.feature_keys = tuple(feature_keys)
        self.td_fn = td_fn

    def _make_index(self, rng: np.random.Generator) -> PERDPPIndexSampler:
        return PERDPPIndexSampler(self._max_capacity, self.params, rng)

    def set_td_fn(self, td_fn: TdFn | None) -> None:
        """The candidates' |TD| function for refresh="candidates"."""
        self.td_fn = td_fn

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        _begin_sample(self, storage)
        slot_td = None
        if self.index.needs_td_fn:
            fn = getattr(self, "td_fn", None)
            if fn is None:
                raise ValueError(
                    "PERDPPSampler with refresh='candidates' needs td_fn (candidates tensordict -> "
                    "|TD| [K]): pass td_fn=... or call set_td_fn(fn), or use refresh='chosen'"
                )
            slot_td = _slot_td_fn(storage, fn)

        slots, weights = self.index.sample(
            batch_size, lambda s: storage_features(storage, s, self.feature_keys), slot_td
        )
        return torch.from_numpy(slots), {"priority_weight": torch.from_numpy(weights)}


def _candidate_td_fn(sampler: Any, storage: Storage) -> SlotTdFn:
    """The LaBER samplers' slot TD function from their ``td_fn``; one-line ValueError when it is unset."""
    fn = getattr(sampler, "td_fn", None)
    if fn is None:
        raise ValueError(
            f"{type(sampler).__name__} needs td_fn (candidates tensordict -> |TD| [K]) to score its candidates: "
            "pass td_fn=... or call set_td_fn(fn)"
        )
    return _slot_td_fn(storage, fn)


class PERLaBERSampler(PERSampler):
    """PER-LaBER (Lahire, Geist and Rachelson 2022) for TorchRL: PER candidates, |TD| refresh, LaBER's subsample.

    Args:
        max_capacity: slots of the storage.
        alpha, beta0, beta_steps, eps, weight_norm, candidate_multiple: as
            :class:`perdpp.samplers.per_laber.PERLaBERParams`.
        td_fn: ``candidates tensordict [K] -> |TD| [K]``; required, set here or with :meth:`set_td_fn`.
        seed: seed of the sampler's own generator.

    ``K = candidate_multiple * B`` stratified PER draws, their fresh ``|TD|``
    stored as their priorities, then ``B`` of them drawn with replacement in
    proportion to ``|TD| + eps``. ``priority_weight`` is LaBER's
    ``mean(p) / p_i`` (float32, may exceed 1); PER's weights are not used.
    Priority updates after learning are PER's.
    """

    rule = "per_laber"

    def __init__(self, max_capacity: int, *, td_fn: TdFn | None = None, seed: int | None = None, **params: Any) -> None:
        super().__init__(max_capacity, seed=seed, **params)
        self.td_fn = td_fn

    def _make_index(self, rng: np.random.Generator) -> PERLaBERIndexSampler:  # type: ignore[override]
        return PERLaBERIndexSampler(self._max_capacity, self.params, rng)

    def set_td_fn(self, td_fn: TdFn | None) -> None:
        """The candidates' |TD| function."""
        self.td_fn = td_fn

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        _begin_sample(self, storage)
        slots, weights = self.index.sample(batch_size, _candidate_td_fn(self, storage))
        return torch.from_numpy(slots), {"priority_weight": torch.from_numpy(weights)}


class LaBERSampler(_IndexState, Sampler):
    """LaBER (Lahire, Geist and Rachelson 2022) for TorchRL: uniform candidates, their |TD|, LaBER's subsample.

    Args:
        max_capacity: slots of the storage.
        candidate_multiple, eps: as :class:`perdpp.samplers.laber.LaBERParams`.
        td_fn: ``candidates tensordict [K] -> |TD| [K]``; required, set here or with :meth:`set_td_fn`.
        seed: seed of the sampler's own generator.

    ``K = candidate_multiple * B`` slots drawn uniformly with replacement,
    their ``|TD|`` from ``td_fn``, then ``B`` of them drawn with replacement in
    proportion to ``|TD| + eps``; ``priority_weight`` is ``mean(p) / p_i``
    (float32, may exceed 1). No priorities are kept: TorchRL's
    ``update_tensordict_priority`` does not call a sampler that is not a
    ``PrioritizedSampler``, and :meth:`update_priority` validates its
    arguments and ignores them.
    """

    rule = "laber"
    requires_shared_state = True

    def __init__(self, max_capacity: int, *, td_fn: TdFn | None = None, seed: int | None = None, **params: Any) -> None:
        self._max_capacity = int(max_capacity)
        self.params = build_params(self.rule, params)
        self.index = LaBERIndexSampler(self._max_capacity, self.params, _rng(seed))
        self.td_fn = td_fn

    def __repr__(self) -> str:
        return f"LaBERSampler(max_capacity={self._max_capacity}, {self.params})"

    def set_td_fn(self, td_fn: TdFn | None) -> None:
        """The candidates' |TD| function."""
        self.td_fn = td_fn

    def _sync(self, storage: Storage | None) -> None:
        # Slots the storage holds but this sampler never saw (a buffer built on filled storage).
        if storage is not None:
            n = len(storage)
            if n > len(self.index):
                self.index.add(self._written(np.arange(len(self.index), n, dtype=np.int64)))

    def add(self, index: int | torch.Tensor) -> None:
        self.index.add(self._written(index))

    def extend(self, index: torch.Tensor | tuple) -> None:
        self.index.add(self._written(index))

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        self.index.add(self._written(index))

    @torch.no_grad()
    def update_priority(
        self, index: int | torch.Tensor, priority: float | torch.Tensor, *, storage: Storage | None = None
    ) -> None:
        """Validates ``index`` and ``priority`` (|TD|) as :meth:`PERSampler.update_priority` does; stores nothing."""
        self._sync(storage)
        slots, prio = _slot_priorities(index, priority)
        self.index.update(slots, prio)

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        _begin_sample(self, storage)
        slots, weights = self.index.sample(batch_size, _candidate_td_fn(self, storage))
        return torch.from_numpy(slots), {"priority_weight": torch.from_numpy(weights)}


class DPPSampler(Sampler):
    """DPP replay for TorchRL: ``K = candidate_multiple * B`` distinct uniform candidates, greedy MAP keeps B.

    No priorities (``priority_weight`` is all 1). Args: ``candidate_multiple``,
    ``bandwidth``, ``map_eps`` as :class:`perdpp.samplers.dpp.DPPParams`;
    ``feature_keys`` and ``seed`` as :class:`PERDPPSampler`.
    """

    requires_shared_state = True

    def __init__(
        self, *, feature_keys: Sequence[NestedKey] = DEFAULT_FEATURE_KEYS, seed: int | None = None, **params: Any
    ) -> None:
        self.params = build_params("dpp", params)
        self.index = DPPIndexSampler(self.params, _rng(seed))
        self.feature_keys = tuple(feature_keys)

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        _begin_sample(self, storage)
        slots, weights = self.index.sample(
            batch_size, len(storage), lambda s: storage_features(storage, s, self.feature_keys)
        )
        return torch.from_numpy(slots), {"priority_weight": torch.from_numpy(weights)}

    def _empty(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {"rule": "dpp", "index": self.index.state_dict()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.index.load_state_dict(state_dict["index"])

    def dumps(self, path: str | Path) -> None:
        _dump_state(self.state_dict(), path)

    def loads(self, path: str | Path) -> None:
        self.load_state_dict(_load_state(path))

    def __repr__(self) -> str:
        return f"DPPSampler({self.params})"


__all__ = [
    "DEFAULT_FEATURE_KEYS",
    "DPPSampler",
    "LaBERSampler",
    "PERDPPSampler",
    "PERLaBERSampler",
    "PERRankSampler",
    "PERSampler",
    "storage_features",
]
