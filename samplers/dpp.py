"""DPP replay: a diverse batch chosen by greedy MAP from uniform candidates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perdpp.samplers.base import GroupTdFn, Sampler, check_int, check_real
from perdpp.samplers.batch import Batch
from perdpp.samplers.features import slot_features_t
from perdpp.samplers.greedy_map import greedy_map_t, median_pairwise_distance_t
from perdpp.samplers.registry import param, register
from perdpp.samplers.storage import RingStorage


@dataclass(frozen=True)
class DPPParams:
    """Parameters of ``dpp`` (config keys ``sampler.<field>``)."""

    candidate_multiple: int = param(
        4, "dpp / per_dpp / laber / per_laber: candidates K = multiple * batch_size, multiple <= 64", lo=1, hi=64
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

    def __post_init__(self) -> None:
        check_int("candidate_multiple", self.candidate_multiple, low=1)
        check_bandwidth(self.bandwidth)
        check_real("map_eps", self.map_eps, low=0.0)


def check_bandwidth(bandwidth: float | None) -> None:
    """A bandwidth is 0 (or None: the median heuristic) or a finite positive number."""
    if bandwidth is not None:
        check_real("bandwidth", bandwidth, low=0.0)


def select_diverse(
    storage: RingStorage,
    s: int,
    slots: np.ndarray,
    m: int,
    bandwidth: float | None,
    quality: np.ndarray | None,
    map_eps: float,
) -> tuple[np.ndarray, int]:
    """Greedy-MAP choice of ``m`` of the distinct ``slots`` int64 [K] of group ``s``.

    Returns ``(positions int64 [m] into slots, number filled by quality)``.
    Features: :mod:`samplers.features`. O(m^2 K + m K F).
    """
    xt = slot_features_t(storage.obs_rec, storage.rec, storage.reward_col, storage.meta, storage.obs_dim, s, slots)
    h = bandwidth if bandwidth else median_pairwise_distance_t(xt)  # 0 or None: the median heuristic
    q = np.ones(slots.shape[0], dtype=np.float64) if quality is None else quality
    out = np.empty(m, dtype=np.int64)
    filled = greedy_map_t(xt, q, m, float(h), float(map_eps), out)
    return out, int(filled)


@register("dpp")
class DPPSampler(Sampler):
    """Diversity only: ``K = c * B`` distinct candidates drawn uniformly (all of
    the buffer if it holds fewer), greedy DPP MAP keeps ``B`` of them.

    Weights are all 1 (no IS correction: the batch distribution has no simple
    closed form). Priority updates and ``td_fn`` are ignored. Requires at
    least ``B`` transitions. Cost O(B^2 K + B K F) per sample, ``F = 2D + 1 + A``.

    Parameters: see :class:`DPPParams`.
    """

    source = "the seed paper's DPP stage"

    Params = DPPParams

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: DPPParams) -> None:
        super().__init__(storage, rngs, params)
        self.map_filled = np.zeros(storage.num_groups, dtype=np.int64)

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        self._check_can_sample(batch_size, distinct=True)
        st = self.storage
        chosen = np.empty((st.num_groups, batch_size), dtype=np.int64)
        for s, rng in enumerate(self.rngs):
            size = int(st.size[s])
            k = min(self.params.candidate_multiple * batch_size, size)
            cand = rng.choice(size, size=k, replace=False).astype(np.int64)
            pos, filled = select_diverse(st, s, cand, batch_size, self.params.bandwidth, None, self.params.map_eps)
            chosen[s] = cand[pos]
            self.map_filled[s] += filled
        self.samples += 1
        return st.gather(chosen)

    def stats(self) -> dict:
        return {"samples": self.samples, "dpp_filled": self.map_filled.copy(), "map_filled": self.map_filled.copy()}
