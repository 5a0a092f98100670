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
from numba import njit
from torch import Tensor

from perdpp.agents import convnet, mlp, qnet
from perdpp.agents.config import AgentConfig
from perdpp.agents.convnet import ConvNet, image_shape
from perdpp.agents.discount import gamma_powers
from perdpp.agents.distinct_rows import distinct_rows
from perdpp.agents.rmsprop import RMSprop
from perdpp.agents.target_cache import TargetCache


def td_targets(
    q_next_target: Tensor,
    rewards: Tensor,
    steps: Tensor,
    terminated: Tensor,
    gamma: float | Tensor,
    q_next_online: Tensor | None = None,
) -> Tensor:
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


@njit(cache=True, nogil=True)
def _td_loss_kernel(
    q,
    q_next,
    q_next_online,
    double,
    actions,
    rewards,
    steps,
    terminated,
    weights,
    gamma_pow,
    huber,
    grad_q,
    td_abs,
    loss,
):  # pragma: no cover - numba
    """Targets, TD errors, IS-weighted loss and dLoss/dQ for S seeds in one pass. O(S B A).

    The fused form of ``td_targets`` + ``loss_and_grad`` (its reference in the tests):
    q, q_next, q_next_online float32 [S, B, A]; actions int64 [S, B]; rewards float32,
    steps int32, terminated bool, weights float32 [S, B]; gamma_pow float32 [K] (gamma**k).
    Writes grad_q float32 [S, B, A] (zero but at the taken action), td_abs [S, B], loss [S].
    Seed s reads and writes only row s, so its numbers do not depend on the other seeds.
    """
    n_seeds, batch, n_act = q.shape
    inv_b = np.float32(1.0) / np.float32(batch)
    for s in range(n_seeds):
        acc = np.float32(0.0)
        for b in range(batch):
            if double:
                best = 0
                for a in range(1, n_act):
                    if q_next_online[s, b, a] > q_next_online[s, b, best]:
                        best = a
                boot = q_next[s, b, best]
            else:
                boot = q_next[s, b, 0]
                for a in range(1, n_act):
                    if q_next[s, b, a] > boot:
                        boot = q_next[s, b, a]
            y = rewards[s, b]
            if not terminated[s, b]:
                y = y + gamma_pow[steps[s, b]] * boot
            act = actions[s, b]
            d = q[s, b, act] - y
            ad = abs(d)
            td_abs[s, b] = ad
            w = weights[s, b]
            if huber:
                per = np.float32(0.5) * d * d if ad < 1.0 else ad - np.float32(0.5)
                g = min(max(d, np.float32(-1.0)), np.float32(1.0))
            else:
                per = d * d
                g = np.float32(2.0) * d
            acc += w * per
            for a in range(n_act):
                grad_q[s, b, a] = 0.0
            grad_q[s, b, act] = w * g * inv_b
        loss[s] = acc * inv_b


#: A reassociated sum of n >= 0 terms and the in-order sum differ by under n * 2**-53 of it; this margin
#: (relative, on the norm) covers that for any parameter count below 10**9, with room to spare.
_CLIP_MARGIN = 1e-6


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _row_sum_squares_any_order(row):  # pragma: no cover - numba
    """Sum of squares (float64) of one flat gradient row, in whatever order vectorises: a bound only.

    Every term is exact (a float32 squared in float64), so this and the in-order sum agree
    to a relative ``n * 2**-53``. NaN and inf propagate (no ``nnan``/``ninf`` flags), so a
    non-finite gradient fails the caller's comparison.
    """
    acc = 0.0
    for j in range(row.shape[0]):
        v = np.float64(row[j])
        acc += v * v
    return acc


