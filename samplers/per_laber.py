"""PER-LaBER (Lahire, Geist and Rachelson, ICML 2022): PER candidates, LaBER's subsample and weights.

Per call and group: ``K = m B`` stratified PER draws (``m`` = ``candidate_multiple``), the
candidates' fresh ``|TD|`` from the learner (``td_fn``), which also become their PER
priorities (as ``per_dpp`` refreshes its candidates), then LaBER's draw of ``B`` of them
with replacement in proportion to ``|TD| + eps`` (``samplers.laber.subsample``). The
weights are LaBER's, ``mean_j(p_j) / p_i`` over the candidates; PER's stage-one
importance weights are not used, as in the paper's PER-LaBER. PER's priorities,
``alpha``, ``beta`` annealing of the candidates' draw and the priority updates after
learning are ``per``'s.

Set beside ``per_dpp``, it separates what the refreshed large candidate batch does from
what the DPP's diversity does: the two differ only in how B are kept of the K.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perdpp.samplers.base import GroupTdFn
from perdpp.samplers.batch import Batch
from perdpp.samplers.laber import fresh_td, subsample
from perdpp.samplers.per import PERParams, PERSampler
from perdpp.samplers.per_dpp import take_candidates
from perdpp.samplers.registry import param, register
from perdpp.samplers.storage import RingStorage


@dataclass(frozen=True)
class PERLaBERParams(PERParams):
    """Parameters of ``per_laber``: those of :class:`~samplers.per.PERParams` and the candidate multiple."""

    candidate_multiple: int = param(
        4, "dpp / per_dpp / laber / per_laber: candidates K = multiple * batch_size, multiple <= 64", lo=1, hi=64
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.candidate_multiple, bool) or not isinstance(self.candidate_multiple, int):
            raise ValueError(f"candidate_multiple must be an integer, got {self.candidate_multiple!r}")
        if self.candidate_multiple < 1:
            raise ValueError(f"candidate_multiple must be >= 1, got {self.candidate_multiple!r}")


@register("per_laber")
class PERLaBERSampler(PERSampler):
    """PER-LaBER (the module docstring gives the rule and its weights).

    Cost: PER draw O(K log_8 C) + the learner's pass over the K candidates + their
    priority refresh O(K log_8 C) + O(K + B log K). Parameters: :class:`PERLaBERParams`.
    """

    source = "Lahire, Geist and Rachelson 2022"

    Params = PERLaBERParams

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: PERLaBERParams) -> None:
        super().__init__(storage, rngs, params)
        self.refreshed = 0

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        self._check_can_sample(batch_size, distinct=False)
        p = self.params
        cand, _ = self._draw(p.candidate_multiple * batch_size, self._next_beta())
        td = fresh_td(td_fn, cand, "per_laber")
        # update_priorities rejects a NaN, infinite or negative td (check_td's error) before it writes.
        self.update_priorities(cand.indices, cand.generations, np.ascontiguousarray(td))
        self.refreshed += td.size
        positions, weights = subsample(td, p.eps, self._uniforms(batch_size))
        self.candidate_rows = positions
        out = take_candidates(self.storage, cand, positions)
        out.weights[...] = weights
        return out

    def weight_exponent(self) -> float:
        return 1.0  # LaBER's weights are the whole correction; PER's beta shapes only the candidates' draw

    def stats(self) -> dict:
        out = super().stats()
        out["refreshed"] = self.refreshed
        return out
