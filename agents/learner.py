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

from perdpp.agents import mkl_mlp, qnet
from perdpp.agents.config import AgentConfig
from perdpp.agents.distinct_rows import distinct_rows
from perdpp.agents.target_cache import BLOCK, TargetCache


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


@njit(cache=True, nogil=True)
def _td_loss_kernel(q, q_next, q_next_online, double, actions, rewards, steps, terminated, weights, gamma_pow,
                    huber, grad_q, td_abs, loss):  # pragma: no cover - numba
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


@njit(cache=True, nogil=True)
def _sum_squares_in_order(grads, s):  # pragma: no cover - numba
    """Sum of squares (float64) of seed ``s``'s gradients, layer by layer, row by row: the norm the clip uses."""
    sq = 0.0
    for g in grads:
        for i in range(g.shape[1]):
            for j in range(g.shape[2]):
                sq += np.float64(g[s, i, j]) * np.float64(g[s, i, j])
    return sq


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
    row by row: :func:`_sum_squares_in_order`'s order). When a vectorised sum of the same terms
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
def _flatten_kernel(grads, out):  # pragma: no cover - numba
    """Copy per-layer gradients ``[S, r, c]`` into the flat ``[S, n]`` row of each seed (the parameters' layout)."""
    for s in range(out.shape[0]):
        row = out[s]
        k = 0
        for g in grads:
            cols = g.shape[2]
            for i in range(g.shape[1]):
                src = g[s, i]
                dst = row[k:k + cols]
                for j in range(cols):
                    dst[j] = src[j]
                k += cols


def _flatten_clip_kernel(grads: tuple[np.ndarray, ...], max_norm: float, out: np.ndarray) -> None:
    """Per-layer gradients into the flat ``[S, n]`` rows, clipped per seed (:func:`_clip_rows_kernel`)."""
    _flatten_kernel(grads, out)
    _clip_rows_kernel(out, max_norm)


@njit(cache=True, nogil=True)
def _flatten_clip_in_order(grads, max_norm, out):  # pragma: no cover - numba
    """Reference for :func:`_flatten_clip_kernel`: always the in-order sum of squares, computed per layer."""
    n_seeds = out.shape[0]
    for s in range(n_seeds):
        sq = _sum_squares_in_order(grads, s)
        scale = 1.0
        if max_norm > 0.0:
            scale = min(1.0, max_norm / (np.sqrt(sq) + 1e-6))
        k = 0
        for g in grads:
            for i in range(g.shape[1]):
                for j in range(g.shape[2]):
                    out[s, k] = np.float32(g[s, i, j] * scale)
                    k += 1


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


def _t(a: np.ndarray) -> Tensor:
    """Zero-copy view of a numpy array (copies only if it is not contiguous)."""
    return torch.from_numpy(np.ascontiguousarray(a))


#: One forward pass over a batch: online Q(obs), target Q(next_obs), online activations, online Q(next_obs)
#: (Double DQN only, else a [1, 1, 1] placeholder).
_Pass = tuple[Tensor, Tensor, list[Tensor], np.ndarray]


def _pick(tensors: Sequence[Tensor], rows: Sequence[np.ndarray]) -> list[Tensor]:
    """``t[s, r[s, b]]`` of every float32 ``[S, K, C]`` tensor ``t`` with its rows ``r`` int64 ``[S, B]``, as new
    ``[S, B, C]`` tensors (one kernel call for them all)."""
    srcs = tuple([np.ascontiguousarray(t.numpy()) for t in tensors])
    outs = tuple([np.empty((r.shape[0], r.shape[1], a.shape[2]), np.float32) for a, r in zip(srcs, rows)])
    _pick_rows_kernel(srcs, tuple(rows), outs)
    return [torch.from_numpy(o) for o in outs]


def _per_candidate(tensors: Sequence[Tensor], where: np.ndarray | None) -> list[Tensor]:
    """Tensors over a pass's distinct rows read back per candidate (``where`` [S, K]); as they are if None."""
    return list(tensors) if where is None else _pick(tensors, [where] * len(tensors))