@njit(cache=True, nogil=True)
def _clip_rows_kernel(grad, max_norm):  # pragma: no cover - numba
    """Scale each seed's flat gradient row ``grad [S, n]`` in place so that its L2 norm is at most ``max_norm``
    (<= 0: no clipping), as ``clip_grad_norm_`` does per network (scale = max_norm / (norm + 1e-6) when below 1).

    The norm is the in-order float64 sum of squares (the row holds the layers in order, each
    row by row). When a vectorised sum of the same terms
    shows the norm below ``max_norm`` by more than any order of summation could move it, the
    scale is 1 whichever order is used, and the in-order sum (a chain of dependent additions)
    is skipped: the result is the same bit for bit. O(S n).
    """
    n_seeds = grad.shape[0]
    safe = ((max_norm - 1e-6) * (1.0 - _CLIP_MARGIN)) ** 2 if max_norm > 1e-6 else 0.0
    for s in range(n_seeds):
        row = grad[s]
        if max_norm > 0.0 and not _row_sum_squares_any_order(row) < safe:
            sq = 0.0
            for j in range(row.shape[0]):
                sq += np.float64(row[j]) * np.float64(row[j])
            scale = min(1.0, max_norm / (np.sqrt(sq) + 1e-6))
            if scale != 1.0:
                for j in range(row.shape[0]):
                    row[j] = np.float32(row[j] * scale)


@njit(cache=True, nogil=True)
def _pick_rows_kernel(srcs, rows, outs):  # pragma: no cover - numba
    """``outs[i][s, b] = srcs[i][s, rows[i][s, b]]`` for every array of the tuples (float32 [S, K, C] -> [S, B, C];
    ``rows[i]`` int64 [S, B]).

    One 1-D view per row and a loop over its range, which the compiler vectorises (a
    copy indexed by computed flat positions, or a slice assignment, stays scalar).
    """
    for i in range(len(srcs)):
        src = srcs[i]
        out = outs[i]
        at = rows[i]
        for s in range(at.shape[0]):
            for b in range(at.shape[1]):
                a = src[s, at[s, b]]
                d = out[s, b]
                for c in range(a.shape[0]):
                    d[c] = a[c]


class Diverged(ValueError):
    """Training stopped at the first non-finite loss or TD error: one line naming the seed, the update and the
    settings that usually cause it."""


class Degenerate(Diverged):
    """Training stopped where it has stopped learning: an update whose importance-sampling weights are all tiny
    (below :data:`SMALL_WEIGHT` for a seed) left that seed's network unchanged bit for bit."""


#: A seed's minibatch whose importance-sampling weights all lie below this is watched: if its update then changes
#: none of the seed's parameters, the weights have scaled the gradient below what float32 parameters can take.
SMALL_WEIGHT = 1e-6


#: One forward pass over a batch: online Q(obs), target Q(next_obs), online activations, online Q(next_obs)
#: (Double DQN only, else a [1, 1, 1] placeholder); float32 arrays.
_Pass = tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray]


def _pick(arrays: Sequence[np.ndarray], rows: Sequence[np.ndarray]) -> list[np.ndarray]:
    """``a[s, r[s, b]]`` of every float32 ``[S, K, C]`` array ``a`` with its rows ``r`` int64 ``[S, B]``, as new
    ``[S, B, C]`` arrays (one kernel call for them all)."""
    srcs = tuple([np.ascontiguousarray(a) for a in arrays])
    outs = tuple([np.empty((r.shape[0], r.shape[1], a.shape[2]), np.float32) for a, r in zip(srcs, rows)])
    _pick_rows_kernel(srcs, tuple(rows), outs)
    return list(outs)


def _per_candidate(arrays: Sequence[np.ndarray], where: np.ndarray | None) -> list[np.ndarray]:
    """Arrays over a pass's distinct rows read back per candidate (``where`` [S, K]); as they are if None."""
    return list(arrays) if where is None else _pick(arrays, [where] * len(arrays))


def _np(x: np.ndarray | Tensor) -> np.ndarray:
    """A C-ordered float32 array of an array or a CPU tensor (no copy when it already is one)."""
    return np.ascontiguousarray(x.numpy() if isinstance(x, Tensor) else x, np.float32)


