"""Prioritized replay (PER), PER-DPP, LaBER and PER-LaBER inside Stable-Baselines3's DQN.

Four ``ReplayBuffer`` subclasses and a ``DQN`` subclass that uses them::

    from perdpp.integrations.sb3 import PERDQN, PERDPPReplayBuffer

    model = PERDQN("MlpPolicy", "CartPole-v1", replay_buffer_class=PERDPPReplayBuffer,
                   replay_buffer_kwargs=dict(alpha=0.6, candidate_multiple=4))
    model.learn(50_000)

The buffers keep SB3's own arrays (so ``n_envs``, observation dtypes,
``handle_timeout_termination``, ``VecNormalize`` and ``save_replay_buffer``
behave as in SB3) and choose which slots to replay with the suite's kernels
(:mod:`perdpp.samplers.index_sampler`: sum tree, stratified draws, greedy
MAP, LaBER's subsample). Slot ``pos * n_envs + env`` is the transition SB3
stored at ``[pos, env]``. ``sample`` returns SB3's ``ReplayBufferSamples``
fields plus ``weights`` (IS weights, float32 ``[B, 1]``) and ``indices`` (the
slots, int64 ``[B]``) for :meth:`PERReplayBuffer.update_priorities`. LaBER's weights
(:class:`LaBERReplayBuffer`, :class:`PERLaBERReplayBuffer`) are not
normalised by their maximum and may exceed 1; nothing here clips them.

:class:`PERDQN` multiplies the per-sample Huber loss by the weights and writes
``|TD|`` back as priorities after every gradient step. For PER-DPP's
candidate refresh (``refresh="candidates"``, the paper's order: fresh
priorities for all K candidates before the DPP stage), and for LaBER's and
PER-LaBER's scoring of their candidates, the buffer needs a TD function;
``PERDQN`` attaches one built from its online and target networks,
and re-attaches it after ``load`` and ``load_replay_buffer`` (a function
cannot be pickled with the buffer).

The buffer parameters are those of the samplers (``samplers.param_defaults("per")``,
``("per_dpp")``, ``("laber")`` and ``("per_laber")``); ``seed`` seeds the
buffer's generator (default: drawn from numpy's global generator, which SB3's
``seed=`` sets).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize
from torch.nn import functional as F

from perdpp.samplers import PERDPPIndexSampler, PERIndexSampler, transition_features
from perdpp.samplers.features import standardise_rows
from perdpp.samplers.index_sampler import LaBERIndexSampler, PERLaBERIndexSampler, PERRankIndexSampler, SlotTdFn
from perdpp.samplers.registry import build_params


class PrioritizedReplayBufferSamples(ReplayBufferSamples):
    """SB3's ``ReplayBufferSamples`` (an instance of it: its six fields, as a tuple), with the IS ``weights``
    float32 [B, 1] and the slots ``indices`` int64 [B] as attributes."""

    weights: th.Tensor
    indices: np.ndarray

    def __new__(
        cls,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        dones: th.Tensor,
        rewards: th.Tensor,
        discounts: th.Tensor | None,
        weights: th.Tensor,
        indices: np.ndarray,
    ) -> PrioritizedReplayBufferSamples:
        self = super().__new__(cls, observations, actions, next_observations, dones, rewards, discounts)
        self.weights = weights
        self.indices = indices
        return self

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (*self, self.weights, self.indices))


#: Candidate samples (``PrioritizedReplayBufferSamples``) -> their |TD| float [K].
TdFn = Callable[[PrioritizedReplayBufferSamples], np.ndarray]

# Batches sampled with no priority update in between after which the buffer
# warns that the algorithm is not a prioritized one (plain DQN ignores weights).
_UNUPDATED_WARN = 100


def _check_spaces(
    owner: str, observation_space: spaces.Space, action_space: spaces.Space, optimize_memory_usage: bool
) -> None:
    if isinstance(observation_space, spaces.Dict):
        raise ValueError(
            f"{owner} takes the observation spaces SB3's ReplayBuffer stores (Box, Discrete, MultiDiscrete, "
            "MultiBinary), not Dict; flatten it first (gymnasium.wrappers.FlattenObservation)"
        )
    if not isinstance(observation_space, (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)):
        raise ValueError(
            f"{owner} takes the observation spaces SB3's ReplayBuffer stores (Box, Discrete, MultiDiscrete, "
            f"MultiBinary), got {type(observation_space).__name__}"
        )
    if not isinstance(action_space, (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)):
        raise ValueError(
            f"{owner} takes the action spaces SB3's ReplayBuffer stores (Box, Discrete, MultiDiscrete, "
            f"MultiBinary), got {action_space}"
        )
    if optimize_memory_usage:
        raise ValueError(
            f"{owner} does not support optimize_memory_usage=True (obs and next_obs share slots, so a "
            "slot's priority would belong to two transitions); pass optimize_memory_usage=False"
        )


class PERReplayBuffer(NStepReplayBuffer):
    """SB3 replay buffer with proportional prioritized sampling (Schaul et al. 2016).

    A ``NStepReplayBuffer`` (itself a ``ReplayBuffer``), as SB3's algorithms build for
    ``n_steps > 1``; with ``n_steps=1``, the default, it samples one-step transitions as
    ``ReplayBuffer`` does.

    Keyword parameters after SB3's: ``alpha``, ``beta0``, ``beta_steps``,
    ``eps``, ``weight_norm`` (see :class:`perdpp.samplers.per.PERParams`),
    ``seed``, and ``n_steps``/``gamma`` (n-step returns, as SB3's ``NStepReplayBuffer``
    computes them: a sample's reward is the discounted sum up to ``n_steps`` stored
    rewards, stopping at the episode's end, a timeout or the newest transition, and
    ``discounts`` is gamma to the number of steps summed; ``PERDQN(n_steps=...)`` passes
    both). New transitions get the running maximum priority. Unknown
    parameters, dict observations, non-Discrete actions and
    ``optimize_memory_usage=True`` raise ValueError.
    """

    rule: ClassVar[str] = "per"
    index_sampler: PERIndexSampler

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        seed: int | None = None,
        n_steps: int = 1,
        gamma: float = 0.99,
        **params: Any,
    ) -> None:
        _check_spaces(type(self).__name__, observation_space, action_space, optimize_memory_usage)
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
            raise ValueError(f"{type(self).__name__}: n_steps must be an integer >= 1, got {n_steps!r}")
        if not isinstance(gamma, (int, float)) or not 0.0 <= float(gamma) <= 1.0:
            raise ValueError(f"{type(self).__name__}: gamma must be a number in [0, 1], got {gamma!r}")
        self.n_steps, self.gamma = int(n_steps), float(gamma)
        self.params = build_params(self.rule, params)
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
            n_steps=self.n_steps,
            gamma=self.gamma,
        )
        seed = int(np.random.randint(0, 2**31 - 1)) if seed is None else seed
        self.index_sampler = self._make_index_sampler(np.random.default_rng(seed))
        self._env_slots = np.arange(self.n_envs, dtype=np.int64)
        self.td_fn: TdFn | None = None
        self._unupdated = 0

    def _make_index_sampler(self, rng: np.random.Generator) -> PERIndexSampler:
        return PERIndexSampler(self.buffer_size * self.n_envs, self.params, rng)

    def set_td_fn(self, td_fn: TdFn | None) -> None:
        """The function that scores candidates (``PERDQN`` sets it): PER-DPP's refresh, LaBER's and PER-LaBER's
        subsample; PER does not use it."""
        self.td_fn = td_fn

    def _slot_td_fn(self, env: VecNormalize | None, missing: str) -> SlotTdFn:
        """The TD function on slots: gathers them (weights 1) and calls :attr:`td_fn`; ``missing`` if it is unset."""
        fn = self.td_fn
        if fn is None:
            raise ValueError(missing)

        def slot_td(slots: np.ndarray) -> np.ndarray:
            return np.asarray(fn(self.gather(slots, np.ones(slots.shape[0], np.float32), env)))

        return slot_td

    # SB3's buffer interface --------------------------------------------------------

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        pos = self.pos
        super().add(obs, next_obs, action, reward, done, infos)
        self.index_sampler.add(pos * self.n_envs + self._env_slots)

    def reset(self) -> None:
        super().reset()
        self.index_sampler.clear()

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> PrioritizedReplayBufferSamples:
        """``batch_size`` transitions drawn by priority (with replacement), with IS weights and slots."""
        self._before_sample()
        slots, weights = self.index_sampler.sample(batch_size)
        return self.gather(slots, weights, env)

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> int:
        """Priorities of slots ``indices`` [B] from ``|TD|`` [B] (NaN/inf/negative: ValueError); returns how many
        were set."""
        self._unupdated = 0
        return self.index_sampler.update(indices, td_errors)

    def priorities(self, indices: np.ndarray) -> np.ndarray:
        """Stored priorities float64 [B] of slots ``indices``."""
        return self.index_sampler.priorities(indices)

    def gather(
        self, slots: np.ndarray, weights: np.ndarray, env: VecNormalize | None = None
    ) -> PrioritizedReplayBufferSamples:
        """The transitions in ``slots`` int64 [B] as SB3 samples (``dones`` exclude timeouts, as SB3's)."""
        slots = np.asarray(slots, dtype=np.int64)
        pos, env_idx = np.divmod(slots, self.n_envs)
        obs = self._normalize_obs(self.observations[pos, env_idx], env)
        discounts = None
        if self.n_steps == 1:
            last = pos
            rewards = self._normalize_reward(self.rewards[pos, env_idx].reshape(-1, 1), env)
        else:
            last, rewards, discounts = self._n_step(pos, env_idx, env)
        next_obs = self._normalize_obs(self.next_observations[last, env_idx], env)
        dones = (self.dones[last, env_idx] * (1 - self.timeouts[last, env_idx])).reshape(-1, 1)
        dev = self.device
        return PrioritizedReplayBufferSamples(
            th.as_tensor(obs, device=dev),
            th.as_tensor(self.actions[pos, env_idx], device=dev),
            th.as_tensor(next_obs, device=dev),
            th.as_tensor(dones, device=dev),
            th.as_tensor(rewards, device=dev),
            None if discounts is None else th.as_tensor(discounts, device=dev),
            th.as_tensor(np.asarray(weights, dtype=np.float32).reshape(-1, 1), device=dev),
            slots,
        )

    def _n_step(
        self, pos: np.ndarray, env_idx: np.ndarray, env: VecNormalize | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The n-step view of the transitions at ``pos`` (per row of ``env_idx``): the position of the last step
        summed, the discounted reward sums float32 [B, 1] and gamma ** steps float32 [B, 1].

        A row sums stored rewards from ``pos`` on, through the first step that ends its episode (done or
        timeout) and never past the newest transition of the buffer (beyond it lie older episodes or nothing),
        at most ``n_steps`` of them."""
        n = self.n_steps
        k = np.arange(n)
        seq = (pos[:, None] + k) % self.buffer_size  # [B, n]
        newest = (self.pos - 1) % self.buffer_size
        within = (newest - pos) % self.buffer_size + 1  # steps from pos to the newest transition, inclusive
        ends = np.logical_or(self.dones[seq, env_idx[:, None]], self.timeouts[seq, env_idx[:, None]])
        ends |= k[None, :] >= (within[:, None] - 1)  # the newest transition ends every row that reaches it
        ends[:, n - 1] = True
        steps = ends.argmax(axis=1) + 1  # steps summed, 1..n
        mask = k[None, :] < steps[:, None]
        r = self._normalize_reward(self.rewards[seq, env_idx[:, None]], env).astype(np.float32)
        powers = np.float32(self.gamma) ** k.astype(np.float32)
        rewards = (r * powers[None, :] * mask).sum(axis=1, keepdims=True, dtype=np.float32)
        discounts = (np.float32(self.gamma) ** steps.astype(np.float32)).reshape(-1, 1)
        return seq[np.arange(seq.shape[0]), steps - 1], rewards, discounts

    def _before_sample(self) -> None:
        """Slots SB3's arrays hold that :meth:`add` never announced (``pos`` and ``full`` set by hand, or arrays
        filled directly) join the sampler at the running maximum priority, as new data does; then the count of
        batches drawn without a priority update."""
        filled = self.buffer_size * self.n_envs if self.full else self.pos * self.n_envs
        known = len(self.index_sampler)
        if filled > known:
            self.index_sampler.add(np.arange(known, filled, dtype=np.int64))
        self._count_unupdated()

    def _count_unupdated(self) -> None:
        self._unupdated += 1
        if self._unupdated == _UNUPDATED_WARN:
            warnings.warn(
                f"{type(self).__name__}: {_UNUPDATED_WARN} batches sampled without update_priorities(); "
                "SB3's DQN ignores the IS weights and never updates priorities: train with "
                "perdpp.integrations.sb3.PERDQN",
                stacklevel=3,
            )

    # pickling (save_replay_buffer / load_replay_buffer) ----------------------------

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["td_fn"] = None  # a bound method of the model: re-attached by PERDQN on load
        state["index_sampler"] = self.index_sampler.state_dict()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        sampler_state = state.pop("index_sampler")
        self.__dict__.update(state)
        self.index_sampler = self._make_index_sampler(np.random.default_rng())
        self.index_sampler.load_state_dict(sampler_state)


class PERRankReplayBuffer(PERReplayBuffer):
    """SB3 ``ReplayBuffer`` with rank-based prioritized sampling (Schaul et al. 2016).

    ``P(i) ~ rank(i)^-alpha`` over the slots sorted by stored ``|TD|`` (new transitions
    at the running maximum, so at the top), exact stratified draws, weights
    ``(rank / N)^(alpha beta)``. Keyword parameters after SB3's: those of
    :class:`perdpp.samplers.per_rank.PERRankParams` (the rank paper's alpha 0.7 and
    beta0 0.5 are not the defaults: pass them) and ``seed``.
    """

    rule: ClassVar[str] = "per_rank"
    index_sampler: PERRankIndexSampler  # type: ignore[assignment]

    def _make_index_sampler(self, rng: np.random.Generator) -> PERRankIndexSampler:  # type: ignore[override]
        return PERRankIndexSampler(self.buffer_size * self.n_envs, self.params, rng)


class PERDPPReplayBuffer(PERReplayBuffer):
    """SB3 ``ReplayBuffer`` with PER-DPP sampling (the seed paper's section 3.1).

    PER draws ``K = candidate_multiple * B`` candidates; with
    ``refresh="candidates"`` (default) their ``|TD|`` under the current
    networks (the TD function, see :meth:`set_td_fn`) is stored first; greedy
    DPP MAP then keeps ``B`` distinct, diverse transitions on the features
    ``[obs, next_obs, reward, one-hot action]``
    (:func:`perdpp.samplers.transition_features`). Parameters: those of
    :class:`perdpp.samplers.per_dpp.PERDPPParams` and ``seed``.
    """

    rule: ClassVar[str] = "per_dpp"
    index_sampler: PERDPPIndexSampler

    def _make_index_sampler(self, rng: np.random.Generator) -> PERDPPIndexSampler:
        return PERDPPIndexSampler(self.buffer_size * self.n_envs, self.params, rng)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> PrioritizedReplayBufferSamples:
        """``batch_size`` distinct transitions: PER candidates, refreshed, thinned by greedy DPP MAP."""
        td_fn = None
        if self.index_sampler.needs_td_fn:
            td_fn = self._slot_td_fn(
                env,
                "PERDPPReplayBuffer with refresh='candidates' needs a TD function for its candidates: "
                "train with perdpp.integrations.sb3.PERDQN (it attaches one), call "
                "buffer.set_td_fn(fn), or pass replay_buffer_kwargs=dict(refresh='chosen')",
            )
        self._before_sample()
        slots, weights = self.index_sampler.sample(batch_size, self._features, td_fn)
        return self.gather(slots, weights, env)

    def _features(self, slots: np.ndarray) -> np.ndarray:
        pos, env_idx = np.divmod(slots, self.n_envs)
        if isinstance(self.action_space, spaces.Discrete):
            return transition_features(
                self.observations[pos, env_idx],
                self.actions[pos, env_idx, 0],
                self.rewards[pos, env_idx],
                self.next_observations[pos, env_idx],
            )
        # Other action spaces: the action's own numbers as columns in place of the one-hot.
        k = slots.shape[0]
        cols = np.concatenate(
            [
                np.asarray(self.observations[pos, env_idx], dtype=np.float64).reshape(k, -1),
                np.asarray(self.next_observations[pos, env_idx], dtype=np.float64).reshape(k, -1),
                np.asarray(self.rewards[pos, env_idx], dtype=np.float64).reshape(k, 1),
                np.asarray(self.actions[pos, env_idx], dtype=np.float64).reshape(k, -1),
            ],
            axis=1,
        )
        xt = np.ascontiguousarray(cols.T)
        standardise_rows(xt)
        return np.ascontiguousarray(xt.T)


class _LaBERSampling(PERReplayBuffer):
    """The LaBER buffers' ``sample``: the candidates' |TD| from the TD function, then LaBER's subsample."""

    index_sampler: LaBERIndexSampler | PERLaBERIndexSampler  # type: ignore[assignment]

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> PrioritizedReplayBufferSamples:
        """``batch_size`` transitions drawn with replacement from the scored candidates, with LaBER's weights."""
        name = type(self).__name__
        td_fn = self._slot_td_fn(
            env,
            f"{name} needs a TD function for its candidates: train with perdpp.integrations.sb3.PERDQN "
            "(it attaches one) or call buffer.set_td_fn(fn)",
        )
        self._before_sample()
        slots, weights = self.index_sampler.sample(batch_size, td_fn)
        return self.gather(slots, weights, env)


class LaBERReplayBuffer(_LaBERSampling):
    """SB3 ``ReplayBuffer`` with LaBER sampling (Lahire, Geist and Rachelson 2022), uniform candidates.

    ``K = candidate_multiple * B`` slots drawn uniformly with replacement; their
    ``|TD|`` under the current networks (the TD function, see :meth:`set_td_fn`);
    ``B`` of them drawn with replacement in proportion to ``|TD| + eps``, with
    weights ``mean(p) / p_i``, which may exceed 1. No priorities are kept:
    :meth:`update_priorities` validates and ignores, returning 0, and
    :meth:`priorities` raises. Parameters: those of
    :class:`perdpp.samplers.laber.LaBERParams` and ``seed``.
    """

    rule: ClassVar[str] = "laber"
    index_sampler: LaBERIndexSampler  # type: ignore[assignment]

    def _make_index_sampler(self, rng: np.random.Generator) -> LaBERIndexSampler:  # type: ignore[override]
        return LaBERIndexSampler(self.buffer_size * self.n_envs, self.params, rng)

    def priorities(self, indices: np.ndarray) -> np.ndarray:
        """LaBER keeps no priorities: ValueError."""
        raise ValueError("LaBERReplayBuffer keeps no priorities (its candidates are uniform); use PERLaBERReplayBuffer")


class PERLaBERReplayBuffer(_LaBERSampling):
    """SB3 ``ReplayBuffer`` with PER-LaBER sampling: PER candidates, refreshed, LaBER's subsample and weights.

    ``K = candidate_multiple * B`` stratified PER draws; their ``|TD|`` under
    the current networks (the TD function, see :meth:`set_td_fn`) is stored as
    their priorities; then LaBER's draw of ``B`` of them in proportion to
    ``|TD| + eps``, with LaBER's weights ``mean(p) / p_i`` (which may exceed 1;
    PER's are not used). Parameters: those of
    :class:`perdpp.samplers.per_laber.PERLaBERParams` and ``seed``.
    """

    rule: ClassVar[str] = "per_laber"
    index_sampler: PERLaBERIndexSampler

    def _make_index_sampler(self, rng: np.random.Generator) -> PERLaBERIndexSampler:
        return PERLaBERIndexSampler(self.buffer_size * self.n_envs, self.params, rng)


class UnsupportedActionSpace(ValueError, AssertionError):
    """An env whose actions are not Discrete given to ``PERDQN``.

    A ValueError, as every refusal of a bad argument here; also an AssertionError, the class SB3's ``DQN``
    raises for the same env, so code written against DQN catches it unchanged.
    """


def _check_env_actions(env: Any) -> None:
    space = getattr(env, "action_space", None)
    if isinstance(env, str):  # an id, as SB3 takes one: its registered action space, without stepping it
        import gymnasium as gym

        try:
            made = gym.make(env)
        except Exception:  # noqa: BLE001 - SB3 reports an id it cannot make in its own words
            return
        space = made.action_space
        made.close()
    if space is not None and not isinstance(space, spaces.Discrete):
        raise UnsupportedActionSpace(
            f"PERDQN needs a Discrete action space (it picks argmax Q), got {space}; "
            "wrap or choose an env with Discrete actions"
        )


class PERDQN(DQN):
    """SB3's ``DQN`` trained from a prioritized buffer (default :class:`PERReplayBuffer`).

    ``n_steps`` (DQN's) trains on n-step returns: it is passed to the buffer with ``gamma``.
    ``train()`` is DQN's (target network, Huber loss, gradient clipping) with
    the per-sample loss multiplied by the buffer's IS weights (LaBER's as they
    are, above 1 included), and ``|TD|`` of the batch written back as
    priorities after each gradient step. The buffer's TD function (PER-DPP's
    candidate refresh, LaBER's and PER-LaBER's candidate scores) is
    :meth:`td_errors`.
    All other arguments are DQN's.
    """

    replay_buffer: PERReplayBuffer

    def __init__(
        self, policy: Any, env: Any, *args: Any, replay_buffer_class: type[ReplayBuffer] | None = None, **kwargs: Any
    ) -> None:
        _check_env_actions(env)
        super().__init__(policy, env, *args, replay_buffer_class=replay_buffer_class or PERReplayBuffer, **kwargs)

    def _setup_model(self) -> None:
        if self.n_steps > 1:
            # DQN's own n-step setting reaches the prioritized buffer (SB3 sets up n-step only for its own).
            kw = self.replay_buffer_kwargs
            for key, value in (("n_steps", self.n_steps), ("gamma", self.gamma)):
                if key in kw and kw[key] != value:
                    raise ValueError(
                        f"PERDQN: replay_buffer_kwargs {key}={kw[key]!r} differs from the model's {key}={value!r}; "
                        "give it once (the model's is passed to the buffer)"
                    )
            kw.update(n_steps=self.n_steps, gamma=self.gamma)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom")
            super()._setup_model()
        self._attach_td_fn()

    def _attach_td_fn(self) -> None:
        if not isinstance(self.replay_buffer, PERReplayBuffer):
            raise ValueError(
                "PERDQN trains from PERReplayBuffer, PERRankReplayBuffer, PERDPPReplayBuffer, LaBERReplayBuffer or "
                "PERLaBERReplayBuffer, "
                f"got {type(self.replay_buffer).__name__}; pass replay_buffer_class=PERReplayBuffer (the default) "
                "or one of the others"
            )
        self.replay_buffer.set_td_fn(self.td_errors)

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """SB3's, refusing (ValueError) a buffer that is not one of this module's, with the model's buffer kept."""
        kept = getattr(self, "replay_buffer", None)
        super().load_replay_buffer(path, truncate_last_traj)
        if not isinstance(self.replay_buffer, PERReplayBuffer):
            got = type(self.replay_buffer).__name__
            self.replay_buffer = kept
            raise ValueError(
                f"PERDQN.load_replay_buffer: {path} holds a {got}, not one of PERReplayBuffer, PERRankReplayBuffer, "
                "PERDPPReplayBuffer, LaBERReplayBuffer or PERLaBERReplayBuffer; the model keeps its buffer"
            )
        self._attach_td_fn()

    def _q_and_target(self, data: PrioritizedReplayBufferSamples) -> tuple[th.Tensor, th.Tensor]:
        """Q(s, a) [B, 1] (with grad) and the 1-step target [B, 1] (without), as DQN.train computes them."""
        discounts = data.discounts if data.discounts is not None else self.gamma
        with th.no_grad():
            next_q, _ = self.q_net_target(data.next_observations).max(dim=1)
            target = data.rewards + (1 - data.dones) * discounts * next_q.reshape(-1, 1)
        current = th.gather(self.q_net(data.observations), dim=1, index=data.actions.long())
        return current, target

    def td_errors(self, samples: PrioritizedReplayBufferSamples) -> np.ndarray:
        """``|Q(s, a) - target|`` float32 [K] of ``samples`` under the current networks (no gradient)."""
        with th.no_grad():
            current, target = self._q_and_target(samples)
        return (current - target).abs().reshape(-1).cpu().numpy()

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            current, target = self._q_and_target(data)
            loss = (data.weights * F.smooth_l1_loss(current, target, reduction="none")).mean()
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            td = (current.detach() - target).abs().reshape(-1).cpu().numpy()
            self.replay_buffer.update_priorities(data.indices, td)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))


__all__ = [
    "LaBERReplayBuffer",
    "PERDPPReplayBuffer",
    "PERDQN",
    "PERLaBERReplayBuffer",
    "PERRankReplayBuffer",
    "PERReplayBuffer",
    "PrioritizedReplayBufferSamples",
    "UnsupportedActionSpace",
]
