"""Large Batch Experience Replay (LaBER; Lahire, Geist and Rachelson, ICML 2022), uniform candidates.

Per call and group: draw ``K = m B`` candidates uniformly with replacement (``m`` =
``candidate_multiple``, 4 in the paper's experiments), get their fresh ``|TD|`` from the
learner (``td_fn``), and draw the ``B`` transitions of the minibatch from the candidates
with replacement, candidate ``i`` with probability ``p_i / sum_j p_j`` where
``p_i = |TD_i| + eps``. The importance weights are the paper's,
``w_i = mean_j(p_j) / p_i``: the subsample then estimates the large batch's mean gradient
without bias, and a minibatch drawn where every ``p_i`` is equal has weights 1.

:func:`subsample` is that draw; ``per_laber`` (``samplers.per_laber``) makes it from PER
candidates. The draw inverts the cumulative sum of ``p`` in candidate order for each of
``B`` uniforms from the group's own generator, so a seed's minibatch does not depend on the
other groups.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from perdpp.samplers.base import GroupTdFn, Sampler, check_int, check_real, check_td
from perdpp.samplers.batch import Batch
from perdpp.samplers.bounded_integers import BoundedIntegers
from perdpp.samplers.per_dpp import take_candidates
from perdpp.samplers.registry import param, register
from perdpp.samplers.storage import RingStorage


@dataclass(frozen=True)
class LaBERParams:
    """Parameters of ``laber`` (config keys ``sampler.<field>``)."""

    candidate_multiple: int = param(
        4, "dpp / per_dpp / laber / per_laber: candidates K = multiple * batch_size, multiple <= 64", lo=1, hi=64
    )
    eps: float = param(1e-6, "PER: priority = (|td| + eps) ** alpha", lo=0.0, lo_open=True)

    def __post_init__(self) -> None:
        check_int("candidate_multiple", self.candidate_multiple, low=1)
        check_real("eps", self.eps, low=0.0, low_open=True)


@njit(cache=True, error_model="numpy")
def _subsample_kernel(td, eps, u, positions, weights):  # pragma: no cover - numba
    """``positions`` int64 [S, B] drawn from the candidates of each row of ``td`` [S, K] with probability
    proportional to ``td + eps`` (inverse CDF of ``u`` [S, B] in [0, 1)), and their weights float32 [S, B]."""
    n_groups, k = td.shape
    cum = np.empty(k, np.float64)
    for s in range(n_groups):
        total = 0.0
        for j in range(k):
            total += td[s, j] + eps
            cum[j] = total
        mean = total / k
        for b in range(u.shape[1]):
            target = u[s, b] * total
            lo, hi = 0, k - 1  # the first j with cum[j] > target
            while lo < hi:
                mid = (lo + hi) // 2
                if cum[mid] > target:
                    hi = mid
                else:
                    lo = mid + 1
            positions[s, b] = lo
            weights[s, b] = np.float32(mean / (td[s, lo] + eps))


def subsample(td: np.ndarray, eps: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LaBER's draw: positions int64 ``[S, B]`` among ``td``'s ``K`` candidates and weights float32 ``[S, B]``
    (see the module docstring), for ``|TD|`` ``td`` ``[S, K]`` and uniforms ``u`` ``[S, B]``."""
    td = np.ascontiguousarray(td, np.float64)
    check_td(td)
    positions = np.empty(u.shape, np.int64)
    weights = np.empty(u.shape, np.float32)
    _subsample_kernel(td, float(eps), np.ascontiguousarray(u, np.float64), positions, weights)
    return positions, weights


def fresh_td(td_fn: GroupTdFn | None, cand: Batch, name: str) -> np.ndarray:
    """``td_fn(cand)`` as float64 ``[S, K]``, checked; LaBER's rules cannot sample without it."""
    if td_fn is None:
        raise ValueError(f"{name} needs td_fn (the candidates' |TD|): pass td_fn to sample()")
    td = np.asarray(td_fn(cand), dtype=np.float64)
    if td.shape != cand.indices.shape:
        raise ValueError(f"td_fn must return shape {cand.indices.shape}, got {td.shape}")
    return td


@register("laber")
class LaBERSampler(Sampler):
    """LaBER with uniform candidates (the module docstring gives the rule and its weights).

    Cost: the candidates' gather O(K D) + the learner's pass over them + O(K + B log K).
    Priorities are not kept: updates are validated and ignored. Parameters: :class:`LaBERParams`.
    """

    source = "Lahire, Geist and Rachelson 2022"

    Params = LaBERParams

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: LaBERParams) -> None:
        super().__init__(storage, rngs, params)
        self._integers = BoundedIntegers(self.rngs)

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        self._check_can_sample(batch_size, distinct=False)
        p = self.params
        idx = self._integers.draw(self.storage.size, p.candidate_multiple * batch_size)
        cand = self.storage.gather(idx)
        td = fresh_td(td_fn, cand, "laber")
        positions, weights = subsample(td, p.eps, self._uniforms(batch_size))
        self.candidate_rows = positions
        self.samples += 1
        out = take_candidates(self.storage, cand, positions)
        out.weights[...] = weights
        return out