def build_network(
    cfg: AgentConfig, seeds: list[int], obs_dim: int, n_actions: int, obs_shape: Sequence[int] | None
) -> tuple[mlp.Mlp | ConvNet, list[tuple[int, int]], np.ndarray]:
    """The ``agent.network``'s passes, its per-layer shapes (``agents.qnet`` views) and every seed's initial
    parameters ``[S, n]``; ``ValueError`` when a convolutional network meets an observation that is no image."""
    if cfg.network == "minatar":
        shape = image_shape(obs_shape or (obs_dim,))
        net = ConvNet(shape, n_actions, hidden=cfg.hidden[0])
        return net, list(net.shapes), convnet.init_flat(seeds, shape, n_actions, hidden=cfg.hidden[0]).numpy()
    shapes = qnet.param_shapes(obs_dim, cfg.hidden, n_actions)
    return mlp.Mlp(shapes), shapes, qnet.init_flat(seeds, obs_dim, cfg.hidden, n_actions).numpy()


def _optimizer(cfg: AgentConfig, flat: np.ndarray) -> mlp.Adam | RMSprop:
    """The ``agent.optimizer`` of every seed over the flat online parameters ``[S, n]``."""
    if cfg.optimizer == "rmsprop":
        return RMSprop(flat, cfg.lr, alpha=cfg.rmsprop_alpha, eps=cfg.rmsprop_eps, centered=cfg.rmsprop_centered)
    return mlp.Adam(flat, cfg.lr, eps=cfg.adam_eps)


