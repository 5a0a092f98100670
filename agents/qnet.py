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

from perdpp.agents.seeds import STREAM_INIT, stream_seed


def param_shapes(in_dim: int, hidden: Sequence[int], out_dim: int) -> list[tuple[int, int]]:
    """Per-seed shapes of ``[W1, b1, ..., W_L, b_L]``: ``W_l`` is ``(in, out)``, ``b_l`` is ``(1, out)``."""
    sizes = [in_dim, *hidden, out_dim]
    shapes: list[tuple[int, int]] = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        shapes += [(fan_in, fan_out), (1, fan_out)]
    return shapes


def views(flat: Tensor, shapes: Sequence[tuple[int, int]]) -> list[Tensor]:
    """Layer views ``[S, rows, cols]`` into a flat ``[S, n]`` buffer (no copy).

    All of a seed's parameters live in row ``flat[s]``, so per-seed reductions
    (gradient norms) and the elementwise Adam step are single ops on the flat buffer.
    """
    out: list[Tensor] = []
    off = 0
    for r, c in shapes:
        out.append(flat[:, off : off + r * c].view(flat.shape[0], r, c))
        off += r * c
    return out


def init_flat(seeds: Sequence[int], in_dim: int, hidden: Sequence[int], out_dim: int) -> Tensor:
    """Initial parameters of every seed, flat ``[S, n]`` (layout of ``param_shapes``).

    Each seed draws from its own ``torch.Generator`` (derived from the seed alone), with
    PyTorch's ``nn.Linear`` default: ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` for weights and
    biases. So seed s gets the same initial network in any group.
    """
    shapes = param_shapes(in_dim, hidden, out_dim)
    rows = []
    for s in seeds:
        g = torch.Generator().manual_seed(stream_seed(s, STREAM_INIT))
        parts = []
        for i, (r, c) in enumerate(shapes):
            fan_in = shapes[i - (i % 2)][0]  # a bias takes its weight's fan-in
            bound = 1.0 / math.sqrt(fan_in)
            parts.append((torch.rand(r * c, generator=g, dtype=torch.float32) * 2.0 - 1.0) * bound)
        rows.append(torch.cat(parts))
    return torch.stack(rows).contiguous()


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
            # ReLU backward from the stored post-activation (h > 0 <=> z > 0), one fused op.
            g = torch.ops.aten.threshold_backward(torch.bmm(g, params[2 * i].transpose(1, 2)), h, 0)
    return grads


class FlatAdam:
    """Adam on a flat ``[S, n]`` parameter buffer: elementwise, so row s is seed s's own Adam.

    Uses PyTorch's fused CPU Adam kernel (``aten::_fused_adam_``, what
    ``torch.optim.Adam(fused=True)`` calls: one pass over the buffer) when available,
    else seven tensor ops. Both compute Kingma & Ba's update with bias correction, as
    ``torch.optim.Adam``: ``p -= lr * m_hat / (sqrt(v_hat) + eps)``.
    """

    def __init__(
        self,
        flat: Tensor,
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        fused: bool | None = None,
    ) -> None:
        self.flat = flat
        self.lr, self.b1, self.b2, self.eps = float(lr), betas[0], betas[1], float(eps)
        self.m = torch.zeros_like(flat)
        self.v = torch.zeros_like(flat)
        self.t = 0
        self._step_t = torch.zeros((), dtype=torch.float32)
        self.fused = _HAS_FUSED if fused is None else (fused and _HAS_FUSED)

    def step(self, grad: Tensor) -> None:
        """Apply one update with ``grad`` (shape of the flat buffer)."""
        self.t += 1
        if self.fused:
            self._step_t.fill_(self.t)
            torch._fused_adam_(
                [self.flat],
                [grad],
                [self.m],
                [self.v],
                [],
                [self._step_t],
                lr=self.lr,
                beta1=self.b1,
                beta2=self.b2,
                weight_decay=0.0,
                eps=self.eps,
                amsgrad=False,
                maximize=False,
            )
            return
        self.m.lerp_(grad, 1.0 - self.b1)
        self.v.mul_(self.b2).addcmul_(grad, grad, value=1.0 - self.b2)
        bc1 = 1.0 - self.b1**self.t
        bc2 = 1.0 - self.b2**self.t
        denom = self.v.sqrt().div_(math.sqrt(bc2)).add_(self.eps)
        self.flat.addcdiv_(self.m, denom, value=-self.lr / bc1)


def _probe_fused() -> bool:
    try:
        p, g = torch.zeros(2), torch.ones(2)
        torch._fused_adam_(
            [p],
            [g],
            [torch.zeros(2)],
            [torch.zeros(2)],
            [],
            [torch.ones(())],
            lr=0.1,
            beta1=0.9,
            beta2=0.999,
            weight_decay=0.0,
            eps=1e-8,
            amsgrad=False,
            maximize=False,
        )
        return bool(torch.all(p < 0))
    except (AttributeError, RuntimeError, TypeError):
        return False


_HAS_FUSED = _probe_fused()
