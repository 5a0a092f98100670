"""The DQN update for S seeds at once: targets, IS-weighted loss, gradient step, TD errors.

One code path serves ``dqn``, ``nstep`` and ``elastic``: every stored transition carries
``steps`` (the number of rewards summed in ``reward``), and the target is

    y = R + gamma ** steps * (1 - terminated) * max_a Q_target(s', a)         (Eq. 2.2 / 3.1)

with the Double-DQN variant ``Q_target(s', argmax_a Q_online(s', a))`` as an option.
Loss per seed: ``(1/B) * sum_b w_b * l(Q(s_b, a_b) - y_b)`` with ``w`` the sampler's
importance-sampling weights and ``l`` Huber (delta 1, as ``F.smooth_l1_loss``) or squared
error (as ``F.mse_loss``). Priorities go back to the sampler as ``|Q(s, a) - y|``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from agents import qnet
from agents.config import AgentConfig


def td_targets(q_next_target: Tensor, rewards: Tensor, steps: Tensor, terminated: Tensor,
               gamma: float | Tensor, q_next_online: Tensor | None = None) -> Tensor:
    """Bootstrapped targets ``[S, B]``.

    q_next_target: ``[S, B, A]`` target-net Q(s'); q_next_online: ``[S, B, A]`` online-net
    Q(s') for Double DQN (None: plain max). rewards ``[S, B]`` (already summed and
    discounted over ``steps``), steps ``[S, B]`` int, terminated ``[S, B]`` bool.
    ``gamma``: the discount, or a float32 table ``gamma ** k`` indexed by ``steps``.
    """
    if q_next_online is None:
        boot = q_next_target.amax(dim=2)
    else:
        boot = q_next_target.gather(2, q_next_online.argmax(dim=2, keepdim=True)).squeeze(2)
    if isinstance(gamma, Tensor):
        discount = gamma[steps.to(torch.int64)]
    else:
        discount = torch.pow(gamma, steps.to(torch.float32))
    return torch.where(terminated, rewards, torch.addcmul(rewards, discount, boot))


def loss_and_grad(q_sa: Tensor, target: Tensor, weights: Tensor, kind: str) -> tuple[Tensor, Tensor]:
    """Per-seed IS-weighted loss ``[S]`` and its gradient w.r.t. ``q_sa`` ``[S, B]``."""
    delta = q_sa - target
    b = q_sa.shape[1]
    if kind == "huber":
        per = torch.nn.functional.huber_loss(q_sa, target, reduction="none", delta=1.0)
        grad = delta.clamp(-1.0, 1.0)
    elif kind == "mse":
        per = delta.square()
        grad = delta.mul(2.0)
    else:
        raise ValueError(f"agent.loss: unknown loss {kind!r} (valid: huber, mse)")
    loss = (weights * per).sum(dim=1).div_(b)
    return loss, grad.mul_(weights.div(b))


def _t(a: np.ndarray) -> Tensor:
    """Zero-copy view of a numpy array (copies only if it is not contiguous)."""
    return torch.from_numpy(np.ascontiguousarray(a))


class Learner:
    """Online and target networks plus Adam state for S seeds; acts and updates in lockstep."""

    def __init__(self, cfg: AgentConfig, seeds: Sequence[int], obs_dim: int, n_actions: int) -> None:
        self.cfg = cfg
        self.seeds = list(seeds)
        self.n_actions = n_actions
        self.shapes = qnet.param_shapes(obs_dim, cfg.hidden, n_actions)
        # Flat [S, n] buffers with per-layer views: one op per Adam stage, target copy, grad norm.
        self.flat = qnet.init_flat(self.seeds, obs_dim, cfg.hidden, n_actions)
        self.target_flat = self.flat.clone()
        self.params = qnet.views(self.flat, self.shapes)
        self.target = qnet.views(self.target_flat, self.shapes)
        self.opt = qnet.FlatAdam(self.flat, cfg.lr, eps=cfg.adam_eps)
        # gamma ** k by lookup (k = stored steps), cheaper than a pow per update.
        self._gamma_pow = torch.pow(torch.tensor(cfg.gamma, dtype=torch.float64), torch.arange(1025)).float()
        self.updates = 0
        self.last_loss: Tensor = torch.zeros(len(self.seeds))

    # -- acting ---------------------------------------------------------------
    @torch.no_grad()
    def q_values(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """Online Q ``[S, N, A]`` and penultimate features ``[S, N, H]`` of ``obs [S, N, obs_dim]``."""
        q, acts = qnet.forward(self.params, obs)
        return q, acts[-1]

    # -- learning -------------------------------------------------------------
    def _targets(self, next_obs: Tensor, rewards: Tensor, steps: Tensor, terminated: Tensor) -> Tensor:
        q_next_t, _ = qnet.forward(self.target, next_obs)
        q_next_o = qnet.forward(self.params, next_obs)[0] if self.cfg.double else None
        return td_targets(q_next_t, rewards, steps, terminated, self._gamma_pow, q_next_o)

    @torch.no_grad()
    def td_errors(self, batch: Any) -> np.ndarray:
        """``|Q(s, a) - y|`` ``[S, K]`` float32 for a sampler's candidate batch (no update)."""
        obs, actions = _t(batch.obs), _t(batch.actions)
        y = self._targets(_t(batch.next_obs), _t(batch.rewards), _t(batch.steps), _t(batch.terminated))
        q = qnet.forward(self.params, obs)[0].gather(2, actions.unsqueeze(2)).squeeze(2)
        return (q - y).abs_().numpy()

    @torch.no_grad()
    def update(self, batch: Any) -> np.ndarray:
        """One gradient step per seed on ``batch`` (fields ``[S, B, ...]``); returns ``|TD|`` ``[S, B]``.

        Copies the online net into the target net every ``target_period`` updates.
        """
        obs, actions = _t(batch.obs), _t(batch.actions)
        weights = _t(batch.weights)
        y = self._targets(_t(batch.next_obs), _t(batch.rewards), _t(batch.steps), _t(batch.terminated))
        q, acts = qnet.forward(self.params, obs)
        idx = actions.unsqueeze(2)
        q_sa = q.gather(2, idx).squeeze(2)
        loss, g_sa = loss_and_grad(q_sa, y, weights, self.cfg.loss)
        grad_q = torch.zeros_like(q).scatter_(2, idx, g_sa.unsqueeze(2))
        grads = qnet.backward(self.params, acts, grad_q)
        # One [S, n] gradient row per seed, laid out like the flat parameters.
        grad = torch.cat([g.view(g.shape[0], -1) for g in grads], dim=1)
        if self.cfg.max_grad_norm > 0:
            # Per-seed global-norm clipping (as clip_grad_norm_ on each seed's own net).
            norm = torch.linalg.vector_norm(grad, dim=1, keepdim=True)
            grad.mul_((self.cfg.max_grad_norm / (norm + 1e-6)).clamp_(max=1.0))
        self.opt.step(grad)
        self.updates += 1
        if self.updates % self.cfg.target_period == 0:
            self.target_flat.copy_(self.flat)
        self.last_loss = loss
        return (q_sa - y).abs_().numpy()

    # -- persistence ----------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        return {"params": [p.clone() for p in self.params], "target": [p.clone() for p in self.target],
                "seeds": list(self.seeds), "hidden": list(self.cfg.hidden), "updates": self.updates,
                "adam_t": self.opt.t}