class Learner:
    """Online and target networks plus Adam state for S seeds; acts and updates in lockstep.

    Parameters live in one float32 ``[2, S, n]`` buffer: row 0 the online nets, row 1 the
    target nets (``params`` and ``target`` are torch views of it, per layer, in
    ``agents.qnet``'s layout). Viewed as ``[2S, n]``, one forward pass evaluates the online
    nets on ``obs`` and the target nets on ``next_obs`` together. The arithmetic is
    ``agents.mlp``'s fixed-order kernels (forward, backward, Adam), the TD target, loss and
    its gradient one numba pass, gradient clipping another: a seed's numbers are the same
    on every x86-64 CPU and in any lockstep group.

    Because a row of a pass depends only on its own input row, the learner computes each
    distinct value once: the candidate pass (``td_errors``) runs the online nets on the
    candidates' distinct observations (``agents.distinct_rows``) and the target nets only
    on slots whose values it has not held since the last target copy
    (``agents.target_cache``); an update made of candidates takes its rows of that pass, and
    any other update takes its target values from the same cache.
    ``shortcuts=False`` computes every pass in full instead (the reference the tests hold
    the shortcuts to, bit for bit).
    """

    def __init__(
        self,
        cfg: AgentConfig,
        seeds: Sequence[int],
        obs_dim: int,
        n_actions: int,
        shortcuts: bool = True,
        obs_shape: Sequence[int] | None = None,
    ) -> None:
        self.cfg = cfg
        self.shortcuts = shortcuts
        self.seeds = list(seeds)
        self.n_actions = n_actions
        n = len(self.seeds)
        self.net, self.shapes, online = build_network(cfg, self.seeds, obs_dim, n_actions, obs_shape)
        self._both = np.ascontiguousarray(np.stack([online, online]))  # [2, S, n]
        self._online, self._target_np = self._both[0], self._both[1]
        self._joint = self._both.reshape(2 * n, -1)
        self.both = torch.from_numpy(self._both)
        self.flat, self.target_flat = self.both[0], self.both[1]
        self.params = qnet.views(self.flat, self.shapes)
        self.target = qnet.views(self.target_flat, self.shapes)
        self.opt = _optimizer(cfg, self._online)
        self._grad = np.zeros_like(online)  # flat [S, n] gradient, rewritten every update
        self._gamma_np = gamma_powers(cfg.gamma, 1025).astype(np.float32)  # gamma ** k by lookup (k = stored steps)
        self._huber = cfg.loss == "huber"
        self.updates = 0
        self.last_loss: np.ndarray = np.zeros(n, np.float32)  # per-seed loss of the last update
        self.last_td: np.ndarray = np.zeros((n, cfg.batch_size), np.float32)  # |TD| [S, B] of the last update
        self._candidates: tuple[_Pass, np.ndarray | None] | None = None  # last td_errors pass, its ``where``
        self._target_cache = TargetCache(n, n_actions)

    # -- acting ---------------------------------------------------------------
    def q_values(self, obs: np.ndarray | Tensor) -> tuple[np.ndarray, np.ndarray]:
        """Online Q ``[S, N, A]`` and penultimate features ``[S, N, H]`` of ``obs [S, N, obs_dim]`` (float32 arrays)."""
        q, acts = self.net.forward(self._online, _np(obs))
        return q, acts[-1]

    def target_q_values(self, obs: np.ndarray | Tensor) -> np.ndarray:
        """Target-net Q ``[S, N, A]`` of ``obs [S, N, obs_dim]``."""
        return self.net.forward(self._target_np, _np(obs))[0]

    def _backward(self, acts: list[np.ndarray], grad_q: np.ndarray) -> None:
        """Every parameter's gradient into the flat gradient buffer, clipped (``agent.max_grad_norm``)."""
        self.net.backward(self._online, acts, grad_q, self._grad)
        # Each seed's [S, n] row clipped as clip_grad_norm_ on its own net.
        _clip_rows_kernel(self._grad, float(self.cfg.max_grad_norm))

    # -- learning -------------------------------------------------------------
    def _forward_pair(self, obs: np.ndarray, next_obs: np.ndarray) -> _Pass:
        """Online Q(obs), target Q(next_obs), online activations, online Q(next_obs) (Double DQN only)."""
        n = obs.shape[0]
        q_all, acts_all = self.net.forward(self._joint, np.concatenate([obs, next_obs]))
        q_next_online = (
            self.net.forward(self._online, next_obs)[0] if self.cfg.double else np.empty((1, 1, 1), np.float32)
        )
        return q_all[:n], q_all[n:], [a[:n] for a in acts_all], q_next_online

    def _fused_loss(
        self, q: np.ndarray, q_next: np.ndarray, q_next_online: np.ndarray, batch: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        grad_q = np.empty(q.shape, np.float32)
        td_abs = np.empty(q.shape[:2], np.float32)
        loss = np.empty(q.shape[0], np.float32)
        _td_loss_kernel(
            np.ascontiguousarray(q),
            np.ascontiguousarray(q_next),
            q_next_online,
            self.cfg.double,
            np.ascontiguousarray(batch.actions, np.int64),
            np.ascontiguousarray(batch.rewards, np.float32),
            np.ascontiguousarray(batch.steps, np.int32),
            np.ascontiguousarray(batch.terminated, np.bool_),
            np.ascontiguousarray(batch.weights, np.float32),
            self._gamma_np,
            self._huber,
            grad_q,
            td_abs,
            loss,
        )
        return grad_q, td_abs, loss

    def td_errors(self, batch: Any) -> np.ndarray:
        """``|Q(s, a) - y|`` ``[S, K]`` float32 for a sampler's candidate batch (no update).

        The forward pass is kept until the next :meth:`update`, which may take its rows from it.
        """
        fwd, where = self._candidate_forward(batch)
        self._candidates = fwd, where
        q, q_next, _, q_next_online = fwd
        td = self._fused_loss(q, q_next, q_next_online, batch)[1]
        self._check_finite(td, "TD error of a candidate")
        return td

    def _check_finite(self, values: np.ndarray, what: str) -> None:
        """Raise :class:`Diverged` if any of ``values`` ``[S, ...]`` is not finite."""
        if np.isfinite(values).all():
            return
        rows = values.reshape(values.shape[0], -1)
        s, j = np.argwhere(~np.isfinite(rows))[0]
        bad = rows[s, j]
        a = self.cfg
        raise Diverged(
            f"training diverged: seed {self.seeds[s]}'s {what} is {bad} at update {self.updates} "
            f"(agent.lr {a.lr:g}, agent.reward_scale {a.reward_scale:g}, agent.max_grad_norm {a.max_grad_norm:g}); "
            "a smaller agent.lr or agent.reward_scale keeps the values finite"
        )

    @staticmethod
    def _small_weights(weights: np.ndarray) -> np.ndarray:
        """The seeds (rows of ``weights`` ``[S, B]``) whose every weight is below :data:`SMALL_WEIGHT`."""
        w = np.asarray(weights)
        if w.size == 0:
            return np.zeros(0, np.int64)
        return np.flatnonzero(~(w.reshape(w.shape[0], -1).max(axis=1) >= SMALL_WEIGHT))

    def _check_moved(self, watched: np.ndarray, before: np.ndarray, weights: np.ndarray) -> None:
        """Raise :class:`Degenerate` for the first watched seed whose parameters this update left unchanged."""
        for i, s in enumerate(watched):
            if np.array_equal(self._online[s], before[i]):
                top = float(np.asarray(weights)[s].max())
                raise Degenerate(
                    f"training degenerate: seed {self.seeds[s]}'s update {self.updates} changed no parameter: every "
                    f"importance-sampling weight of its minibatch is below {SMALL_WEIGHT:g} (the largest {top:.3g}), "
                    "which scales the gradient below what float32 parameters can take; the priorities span too "
                    "much: a smaller sampler.alpha (or a larger sampler.eps) keeps learning going"
                )

    def _candidate_forward(self, batch: Any) -> tuple[_Pass, np.ndarray | None]:
        """:meth:`_forward_pair` over the candidates, each distinct value computed once.

        The online net runs on the candidates' distinct observations (:meth:`_online_candidates`;
        ``where`` says which activation row is whose, None when they are per candidate); the
        target values come from ``agents.target_cache`` where the batch carries slot
        generations, the target net running on the slots it misses.
        """
        obs, next_obs = _np(batch.obs), _np(batch.next_obs)
        if not self._cached(batch):
            return self._forward_pair(obs, next_obs), None
        q, acts, where = self._online_candidates(obs)
        q_next = self._target_values(batch, next_obs)
        q_next_online = (
            self.net.forward(self._online, next_obs)[0] if self.cfg.double else np.empty((1, 1, 1), np.float32)
        )
        return (q, q_next, acts, q_next_online), where

    def _cached(self, batch: Any) -> bool:
        """Whether the target values of ``batch`` may come from the cache (it carries slots and generations)."""
        return self.shortcuts and getattr(batch, "generations", None) is not None

    def _target_values(self, batch: Any, next_obs: np.ndarray) -> np.ndarray:
        """Target-net Q ``[S, K, A]`` of ``next_obs``: held values of the batch's slots, the target net run on the
        slots the cache misses (``agents.target_cache``)."""
        cache = self._target_cache
        n, k = next_obs.shape[0], next_obs.shape[1]
        indices = np.ascontiguousarray(batch.indices, np.int64)
        miss_k, n_miss, rows = cache.misses(
            indices, np.ascontiguousarray(batch.generations, np.int64), next_obs.reshape(n, k, -1)
        )
        if rows is not None:
            cache.store(self.net.forward(self._target_np, rows)[0], indices, miss_k, n_miss)
        return cache.read(indices)

    def _online_candidates(self, obs: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], np.ndarray | None]:
        """Online Q ``[S, K, A]`` of the candidates' observations, and the pass's activations.

        The pass runs on the distinct observations (``agents.distinct_rows``) when there are
        fewer than K: the activations are then over those rows and ``where`` [S, K] gives
        candidate j's row (None: the activations are per candidate); Q is read back per
        candidate.
        """
        rows, where = distinct_rows(obs, 1)
        if rows.shape[1] < obs.shape[1]:
            q_rows, acts = self.net.forward(self._online, rows)
            return _per_candidate([q_rows], where)[0], acts, where
        q, acts = self.net.forward(self._online, obs)
        return q, acts, None

    def _rows_of(self, kept: tuple[_Pass, np.ndarray | None], rows: np.ndarray) -> _Pass:
        """A candidate pass (and its ``where``, see :meth:`_online_candidates`) at ``rows`` [S, B] (positions
        along the candidates' axis), copied."""
        (q, q_next, acts, q_next_online), where = kept
        rows = np.ascontiguousarray(rows, np.int64)
        act_rows = rows if where is None else where[np.arange(rows.shape[0])[:, None], rows]
        values = [q, q_next] if not self.cfg.double else [q, q_next, q_next_online]
        picked = _pick([*acts, *values], [act_rows] * len(acts) + [rows] * len(values))
        n = len(acts)
        return picked[n], picked[n + 1], picked[:n], picked[n + 2] if self.cfg.double else q_next_online

    def _update_forward(self, batch: Any, candidate_rows: np.ndarray | None) -> _Pass:
        """The update's forward pass: rows of the candidates' pass when the batch is made of them, else the
        online net on the batch and the target values from the cache (:meth:`_target_values`).

        Exact, not an approximation: a row of a pass depends only on its input row
        (``agents.mlp``), and the networks have not changed since the candidates' pass.
        """
        kept, self._candidates = self._candidates, None
        if self._cached(batch) and candidate_rows is not None and kept is not None:
            return self._rows_of(kept, candidate_rows)
        obs, next_obs = _np(batch.obs), _np(batch.next_obs)
        if not self._cached(batch):
            return self._forward_pair(obs, next_obs)
        q, acts = self.net.forward(self._online, obs)
        q_next_online = (
            self.net.forward(self._online, next_obs)[0] if self.cfg.double else np.empty((1, 1, 1), np.float32)
        )
        return q, self._target_values(batch, next_obs), acts, q_next_online

    def update(self, batch: Any, candidate_rows: np.ndarray | None = None) -> np.ndarray:
        """One gradient step per seed on ``batch`` (fields ``[S, B, ...]``); returns ``|TD|`` ``[S, B]``.

        ``candidate_rows`` int64 ``[S, B]``: where ``batch`` is rows of the candidate batch of the
        last :meth:`td_errors` call (same networks since), their positions there; the forward
        pass is then taken from that call's (see :meth:`_update_forward`). Copies the online
        net into the target net every ``target_period`` updates when ``agent.target_unit`` is
        ``updates`` (with ``env_steps`` the training loop calls :meth:`sync_target`).
        """
        watched = self._small_weights(batch.weights)
        before = self._online[watched].copy() if watched.size else None
        q, q_next, acts, q_next_online = self._update_forward(batch, candidate_rows)
        grad_q, td_abs, loss = self._fused_loss(q, q_next, q_next_online, batch)
        self._check_finite(loss, "TD loss")
        self._backward(acts, grad_q)
        self.opt.step(self._grad)
        self.updates += 1
        if before is not None:
            self._check_moved(watched, before, batch.weights)
        if self.cfg.target_unit == "updates" and self.updates % self.cfg.target_period == 0:
            self.sync_target()
        self.last_loss = loss
        self.last_td = td_abs
        return td_abs

    def sync_target(self) -> None:
        """Copy every seed's online net into its target net."""
        self._target_np[...] = self._online
        self._target_cache.version += 1

    # -- persistence ----------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        return {
            "params": [p.clone() for p in self.params],
            "target": [p.clone() for p in self.target],
            "seeds": list(self.seeds),
            "hidden": list(self.cfg.hidden),
            "updates": self.updates,
            "adam_t": self.opt.t,
        }
