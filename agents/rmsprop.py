"""RMSProp on flat float32 parameter rows ``[S, n]``, a fixed-order numba kernel (``agent.optimizer = rmsprop``).

``torch.optim.RMSprop`` without momentum or weight decay, centred or not (Tieleman and
Hinton; the centred form is Graves 2013's, which the MinAtar paper's DQN uses). Per
element, in float32, in this order (``a`` = ``agent.rmsprop_alpha``):

- ``sq = a sq + (1 - a) (g g)``;
- centred: ``ga = a ga + (1 - a) g`` and ``d = sqrt(max(sq - ga ga, 0)) + eps``; else
  ``d = sqrt(sq) + eps``;
- ``p = p - lr (g / d)``.

Each operation is one IEEE float32 operation (numba compiles without ``fastmath``, so no
fused multiply-add and no reassociation): a seed's numbers are the same on every x86-64
CPU. The ``max(., 0)`` is where this differs from torch: rounding can leave ``sq`` a hair
below ``ga ga`` when a gradient barely varies, where torch's ``sqrt`` would give NaN.
Elementwise, so row s is seed s's own optimiser in any lockstep group.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def _rmsprop_kernel(p, g, sq, ga, alpha, one_minus_alpha, lr, eps, centered):  # pragma: no cover - numba
    """One step over flat float32 rows (any equal 2-D shapes), the update of the module docstring. O(size)."""
    zero = np.float32(0.0)
    for s in range(p.shape[0]):
        pr, gr, sqr, gar = p[s], g[s], sq[s], ga[s]
        for j in range(pr.shape[0]):
            gj = gr[j]
            sj = alpha * sqr[j] + one_minus_alpha * (gj * gj)
            sqr[j] = sj
            if centered:
                aj = alpha * gar[j] + one_minus_alpha * gj
                gar[j] = aj
                var = sj - aj * aj
                d = np.sqrt(var if var > zero else zero) + eps
            else:
                d = np.sqrt(sj) + eps
            pr[j] = pr[j] - lr * (gj / d)


class RMSprop:
    """RMSProp on a flat float32 parameter buffer ``[S, n]`` (module docstring), stepped in place."""

    def __init__(self, flat: np.ndarray, lr: float, alpha: float = 0.99, eps: float = 1e-8, centered: bool = False):
        self.flat = flat
        self.lr, self.alpha, self.eps, self.centered = float(lr), float(alpha), float(eps), bool(centered)
        self.sq = np.zeros_like(flat)
        self.ga = np.zeros_like(flat) if centered else np.zeros((flat.shape[0], 0), flat.dtype)
        self.t = 0

    def step(self, grad: np.ndarray) -> None:
        """Apply one update with ``grad`` (the buffer's shape)."""
        self.t += 1
        f = np.float32
        ga = self.ga if self.centered else self.sq  # never read when not centred
        _rmsprop_kernel(
            self.flat, grad, self.sq, ga, f(self.alpha), f(1.0 - self.alpha), f(self.lr), f(self.eps), self.centered
        )

    def state(self) -> dict[str, object]:
        """What resumes the optimiser: the averages and the step count."""
        return {"sq": self.sq.copy(), "ga": self.ga.copy(), "t": self.t}
