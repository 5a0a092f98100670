"""Uniform replay: every stored transition equally likely, with replacement."""

from __future__ import annotations

import numpy as np

from perdpp.samplers.base import GroupTdFn, NoParams, Sampler
from perdpp.samplers.batch import Batch
from perdpp.samplers.bounded_integers import BoundedIntegers
from perdpp.samplers.registry import register
from perdpp.samplers.storage import RingStorage


@register("uniform")
class UniformSampler(Sampler):
    """Uniform sampling with replacement (the DQN replay of Mnih et al. 2015).

    Parameters: none. Weights are all 1; priority updates are accepted
    (validated) and ignored; ``td_fn`` is ignored. O(B D) per sample.
    """

    source = "Mnih et al. 2015"

    Params = NoParams

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: NoParams) -> None:
        super().__init__(storage, rngs, params)
        self._integers = BoundedIntegers(self.rngs)

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        self._check_can_sample(batch_size, distinct=False)
        idx = self._integers.draw(self.storage.size, batch_size)  # = rng.integers(0, size, batch_size) per group
        self.samples += 1
        return self.storage.gather(idx)
