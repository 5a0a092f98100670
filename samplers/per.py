"""Proportional prioritized experience replay (Schaul et al. 2016).

The seed paper's section 2.2 and Table 3.1 steps 6-8: transition ``j`` is drawn
with probability ``P(j) = p_j / sum_k p_k`` where the stored priority is
``p_j = (|delta_j| + eps) ** alpha``; its importance-sampling weight is
``w_j = (N P(j)) ** -beta / max_k w_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from perdpp.samplers.base import GroupTdFn, Sampler, check_choice, check_int, check_real, check_td
from perdpp.samplers.batch import Batch
from perdpp.samplers.ieee_math import pow_scalar, power_of
from perdpp.samplers.registry import param, register
from perdpp.samplers.storage import GENERATION, RingStorage, gather_rows, touch_rows
from perdpp.samplers.sum_tree import SumTree, propagate, set_leaf, set_leaves, walk

_NORM_BUFFER, _NORM_BATCH = 0, 1


@dataclass(frozen=True)
class PERParams:
    """Parameters of ``per`` (config keys ``sampler.<field>``)."""

    alpha: float = param(0.6, "PER priority exponent (0 = uniform)", lo=0.0)
    beta0: float = param(0.4, "PER initial IS-weight exponent, annealed linearly to 1", lo=0.0, hi=1.0)
    beta_steps: int = param(50_000, "PER: sample calls over which beta anneals to 1", lo=1)
    eps: float = param(1e-6, "PER: priority = (|td| + eps) ** alpha", lo=0.0, lo_open=True)
    weight_norm: str = param(
        "buffer",
        "PER IS weights normalised by the largest weight any stored transition "
        "could get (buffer: smallest priority, from the min tree; Schaul et al.) or by the "
        "batch's largest",
        choices=("buffer", "batch"),
    )

    def __post_init__(self) -> None:
        check_real("alpha", self.alpha, low=0.0)
        check_real("beta0", self.beta0, low=0.0, high=1.0)
        check_int("beta_steps", self.beta_steps, low=1)
        check_real("eps", self.eps, low=0.0)
        check_choice("weight_norm", self.weight_norm, ("buffer", "batch"))


#: Below ``exp(709)`` (8.218e307), where ``ieee_math.power_of`` saturates: only a capacity-1 tree gets this far.
_BELOW_SATURATION = 8.2e307


def annealed_beta(params: PERParams, calls: int) -> float:
    """IS exponent for the ``calls``-th sample (from 0): ``beta0`` annealed linearly to 1 over ``beta_steps``."""
    frac = min(1.0, calls / params.beta_steps)
    return params.beta0 + (1.0 - params.beta0) * frac


def max_priority(capacity: int) -> float:
    """The largest priority a slot may hold: every leaf at it still sums to a finite float64 total (an overflow
    would make every draw land on one slot), and it lies below where the stored pow saturates (about 8.22e307,
    ``exp(ieee_math.EXP_HIGH)``), so a priority that saturated is refused, never stored as the cap. O(1)."""
    return min(float(np.finfo(np.float64).max) / (2.0 * capacity), _BELOW_SATURATION)


def unsaturated_priority(td: float, eps: float, alpha: float) -> float:
    """``(|td| + eps) ** alpha`` in plain float64, ``inf`` past the largest float: the value an overflow error
    reports (the stored priorities' pow saturates near 8e307). O(1)."""
    with np.errstate(over="ignore"):
        return float(np.power(abs(float(td)) + eps, alpha))


@njit(cache=True)
def on_add_kernel(sums, mins, offsets, depth, groups, slots, max_prio):
    """New transitions get their group's running maximum priority. O(N depth 8)."""
    n = slots.shape[0]
    for k in range(n):
        set_leaf(sums, mins, offsets, depth, groups[k], slots[k], max_prio[groups[k]])
    propagate(sums, mins, offsets, depth, groups, slots, n)


# error_model="numpy" here and in _sample_kernel: no zero-divisor check inside the weights' pow (the divisors
# are positive), so that loop vectorises.
@njit(cache=True, error_model="numpy")
def draw_kernel(sums, mins, offsets, depth, u, beta, norm, out_idx, out_p, out_w):
    """Stratified PER draw over the trees alone (no storage): slots, priorities, IS weights.

    ``u`` float64 [S, B] uniforms in [0, 1); draw ``k`` of group ``s`` targets
    ``(k + u[s, k]) * total_s / B`` (B equal strata of the total). Outputs are
    [S, B]: ``out_idx`` int64 the drawn leaves, ``out_p`` float64 their
    priorities, ``out_w`` float32 their IS weights ``(p_j / p_min) ** -beta``
    (see :meth:`PERSampler.is_weights`; ``p_min`` is the min-tree root for
    ``norm == 0``, the batch minimum for ``norm == 1``). The power is
    ``samplers.ieee_math``'s, in float64, rounded once to float32. Returns the first group
    whose total priority is not positive, or -1,
    and the walk's touch sum. O(S B 8 depth), no allocation but the targets.
    """
    num_groups, b = u.shape
    targets = np.empty((num_groups, b), dtype=np.float64)
    for s in range(num_groups):
        total = sums[s, 0]
        if not total > 0.0:
            return s, 0.0
        seg = total / b
        for k in range(b):
            targets[s, k] = (k + u[s, k]) * seg
    touch = walk(sums, offsets, depth, targets, out_idx)
    leaf_off = offsets[depth]
    neg_beta = -beta
    for s in range(num_groups):
        p_min = mins[s, 0] if norm == 0 else np.inf
        for k in range(b):
            p = sums[s, leaf_off + out_idx[s, k]]
            out_p[s, k] = p
            if norm == 1 and p < p_min:
                p_min = p
        inv = 1.0 / p_min
        for k in range(b):
            out_w[s, k] = np.float32(pow_scalar(out_p[s, k] * inv, neg_beta))
    return -1, touch


@njit(cache=True, error_model="numpy")
def _sample_kernel(
    sums,
    mins,
    offsets,
    depth,
    u,
    beta,
    norm,
    obs_rec,
    rec,
    reward_col,
    meta,
    d,
    out_idx,
    out_p,
    out_w,
    out_obs,
    out_act,
    out_rew,
    out_nobs,
    out_term,
    out_steps,
    out_gen,
):
    """:func:`draw_kernel` with the data gather fused in.

    Outputs as :func:`draw_kernel`, plus the gathered rows (obs ``[S, B, D]``) read from the
    storage's ``obs_rec``, ``rec``, ``reward_col``, ``meta`` (either layout, :func:`~samplers.storage.gather_rows`).
    Returns the first group whose total priority is not positive, or -1, and
    the touch-pass sum (returned so the compiler cannot drop those loads).
    O(S B (8 depth + D)).
    """
    bad, touch = draw_kernel(sums, mins, offsets, depth, u, beta, norm, out_idx, out_p, out_w)
    if bad >= 0:
        return bad, touch
    touch += touch_rows(obs_rec, rec, reward_col, meta, out_idx)
    gather_rows(
        obs_rec, rec, reward_col, meta, d, out_idx, out_obs, out_act, out_rew, out_nobs, out_term, out_steps, out_gen
    )
    return -1, touch


@njit(cache=True)
def update_kernel(sums, mins, offsets, depth, meta, size, check_gen, indices, generations, td, prio, max_prio):
    """Set priorities ``prio = (td + eps) ** alpha`` (computed by the caller) of ``indices``
    [S, B] and propagate.

    Validates everything first (returns ``(1, flat_pos)`` for a NaN/inf/negative
    td, ``(2, flat_pos)`` for an index outside ``[0, size_s)``) so a rejected call
    changes nothing. With ``check_gen`` a slot whose generation differs from
    ``generations`` (overwritten since sampling) is skipped. Updates the running
    maximum ``max_prio`` [S]. Returns ``(0, applied)``. O(S B depth 8).
    """
    num_groups, b = indices.shape
    for s in range(num_groups):
        for k in range(b):
            v = td[s, k]
            if not (np.isfinite(v) and v >= 0.0):
                return 1, s * b + k
            i = indices[s, k]
            if i < 0 or i >= size[s]:
                return 2, s * b + k
    n = num_groups * b
    groups = np.empty(n, dtype=np.int64)
    leaves = np.empty(n, dtype=np.int64)
    applied = 0
    for s in range(num_groups):
        for k in range(b):
            pos = s * b + k
            i = indices[s, k]
            groups[pos] = s
            if check_gen and meta[s, i, GENERATION] != generations[s, k]:
                leaves[pos] = -1
                continue
            p = prio[s, k]
            set_leaf(sums, mins, offsets, depth, s, i, p)
            if p > max_prio[s]:
                max_prio[s] = p
            leaves[pos] = i
            applied += 1
    propagate(sums, mins, offsets, depth, groups, leaves, n)
    return 0, applied


@register("per")
class PERSampler(Sampler):
    """Proportional PER over a float64 sum tree (fan-out 8) and min tree.

    Sampling is stratified: the total priority is cut into ``B`` equal
    segments and one draw is made in each. New transitions get the running
    maximum priority (initially 1), so each is likely to be replayed at least
    once. Weights follow :class:`PERParams.weight_norm`. ``beta`` for the
    ``t``-th call (from 0) is ``beta0 + (1 - beta0) * min(1, t / beta_steps)``.
    ``td_fn`` is ignored (see ``per_dpp``). ``update_priorities`` rejects NaN,
    inf and negative values (pass ``|delta|``) and skips slots overwritten since
    they were sampled when given their generations.

    Cost: sample O(B (8 log_8 C + D)), update O(B 8 log_8 C), add O(N 8 log_8 C).

    Parameters: see :class:`PERParams`.
    """

    source = "Schaul et al. 2016, proportional"

    Params = PERParams

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: PERParams) -> None:
        super().__init__(storage, rngs, params)
        self.tree = SumTree(storage.num_groups, storage.capacity)
        self.max_prio = np.ones(storage.num_groups, dtype=np.float64)
        self._max_prio_allowed = max_priority(storage.capacity)
        self._norm = _NORM_BUFFER if params.weight_norm == "buffer" else _NORM_BATCH
        self.beta = float(params.beta0)

    # priorities ------------------------------------------------------------------

    def on_add(self, groups: np.ndarray, slots: np.ndarray) -> None:
        t = self.tree
        on_add_kernel(t.sums, t.mins, t.offsets, t.depth, groups, slots, self.max_prio)

    def update_priorities(self, indices: np.ndarray, generations: np.ndarray | None, td_errors: np.ndarray) -> int:
        t = self.tree
        check_gen = generations is not None
        gens = generations if check_gen else indices
        # abs() only keeps numpy quiet on bad input: the kernel rejects any
        # negative/NaN/inf td (checking td itself) before it writes anything.
        base = np.abs(td_errors) + self.params.eps
        prio = power_of(base, self.params.alpha, base.dtype)
        # A negative td is left to the kernel, whose error names it (its |td| may also overflow).
        if (
            prio.size
            and not prio.max() <= self._max_prio_allowed
            and np.isfinite(td_errors).all()
            and (td_errors >= 0).all()
        ):
            worst = np.unravel_index(int(np.argmax(prio)), prio.shape)
            raise ValueError(
                f"update_priorities: td {td_errors[worst]!r} gives priority "
                f"{unsaturated_priority(td_errors[worst], self.params.eps, self.params.alpha):.3g}, which "
                f"would overflow the sum tree (at most {self._max_prio_allowed:.3g} per slot with "
                f"capacity {self.storage.capacity}); the TD errors have diverged"
            )
        code, info = update_kernel(
            t.sums,
            t.mins,
            t.offsets,
            t.depth,
            self.storage.meta,
            self.storage.size,
            check_gen,
            indices,
            gens,
            td_errors,
            prio,
            self.max_prio,
        )
        if code == 1:
            check_td(td_errors)  # builds the message
        if code == 2:
            raise ValueError(f"update_priorities: index out of the filled range at flat position {info}")
        return int(info)

    def priorities(self, indices: np.ndarray) -> np.ndarray:
        """Stored priorities float64 [S, B] of slots ``indices`` [S, B]."""
        leaves = self.tree.sums[:, self.tree.offsets[self.tree.depth] :]
        return np.take_along_axis(leaves, indices, axis=1)

    # sampling --------------------------------------------------------------------

    def _next_beta(self) -> float:
        self.beta = annealed_beta(self.params, self.samples)
        self.samples += 1
        return self.beta

    def weight_exponent(self) -> float:
        return self.beta

    def is_weights(self, prio: np.ndarray, beta: float) -> np.ndarray:
        """IS weights float32 [S, B] of transitions with priorities ``prio`` [S, B].

        (The sampling kernel computes the same inline; this is the reference.)

        ``w_j / max w = (N P(j)) ** -beta / (N P_min) ** -beta = (p_j / p_min) ** -beta``:
        ``N`` and the total cancel, which avoids the tiny ``P_min`` that breaks
        implementations computing ``(N P) ** -beta`` directly. ``p_min`` is the
        min-tree root (weight_norm="buffer") or the batch minimum ("batch").
        """
        if self._norm == _NORM_BUFFER:
            p_min = self.tree.mins[:, :1]
        else:
            p_min = prio.min(axis=1, keepdims=True)
        return power_of(prio / p_min, -beta, np.float32)

    def _draw(self, count: int, beta: float) -> tuple[Batch, np.ndarray]:
        """``count`` stratified PER draws per group, gathered, with IS weights; and their priorities."""
        st = self.storage
        t = self.tree
        u = self._uniforms(count)
        out = st.empty_batch(st.num_groups, count)
        prio = np.empty((st.num_groups, count), dtype=np.float64)
        bad, _ = _sample_kernel(
            t.sums,
            t.mins,
            t.offsets,
            t.depth,
            u,
            beta,
            self._norm,
            st.obs_rec,
            st.rec,
            st.reward_col,
            st.meta,
            st.obs_dim,
            out.indices,
            prio,
            out.weights,
            out.obs,
            out.actions,
            out.rewards,
            out.next_obs,
            out.terminated,
            out.steps,
            out.generations,
        )
        if bad >= 0:
            raise ValueError(f"group {bad} has zero total priority (eps = 0 and all |td| = 0?)")
        return st.shape_obs(out), prio

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        self._check_can_sample(batch_size, distinct=False)
        return self._draw(batch_size, self._next_beta())[0]

    def stats(self) -> dict:
        return {
            "samples": self.samples,
            "beta": self.beta,
            "max_priority": self.max_prio.copy(),
            "total_priority": self.tree.total(),
        }


__all__ = ["PERParams", "PERSampler", "set_leaves"]
