"""One small interface over every path that implements the PER contract, for the shared property suite.

A *path* is a prioritised rule (``per``, ``per_rank``, ``per_laber``, ``per_dpp``) behind one of
three front ends: the suite's own buffer (``samplers.make``, flavour ``native``), the
Stable-Baselines3 buffers of :mod:`perdpp.integrations.sb3` (``sb3``) and the TorchRL samplers of
:mod:`perdpp.integrations.torchrl` inside a real ``TensorDictReplayBuffer`` over a
``LazyTensorStorage`` (``torchrl``). Every path offers the same five operations:

* :meth:`Path.add` ``n`` items (item ``t`` goes to slot ``t mod capacity`` on every path);
* :meth:`Path.sample` ``b``: the slots and the IS weights, as numpy arrays;
* :meth:`Path.update` priorities of slots from ``|TD|`` values, through the front end's own API;
* :meth:`Path.priorities`: what the rule stores per filled slot (``per``-like rules: the priority
  ``(|td| + eps) ** alpha``; ``per_rank``: the ``|TD|`` key its ranks sort);
* :meth:`Path.state`: copies of every array the rule keeps, to compare before and after a call.

The candidate rules (``per_laber``, ``per_dpp``) score their candidates with a TD function; on
every path it returns :attr:`Path.td_table` at the candidates' slots and records them in
:attr:`Path.candidates` (one array per ``sample`` call): those are the rule's stage-one draws.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

from perdpp import samplers

RULES = ("per", "per_rank", "per_laber", "per_dpp")
FLAVOURS = ("native", "sb3", "torchrl")
#: Rules that refresh their candidates' priorities with a TD function during ``sample``.
CANDIDATE_RULES = ("per_laber", "per_dpp")
D = 3  # observation size
A = 4  # actions

#: The attributes of a rule (suite sampler or index sampler) that hold its state.
_STATE_ATTRS = ("keys", "order", "count", "max_key", "max_prio", "size", "cand_count", "kept_count")


def rule_params(rule: str, **params: Any) -> dict[str, Any]:
    """``params`` less the keys ``rule`` does not have (``per_rank`` has no ``eps``, only the candidate rules have
    ``candidate_multiple``, only ``per_dpp`` has ``weights``)."""
    known = samplers.param_defaults(rule)
    return {k: v for k, v in params.items() if k in known}


def items(start: int, n: int) -> tuple[np.ndarray, ...]:
    """Items ``start .. start + n - 1``: obs, next_obs float32 [n, D], action int64 [n], reward float32 [n].

    A fixed function of the item number, so every path stores the same data.
    """
    t = np.arange(start, start + n, dtype=np.float64)
    obs = np.stack([np.sin(0.7 * t), np.cos(1.3 * t), (t % 11) / 11.0], axis=1).astype(np.float32)
    nobs = (obs + np.float32(0.25)).astype(np.float32)
    act = (np.arange(start, start + n) % A).astype(np.int64)
    rew = (((np.arange(start, start + n) * 7) % 13) / 13.0 - 0.5).astype(np.float32)
    return obs, nobs, act, rew


def snapshot(rule_obj: Any) -> dict[str, np.ndarray]:
    """Copies of the state arrays of a suite sampler or index sampler (its trees included)."""
    out = {}
    for name in _STATE_ATTRS:
        value = getattr(rule_obj, name, None)
        if isinstance(value, np.ndarray):
            out[name] = value.copy()
    tree = getattr(rule_obj, "tree", None)
    if tree is not None:
        out["tree.sums"] = tree.sums.copy()
        out["tree.mins"] = tree.mins.copy()
    return out


class Path:
    """One rule behind one front end (see the module docstring)."""

    def __init__(self, rule: str, flavour: str, capacity: int, seed: int = 0, **params: Any) -> None:
        self.rule = rule
        self.flavour = flavour
        self.capacity = capacity
        self.params = rule_params(rule, **params)
        self.written = 0
        self.td_table = np.full(capacity, 0.5, dtype=np.float64)
        self.candidates: list[np.ndarray] = []
        getattr(self, f"_build_{flavour}")(seed)

    def __repr__(self) -> str:
        return f"Path({self.rule}/{self.flavour}, capacity={self.capacity}, size={len(self)})"

    def _candidate_td(self, slots: np.ndarray) -> np.ndarray:
        slots = np.asarray(slots, dtype=np.int64).reshape(-1)
        self.candidates.append(slots.copy())
        return self.td_table[slots].copy()

    # construction ----------------------------------------------------------------

    def _build_native(self, seed: int) -> None:
        self.buf = samplers.make(self.rule, self.capacity, D, seed=seed, num_actions=A, **self.params)
        self.rule_obj = self.buf.sampler

    def _build_sb3(self, seed: int) -> None:
        pytest.importorskip("stable_baselines3")
        from gymnasium import spaces

        from perdpp.integrations import sb3

        cls = {
            "per": sb3.PERReplayBuffer,
            "per_rank": sb3.PERRankReplayBuffer,
            "per_laber": sb3.PERLaBERReplayBuffer,
            "per_dpp": sb3.PERDPPReplayBuffer,
        }[self.rule]
        obs_space = spaces.Box(-np.inf, np.inf, shape=(D,), dtype=np.float32)
        self.buf = cls(self.capacity, obs_space, spaces.Discrete(A), device="cpu", seed=seed, **self.params)
        self.buf.set_td_fn(lambda s: self._candidate_td(s.indices))
        self.rule_obj = self.buf.index_sampler

    def _build_torchrl(self, seed: int) -> None:
        pytest.importorskip("torchrl")
        from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

        from perdpp.integrations import torchrl as trl

        cls = {
            "per": trl.PERSampler,
            "per_rank": trl.PERRankSampler,
            "per_laber": trl.PERLaBERSampler,
            "per_dpp": trl.PERDPPSampler,
        }[self.rule]
        extra = {"td_fn": lambda td: self._candidate_td(td["slot"].numpy())} if self.rule in CANDIDATE_RULES else {}
        self.sampler = cls(self.capacity, seed=seed, **extra, **self.params)
        self.buf = TensorDictReplayBuffer(storage=LazyTensorStorage(self.capacity), sampler=self.sampler)
        self.rule_obj = self.sampler.index

    # the five operations ---------------------------------------------------------

    def __len__(self) -> int:
        return min(self.written, self.capacity)

    def add(self, n: int) -> np.ndarray:
        """Add ``n`` items; returns the slots they went to (int64 [n])."""
        obs, nobs, act, rew = items(self.written, n)
        slots = np.arange(self.written, self.written + n, dtype=np.int64) % self.capacity
        if self.flavour == "native":
            self.buf.add(obs, act, rew, nobs, np.zeros(n, bool))
        elif self.flavour == "sb3":
            for t in range(n):  # one SB3 step per item (n_envs = 1): slot = SB3's position
                self.buf.add(obs[t : t + 1], nobs[t : t + 1], act[t : t + 1, None], rew[t : t + 1], np.zeros(1), [{}])
        else:
            import torch
            from tensordict import TensorDict

            data = TensorDict(
                {
                    "observation": torch.from_numpy(obs),
                    "action": torch.nn.functional.one_hot(torch.from_numpy(act), A),
                    "slot": torch.from_numpy(slots),
                    "next": {
                        "observation": torch.from_numpy(nobs),
                        "reward": torch.from_numpy(rew).reshape(n, 1),
                        "done": torch.zeros(n, 1, dtype=torch.bool),
                        "terminated": torch.zeros(n, 1, dtype=torch.bool),
                    },
                },
                batch_size=[n],
            )
            self.buf.extend(data)
        self.written += n
        return slots

    def sample(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """``b`` draws: slots int64 [b] and IS weights [b] (the dtype the front end gives)."""
        if self.flavour == "native":
            batch = self.buf.sample(b, td_fn=lambda cand: self._candidate_td(cand.indices))
            return batch.indices.copy(), batch.weights.copy()
        if self.flavour == "sb3":
            with warnings.catch_warnings():  # many samples without an update: the buffer warns, rightly
                warnings.filterwarnings("ignore", message=".*without update_priorities")
                s = self.buf.sample(b)
            return s.indices.copy(), s.weights.numpy().reshape(-1).copy()
        batch = self.buf.sample(b)
        return batch["index"].numpy().copy(), batch["priority_weight"].numpy().copy()

    def update(self, slots: np.ndarray, td: np.ndarray) -> None:
        """Priorities of ``slots`` from ``|TD|`` ``td`` through the front end's own update API."""
        slots = np.asarray(slots, dtype=np.int64)
        td = np.asarray(td, dtype=np.float64)
        if self.flavour == "native":
            self.buf.update_priorities(slots, td)
        elif self.flavour == "sb3":
            self.buf.update_priorities(slots, td)
        else:
            import torch

            self.buf.update_priority(torch.from_numpy(slots), torch.from_numpy(td))

    def priorities(self) -> np.ndarray:
        """float64 [len]: the stored priority (``per_rank``: the stored ``|TD|`` key) of every filled slot."""
        n = len(self)
        obj = self.rule_obj
        if self.flavour != "native":
            return np.asarray(obj.priorities(np.arange(n)), dtype=np.float64).copy()
        if self.rule == "per_rank":
            return obj.keys[0, :n].copy()
        return obj.tree.leaves(0)[:n].copy()

    def state(self) -> dict[str, np.ndarray]:
        """Copies of every array the rule keeps."""
        return snapshot(self.rule_obj)

    @property
    def tree(self):
        """The rule's sum tree (None for ``per_rank``)."""
        return getattr(self.rule_obj, "tree", None)

    @property
    def max_priority(self) -> float:
        """The running maximum new items get (``per_rank``: the running maximum key)."""
        obj = self.rule_obj
        return float((obj.max_key if self.rule == "per_rank" else obj.max_prio)[0])

    def rank_order(self) -> np.ndarray:
        """``per_rank``: the slots by rank, as the rule keeps them."""
        obj = self.rule_obj
        return obj.order[0, : int(obj.count[0])].copy()


def expected_priority(rule: str, td: np.ndarray, alpha: float, eps: float) -> np.ndarray:
    """What the rule stores for ``|TD|`` ``td``: ``(td + eps) ** alpha``, or ``td`` itself for ``per_rank``."""
    td = np.asarray(td, dtype=np.float64)
    return td.copy() if rule == "per_rank" else (td + eps) ** alpha


def expected_probability(rule: str, td: np.ndarray, alpha: float, eps: float) -> np.ndarray:
    """``P(i)`` over items with ``|TD|`` ``td`` (slot order): ``p_i / sum p`` with ``p = (td + eps) ** alpha``, or
    for ``per_rank`` ``rank(i) ** -alpha / sum``, ranks by ``td`` descending, ties by ascending slot."""
    td = np.asarray(td, dtype=np.float64)
    if rule == "per_rank":
        order = np.lexsort((np.arange(td.size), -td))
        rank = np.empty(td.size, dtype=np.float64)
        rank[order] = np.arange(1, td.size + 1)
        p = rank**-alpha
    else:
        p = (td + eps) ** alpha
    return p / p.sum()
