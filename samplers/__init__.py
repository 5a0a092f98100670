"""Replay samplers for experience-replay research: uniform, PER (proportional and rank-based), LaBER, DPP, PER-DPP.

Quick use::

    from perdpp import samplers
    buf = samplers.make("per_dpp", capacity=100_000, obs_shape=(10,), seed=0)
    buf.add(obs, action, reward, next_obs, terminated, steps=1)
    batch = buf.sample(32, td_fn=lambda cand: np.abs(learner.td(cand)))
    buf.update_priorities(batch, np.abs(td))

Only numpy and numba are imported. Hot loops are numba kernels compiled on
first use and cached on disk (``cache=True``, ~20 s the first time, ~1 s
after). numba's cache does not track calls across modules: after editing a
kernel module (e.g. ``sum_tree.py``), delete ``samplers/__pycache__/*.nbi``
and ``*.nbc``, or kernels cached from other modules may keep linking the old
code.
"""

from perdpp.samplers import dpp as _dpp  # noqa: E402,F401
from perdpp.samplers import laber as _laber  # noqa: E402,F401
from perdpp.samplers import per as _per  # noqa: E402,F401
from perdpp.samplers import per_dpp as _per_dpp  # noqa: E402,F401
from perdpp.samplers import per_laber as _per_laber  # noqa: E402,F401
from perdpp.samplers import per_rank as _per_rank  # noqa: E402,F401

# Built-in rules register themselves on import.
from perdpp.samplers import uniform as _uniform  # noqa: E402,F401
from perdpp.samplers.base import NoParams, Sampler
from perdpp.samplers.batch import Batch
from perdpp.samplers.buffer import ReplayBuffer
from perdpp.samplers.features import transition_features
from perdpp.samplers.greedy_map import greedy_map, greedy_map_stats, median_bandwidth
from perdpp.samplers.group import GroupedReplay
from perdpp.samplers.index_sampler import (
    DPPIndexSampler,
    LaBERIndexSampler,
    PERDPPIndexSampler,
    PERIndexSampler,
    PERLaBERIndexSampler,
    PERRankIndexSampler,
)
from perdpp.samplers.registry import ENTRY_POINT_GROUP, available, get, make, make_group, param_defaults, register

__all__ = [
    "Batch",
    "DPPIndexSampler",
    "ENTRY_POINT_GROUP",
    "GroupedReplay",
    "LaBERIndexSampler",
    "NoParams",
    "PERDPPIndexSampler",
    "PERIndexSampler",
    "PERLaBERIndexSampler",
    "PERRankIndexSampler",
    "ReplayBuffer",
    "Sampler",
    "available",
    "greedy_map",
    "greedy_map_stats",
    "median_bandwidth",
    "transition_features",
    "get",
    "make",
    "make_group",
    "param_defaults",
    "register",
]