class Learner:
    """Online and target networks plus Adam state for S seeds; acts and updates in lockstep.

    Parameters live in one ``[2, S, n]`` buffer: row 0 the online nets, row 1 the target
    nets. Viewed as ``[2S, ...]`` layers, one batched forward evaluates the online nets on
    ``obs`` and the target nets on ``next_obs`` together; the TD target, loss and its
    gradient are one numba pass; the backward pass is hand-written (``agents.qnet``); Adam
    is PyTorch's fused kernel on the flat online row. No tensor requires grad, so autograd
    records nothing (no ``no_grad`` context is needed on the hot path). A candidate pass
    (``td_errors``) runs the online nets on the candidates' distinct observations
    (``agents.distinct_rows``) and the target nets only on slots whose values it has not
    held since the last target copy (``agents.target_cache``).

    Where torch runs on MKL, the forward and backward passes make torch's MKL calls
    directly (``agents.mkl_mlp``: one dispatch per pass). The first pass of every network
    and input shape, and the first backward pass of every batch shape, is also run by
    ``agents.qnet`` and compared bit for bit; on any difference qnet does every pass of
    the run from then on.
    """

    def __init__(self, cfg: AgentConfig, seeds: Sequence[int], obs_dim: int, n_actions: int) -> None:
        self.cfg = cfg
        self.seeds = list(seeds)
        self.n_actions = n_actions
        n = len(self.seeds)
        self.shapes = qnet.param_shapes(obs_dim, cfg.hidden, n_actions)
        online = qnet.init_flat(self.seeds, obs_dim, cfg.hidden, n_actions)
        self.both = torch.stack([online, online.clone()]).contiguous()  # [2, S, n]
        self.flat, self.target_flat = self.both[0], self.both[1]
        self.params = qnet.views(self.flat, self.shapes)
        self.target = qnet.views(self.target_flat, self.shapes)
        self.joint = qnet.views(self.both.view(2 * n, -1), self.shapes)  # [2S, ...]: online then target
        both_np = self.both.numpy()
        self._flat_np = {id(self.params): both_np[0], id(self.target): both_np[1],
                         id(self.joint): both_np.reshape(2 * n, -1)}
        self._engine = mkl_mlp.MklMlp(self.shapes, 2 * n) if mkl_mlp.available() else None
        self._checked: set[tuple[int, ...]] = set()  # pass shapes compared with qnet
        self.opt = qnet.FlatAdam(self.flat, cfg.lr, eps=cfg.adam_eps)
        self._grad = torch.zeros_like(self.flat)  # flat [S, n] gradient, rewritten every update
        self._grad_np = self._grad.numpy()
        # gamma ** k by lookup (k = stored steps).
        self._gamma_pow = torch.pow(torch.tensor(cfg.gamma, dtype=torch.float64), torch.arange(1025)).float()
        self._gamma_np = self._gamma_pow.numpy()
        self._huber = cfg.loss == "huber"
        self.updates = 0
        self.last_loss: np.ndarray = np.zeros(n, np.float32)  # per-seed loss of the last update
        self.last_td: np.ndarray = np.zeros((n, cfg.batch_size), np.float32)  # |TD| [S, B] of the last update
        self._candidates: tuple[_Pass, np.ndarray | None] | None = None  # last td_errors pass, its ``where``
        self._reuse_rows: bool | None = None  # may update() take rows of it (None: not yet checked)
        # Target-net values of candidate slots between target copies, and the miss-block sizes checked.
        self._target_cache: TargetCache | None = TargetCache(n, n_actions)
        self._trusted_blocks: set[int] = set()
        # Row counts of candidate passes over the distinct observations checked (None: such passes are off).
        self._trusted_distinct: set[int] | None = set()

    # -- acting ---------------------------------------------------------------
    def q_values(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """Online Q ``[S, N, A]`` and penultimate features ``[S, N, H]`` of ``obs [S, N, obs_dim]``."""
        q, acts = self._forward(self.params, obs)
        return q, acts[-1]

    def _forward(self, params: list[Tensor], x: Tensor) -> tuple[Tensor, list[Tensor]]:
        """``qnet.forward(params, x)`` (``params`` one of the learner's three views), through MKL where it can."""
        eng = self._engine
        if eng is None or not eng.handles(x.shape[1]):
            return qnet.forward(params, x)
        xn = np.ascontiguousarray(x.numpy())
        q, acts = eng.forward(self._flat_np[id(params)], xn)
        key = (id(params), *x.shape)
        if key not in self._checked:
            ref_q, ref_acts = qnet.forward(params, x)
            if not (torch.equal(q, ref_q) and all(torch.equal(a, b) for a, b in zip(acts, ref_acts))):
                self._engine = None
                return ref_q, ref_acts
            self._checked.add(key)
        return q, acts

    def _backward(self, acts: list[Tensor], grad_q: np.ndarray) -> None:
        """The gradients of ``qnet.backward`` into the flat gradient buffer, clipped (``agent.max_grad_norm``)."""
        eng = self._engine
        max_norm = float(self.cfg.max_grad_norm)
        if eng is not None and eng.handles(grad_q.shape[1]):
            eng.backward(self._flat_np[id(self.params)], [np.ascontiguousarray(a.numpy()) for a in acts], grad_q,
                         self._grad_np)
            key = (-1, *grad_q.shape)
            if key not in self._checked:  # qnet's gradients replace the engine's; equal, or qnet from now on
                got = self._grad_np.copy()
                grads = qnet.backward(self.params, acts, torch.from_numpy(grad_q))
                _flatten_kernel(tuple(g.numpy() for g in grads), self._grad_np)
                if np.array_equal(got.view(np.int32), self._grad_np.view(np.int32)):
                    self._checked.add(key)
                else:
                    self._engine = None
        else:
            grads = qnet.backward(self.params, acts, torch.from_numpy(grad_q))
            _flatten_kernel(tuple(g.numpy() for g in grads), self._grad_np)
        # Each seed's [S, n] row clipped as clip_grad_norm_ on its own net.
        _clip_rows_kernel(self._grad_np, max_norm)

    # -- learning -------------------------------------------------------------
    def _forward_pair(self, obs: Tensor, next_obs: Tensor) -> _Pass:
        """Online Q(obs), target Q(next_obs), online activations, online Q(next_obs) (Double DQN only)."""
        n = obs.shape[0]
        q_all, acts_all = self._forward(self.joint, torch.cat([obs, next_obs]))
        q_next_online = (self._forward(self.params, next_obs)[0].numpy() if self.cfg.double
                         else np.empty((1, 1, 1), np.float32))
        return q_all[:n], q_all[n:], [a[:n] for a in acts_all], q_next_online

    def _fused_loss(self, q: Tensor, q_next: Tensor, q_next_online: np.ndarray, batch: Any
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        grad_q = np.empty(q.shape, np.float32)
        td_abs = np.empty(q.shape[:2], np.float32)
        loss = np.empty(q.shape[0], np.float32)
        _td_loss_kernel(q.numpy(), q_next.numpy(), q_next_online, self.cfg.double,
                        np.ascontiguousarray(batch.actions, np.int64), np.ascontiguousarray(batch.rewards, np.float32),
                        np.ascontiguousarray(batch.steps, np.int32), np.ascontiguousarray(batch.terminated, np.bool_),
                        np.ascontiguousarray(batch.weights, np.float32), self._gamma_np, self._huber, grad_q, td_abs,
                        loss)
        return grad_q, td_abs, loss

    def td_errors(self, batch: Any) -> np.ndarray:
        """``|Q(s, a) - y|`` ``[S, K]`` float32 for a sampler's candidate batch (no update).

        The forward pass is kept until the next :meth:`update`, which may take its rows from it.
        """
        fwd, where = self._candidate_forward(batch)
        self._candidates = fwd, where
        q, q_next, _, q_next_online = fwd
        return self._fused_loss(q, q_next, q_next_online, batch)[1]

    def _candidate_forward(self, batch: Any) -> tuple[_Pass, np.ndarray | None]:
        """:meth:`_forward_pair` over the candidates, the target net run only on slots its cache misses.

        The online net runs on the candidates' distinct observations (:meth:`_online_candidates`;
        ``where`` says which activation row is whose, None when they are per candidate); the
        target values come from ``agents.target_cache``. The first pass of every miss-block
        size is compared with a full pass bit for bit; if one differs, the cache is dropped
        and every later pass is a full one.
        """
        obs, next_obs = _t(batch.obs), _t(batch.next_obs)
        cache = self._target_cache
        if cache is None or getattr(batch, "generations", None) is None:
            return self._forward_pair(obs, next_obs), None
        n, k = obs.shape[0], obs.shape[1]
        indices = np.ascontiguousarray(batch.indices, np.int64)
        miss_k, n_miss, rows = cache.misses(indices, np.ascontiguousarray(batch.generations, np.int64),
                                            next_obs.numpy().reshape(n, k, -1))
        q, acts, where = self._online_candidates(obs)
        if rows is not None:
            cache.store(self._forward(self.target, torch.from_numpy(rows))[0].numpy(), indices, miss_k, n_miss)
        q_next = torch.from_numpy(cache.read(indices))
        q_next_online = (self._forward(self.params, next_obs)[0].numpy() if self.cfg.double
                         else np.empty((1, 1, 1), np.float32))
        block = 0 if rows is None else rows.shape[1]
        if block not in self._trusted_blocks:
            full = self._forward_pair(obs, next_obs)
            if not (torch.equal(full[0], q) and torch.equal(full[1], q_next)
                    and all(torch.equal(a, b) for a, b in zip(full[2], _per_candidate(acts, where)))):
                self._target_cache = None
                return full, None
            self._trusted_blocks.add(block)
        return (q, q_next, acts, q_next_online), where

    def _online_candidates(self, obs: Tensor) -> tuple[Tensor, list[Tensor], np.ndarray | None]:
        """Online Q ``[S, K, A]`` of the candidates' observations, and the pass's activations.

        The pass runs on the distinct observations (``agents.distinct_rows``) when there are
        fewer than K: the activations are then over those rows and ``where`` [S, K] gives
        candidate j's row (None: the activations are per candidate); Q is read back per
        candidate. The first pass of every distinct-row count is compared with a pass over
        all K rows bit for bit; on any difference every later pass runs over all K.
        """
        trusted = self._trusted_distinct
        if trusted is not None:
            rows, where = distinct_rows(np.ascontiguousarray(obs.numpy()), BLOCK)
            m = rows.shape[1]
            if m < obs.shape[1]:
                q_rows, acts = self._forward(self.params, torch.from_numpy(rows))
                q = _per_candidate([q_rows], where)[0]
                if m in trusted:
                    return q, acts, where
                ref_q, ref_acts = self._forward(self.params, obs)
                if torch.equal(q, ref_q) and all(torch.equal(a, b) for a, b in zip(_per_candidate(acts, where),
                                                                                   ref_acts)):
                    trusted.add(m)
                    return q, acts, where
                self._trusted_distinct = None
                return ref_q, ref_acts, None
        q, acts = self._forward(self.params, obs)
        return q, acts, None

    def _rows_of(self, kept: tuple[_Pass, np.ndarray | None], rows: np.ndarray) -> _Pass:
        """A candidate pass (and its ``where``, see :meth:`_online_candidates`) at ``rows`` [S, B] (positions
        along the candidates' axis), copied."""
        (q, q_next, acts, q_next_online), where = kept
        rows = np.ascontiguousarray(rows, np.int64)
        act_rows = rows if where is None else where[np.arange(rows.shape[0])[:, None], rows]
        values = [q, q_next] if not self.cfg.double else [q, q_next, torch.from_numpy(q_next_online)]
        picked = _pick([*acts, *values], [act_rows] * len(acts) + [rows] * len(values))
        n = len(acts)
        return (picked[n], picked[n + 1], picked[:n],
                picked[n + 2].numpy() if self.cfg.double else q_next_online)

    def _update_forward(self, batch: Any, candidate_rows: np.ndarray | None
                        ) -> _Pass:
        """The update's forward pass: rows of the candidates' pass when the batch is made of them, else fresh.

        A row of a batched matrix product does not depend on the other rows where the BLAS
        kernel sums each row the same way whatever the row count; that is checked, not
        assumed: the first time, both are computed and compared bit for bit, and rows are only
        reused from then on if they were equal (the shapes never change within a run).
        """
        kept, self._candidates = self._candidates, None
        if candidate_rows is None or kept is None or self._reuse_rows is False:
            return self._forward_pair(_t(batch.obs), _t(batch.next_obs))
        rows = self._rows_of(kept, candidate_rows)
        if self._reuse_rows is None:
            fresh = self._forward_pair(_t(batch.obs), _t(batch.next_obs))
            self._reuse_rows = (all(torch.equal(a, b) for a, b in zip(rows[:2], fresh[:2]))
                                and all(torch.equal(a, b) for a, b in zip(rows[2], fresh[2]))
                                and (not self.cfg.double or np.array_equal(rows[3], fresh[3])))
            return fresh
        return rows

    def update(self, batch: Any, candidate_rows: np.ndarray | None = None) -> np.ndarray:
        """One gradient step per seed on ``batch`` (fields ``[S, B, ...]``); returns ``|TD|`` ``[S, B]``.

        ``candidate_rows`` int64 ``[S, B]``: where ``batch`` is rows of the candidate batch of the
        last :meth:`td_errors` call (same networks since), their positions there; the forward
        pass is then taken from that call's (see :meth:`_update_forward`). Copies the online
        net into the target net every ``target_period`` updates.
        """
        q, q_next, acts, q_next_online = self._update_forward(batch, candidate_rows)
        grad_q, td_abs, loss = self._fused_loss(q, q_next, q_next_online, batch)
        self._backward(acts, grad_q)
        self.opt.step(self._grad)
        self.updates += 1
        if self.updates % self.cfg.target_period == 0:
            self.target_flat.copy_(self.flat)
            if self._target_cache is not None:
                self._target_cache.version += 1
        self.last_loss = loss
        self.last_td = td_abs
        return td_abs

    # -- persistence ----------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        return {"params": [p.clone() for p in self.params], "target": [p.clone() for p in self.target],
                "seeds": list(self.seeds), "hidden": list(self.cfg.hidden), "updates": self.updates,
                "adam_t": self.opt.t}
