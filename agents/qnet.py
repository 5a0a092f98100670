"""S independent MLP Q-networks evaluated as one batched computation.

Seed s owns slice ``[s]`` of every parameter tensor: weights ``W_l`` are ``[S, in, out]``,
biases ``b_l`` are ``[S, 1, out]``. A layer is one ``torch.baddbmm`` for all seeds, so
the per-step Python cost does not grow with S, while the seeds stay mathematically
separate runs (no parameter, gradient or optimiser element is shared).

The backward pass is written out by hand (ReLU MLP: three small bmm's per layer):
it skips autograd's graph bookkeeping, which dominates at these sizes, and is checked
against autograd in the tests.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from agents.seeds import STREAM_INIT, stream_seed


def init_params(seeds: Sequence[int], in_dim: int, hidden: Sequence[int], out_dim: int) -> list[Tensor]:
    """Parameters ``[W1, b1, W2, b2, ..., W_L, b_L]`` stacked over seeds.

    Each seed draws from its own ``torch.Generator`` (derived from the seed alone), with
    PyTorch's ``nn.Linear`` default: ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` for weights and
    biases. So seed s gets the same initial network in any group.
    """
    sizes = [in_dim, *hidden, out_dim]
    per_seed: list[list[Tensor]] = []
    for s in seeds:
        g = torch.Generator().manual_seed(stream_seed(s, STREAM_INIT))
        layers: list[Tensor] = []
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(fan_in)
            w = (torch.rand(fan_in, fan_out, generator=g, dtype=torch.float32) * 2.0 - 1.0) * bound
            b = (torch.rand(1, fan_out, generator=g, dtype=torch.float32) * 2.0 - 1.0) * bound
            layers += [w, b]
        per_seed.append(layers)
    return [torch.stack([p[i] for p in per_seed]).contiguous() for i in range(len(per_seed[0]))]


def forward(params: Sequence[Tensor], x: Tensor) -> tuple[Tensor, list[Tensor]]:
    """Q-values ``[S, N, A]`` of inputs ``x [S, N, in]``; also the post-ReLU activations.

    ``acts[0]`` is ``x``; ``acts[-1]`` is the penultimate layer (the "hidden" features).
    """
    acts = [x]
    h = x
    n_layers = len(params) // 2
    for i in range(n_layers):
        z = torch.baddbmm(params[2 * i + 1], h, params[2 * i])
        if i == n_layers - 1:
            return z, acts
        h = torch.relu_(z)
        acts.append(h)
    raise AssertionError("unreachable")  # pragma: no cover


def backward(params: Sequence[Tensor], acts: Sequence[Tensor], grad_out: Tensor) -> list[Tensor]:
    """Gradients of every parameter given ``dLoss/dQ`` ``grad_out [S, N, A]`` (same layout as params)."""
    n_layers = len(params) // 2
    grads: list[Tensor] = [grad_out] * len(params)
    g = grad_out
    for i in range(n_layers - 1, -1, -1):
        h = acts[i]
        grads[2 * i] = torch.bmm(h.transpose(1, 2), g)
        grads[2 * i + 1] = g.sum(dim=1, keepdim=True)
        if i > 0:
            # ReLU mask from the stored post-activation (h > 0 <=> z > 0).
            g = torch.bmm(g, params[2 * i].transpose(1, 2)).mul_(h > 0)
    return grads


class StackedAdam:
    """Adam over stacked parameters, elementwise, so slice s is seed s's own Adam.

    A handful of ``torch._foreach_*`` calls per step for all layers and seeds. Bias
    correction as in Kingma & Ba (and ``torch.optim.Adam``): ``p -= lr * m_hat / (sqrt(v_hat) + eps)``.
    """

    def __init__(self, params: Sequence[Tensor], lr: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        self.params = list(params)
        self.lr, self.b1, self.b2, self.eps = float(lr), betas[0], betas[1], float(eps)
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]
        self.t = 0

    def step(self, grads: Sequence[Tensor]) -> None:
        """Apply one update with ``grads`` (same shapes as params)."""
        self.t += 1
        torch._foreach_lerp_(self.m, list(grads), 1.0 - self.b1)
        torch._foreach_mul_(self.v, self.b2)
        torch._foreach_addcmul_(self.v, list(grads), list(grads), 1.0 - self.b2)
        bc1 = 1.0 - self.b1 ** self.t
        bc2 = 1.0 - self.b2 ** self.t
        denom = torch._foreach_sqrt(self.v)
        torch._foreach_div_(denom, math.sqrt(bc2))
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(self.params, self.m, denom, -self.lr / bc1)

    def state_dict(self) -> dict[str, object]:
        return {"m": [t.clone() for t in self.m], "v": [t.clone() for t in self.v], "t": self.t}
