"""The one training loop: a lockstep group of seeds, single- or multi-agent (the paper's protocol).

S seeds of one configuration train together: one task env with S envs of k agents each
(``agents.task_env``; the paper's maze has k = 1, the multi-agent maze k >= 1 sharing one
Q-network per seed), one batched network computation (``agents.learner``), one grouped
sampler with a buffer and generator per seed. Every random stream of seed s (network
init, exploration draws, sampler, env) is derived from s alone (``agents.seeds``), so a
group is S separate runs computed together. ``agents.tasks`` says, per ``env.kind``,
which task env, result type and exploration draw block a configuration uses.

Protocol: ``train.epochs`` epochs of ``train.epoch_steps`` env steps per seed. An
episode (joint, with k > 1) belongs to the epoch in which it ends; a truncated episode
is a failure. Per epoch (``curve``): ``success_rate`` (completed episodes that reached
the goal, every agent's with k > 1, exploration included), ``mean_return`` (paper reward
units, summed over agents), ``episodes``, ``mean_steps`` (mean length of the transitions
stored this epoch: 1 for dqn, n for nstep, the elastic segment length d+1),
``steps_hist`` (their counts by length: index i = length i+1), ``stored``, ``cap_share``
(share of them at the longest length the step mechanism allows), ``epsilon`` (at the
epoch's end), ``loss`` and ``td_mean_abs`` (mean loss and mean ``|TD error|`` over the
epoch's updates; None before the first), ``q_mean_abs``, ``q_max_abs`` and
``target_gap`` (``agents.value_probe``: the nets at the epoch's end on the states visited
in it), ``batch_spread``, ``batch_logdet``, ``reuse_top1``, ``reuse_gini`` and
``start_cells`` (``agents.sampler_diagnostics``: how diverse the minibatches were and how
concentrated the draws; None before the first update), ``wall_s``, ``clustering_s``,
``noise_share`` and ``clusters`` (elastic: share of HDBSCAN noise labels and number of
clusters in the last fit; None otherwise), the end-of-epoch greedy rollout from the start
(``greedy_success``, ``greedy_length``, ``greedy_turns``, summed over agents, lengths None
on failure; ``greedy_cycle``: it failed after entering a cell twice, so it loops forever),
and the task env's own fields
(multi-agent: ``agents.multi.result.MultiRunResult``; a Gymnasium task, ``env.kind = "gym"``:
``agents.gym_result.GymRunResult``, where the success fields are None and the episode
return is the metric).

One env step, top to bottom: act epsilon-greedily on the online Q-values -> step the
task env (episode ends reset at once; the true final observation is kept apart) ->
Q-values of the state reached (they act at the next step and label s_{t+d+1}) -> the
step mechanism (``agents.collect.STEP_MECHANISMS``) turns the acting agents' steps into
stored transitions (one-step, n-step window, or elastic segments) -> ``sampler.add`` ->
from the first update step on (``agents.collect.first_update_step``: ``agent.learning_starts``,
or later where a step mechanism might not yet have stored a batch; a step that depends on
the configuration alone, so a seed is itself in any group), every ``train_freq`` steps,
``gradient_steps`` times: ``sample`` (per_dpp asks for fresh TD errors of its candidates) ->
``Learner.update`` -> ``update_priorities``; then, with ``agent.target_unit = env_steps``, the
target copy of every ``target_period``-th step. After the last epoch, a task env with
``evaluate`` (Gymnasium tasks, ``train.eval_episodes`` > 0) runs its greedy evaluation episodes.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from perdpp import samplers
from perdpp.agents.collect import N_ACTIONS, first_update_step, make_collector, max_stored_steps, seed_slots
from perdpp.agents.config import ExperimentConfig, config_hash
from perdpp.agents.explore import Exploration
from perdpp.agents.learner import Learner
from perdpp.agents.metrics import EpochLog, convergence_epoch, final_success
from perdpp.agents.run_clock import RunClock
from perdpp.agents.seeds import STREAM_SAMPLER, stream_seed
from perdpp.agents.task_env import greedy_rollouts
from perdpp.agents.tasks import task_kind
from perdpp.agents.update import Updater
from perdpp.agents.value_probe import ValueProbe
from perdpp.samplers.group import GroupedReplay

__all__ = [
    "EpochHook",
    "Networks",
    "TrainedGroup",
    "flushed_denormals",
    "greedy_rollouts",
    "make_buffer",
    "train",
    "train_group",
]


@dataclass
class Networks:
    """The trained online networks of a group: stacked parameters ``[S, ...]`` per layer."""

    seeds: list[int]
    hidden: list[int]
    params: list[torch.Tensor]

    def of_seed(self, seed: int) -> list[torch.Tensor]:
        """The parameters of one seed, still with a leading axis of 1 (``qnet.forward`` works on them)."""
        i = self.seeds.index(seed)
        return [p[i : i + 1].clone() for p in self.params]


@dataclass
class TrainedGroup:
    """The results of a lockstep group (the task kind's result type, one per seed) and its networks."""

    results: list[Any]
    networks: Networks


#: ``on_epoch(epoch, success_rates)``: called after each epoch with the 0-based epoch index and
#: that epoch's success rate per seed, shape ``(S,)`` (for pruning in ``perdpp tune``).
EpochHook = Callable[[int, np.ndarray], None]


def make_buffer(
    cfg: ExperimentConfig, seeds: Sequence[int], obs_dim: int, n_actions: int = N_ACTIONS, obs_dtype: Any = np.float32
) -> GroupedReplay:
    """The grouped sampler of a lockstep group: one buffer and generator per seed, with the rule's ``sampler.*``
    keys; actions in ``0 .. n_actions - 1``; observations stored as ``obs_dtype`` (float32, or bool for a task
    whose observations are boolean)."""
    sc = cfg.sampler
    params = {k: getattr(sc, k) for k in samplers.param_defaults(sc.name)}
    return samplers.make_group(
        sc.name,
        len(seeds),
        sc.capacity,
        (obs_dim,),
        seeds=[stream_seed(s, STREAM_SAMPLER) for s in seeds],
        num_actions=n_actions,
        obs_dtype=obs_dtype,
        **params,
    )


def train(
    cfg: ExperimentConfig,
    seeds: Sequence[int],
    progress: Callable[[int, int], None] | None = None,
    *,
    threads: int | None = 1,
    on_epoch: EpochHook | None = None,
) -> list[Any]:
    """Train ``seeds`` of ``cfg`` in one lockstep group; one result per seed, in order.

    The result type is the task kind's (``agents.tasks``): ``RunResult`` for the maze,
    ``MultiRunResult`` with ``env.kind = multi``, ``GymRunResult`` with ``env.kind = gym``.
    ``progress(done, total)`` is called with env steps per seed, about 100 times per run.
    ``threads``: torch intra-op threads (``torch.set_num_threads``, process-wide; None
    leaves torch's setting). Training runs with ``torch.set_flush_denormal(True)`` and
    turns it off on return.
    """
    return train_group(cfg, seeds, progress, threads=threads, on_epoch=on_epoch).results


def train_group(
    cfg: ExperimentConfig,
    seeds: Sequence[int],
    progress: Callable[[int, int], None] | None = None,
    *,
    threads: int | None = 1,
    on_epoch: EpochHook | None = None,
) -> TrainedGroup:
    """``train`` that also returns the trained networks (for ``agents.save_run``)."""
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be a non-empty list of distinct ints, got {seeds!r}")
    if threads is not None:
        torch.set_num_threads(threads)  # process-wide, as torch has it
    with flushed_denormals():
        return _train_group(cfg, seeds, progress, on_epoch)


@contextlib.contextmanager
def flushed_denormals() -> Iterator[None]:
    """Run the block with float denormals flushed to zero (``torch.set_flush_denormal``), then restore IEEE.

    Adam's second moment decays into float32 denormals where a gradient is 0 (dead
    ReLUs); denormal arithmetic is ~20x slower on x86, and a long run slows down by
    several times. Flushing them to 0 changes no result that matters. The flag is the
    thread's FTZ/DAZ mode, so it is switched off again on the way out: code that runs
    after training expects IEEE subnormals.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def _train_group(
    cfg: ExperimentConfig, seeds: list[int], progress: Callable[[int, int], None] | None, on_epoch: EpochHook | None
) -> TrainedGroup:
    a, tc = cfg.agent, cfg.train
    kind = task_kind(cfg)
    num = len(seeds)
    task = kind.env(cfg, num)
    k, obs_dim, n_actions = task.k, task.obs_dim, task.n_actions
    streams = num * k
    learner = Learner(a, seeds, obs_dim, n_actions, obs_shape=getattr(task, "obs_shape", None))
    buffer = make_buffer(cfg, seeds, obs_dim, n_actions, getattr(task, "obs_dtype", np.float32))
    collector = make_collector(cfg, num, k, obs_dim, n_actions)
    explore = Exploration(
        seeds, k, kind.draw_block, a.eps_start, a.eps_end, a.eps_decay_steps, n_actions, a.eps_decay_start
    )
    hidden_features = cfg.elastic.features == "hidden"
    max_len = max_stored_steps(cfg)
    first_update = first_update_step(cfg, k)
    by_env_steps = a.target_unit == "env_steps"

    updater = Updater(learner, buffer, a.batch_size, cells=task.cells)

    log = EpochLog(num, max_len)
    probe = ValueProbe(num, k, obs_dim, tc.epoch_steps)
    curves: list[list[dict[str, Any]]] = [[] for _ in seeds]
    best: list[dict[str, Any] | None] = [None] * num
    last_greedy: list[dict[str, Any]] = []

    total_steps = tc.epochs * tc.epoch_steps
    clock = RunClock(total_steps, progress)
    epoch_start = clock.start
    clustering_mark = 0.0

    ready = False
    obs = task.reset(seeds)
    t = time.perf_counter()
    q, h = map(torch.from_numpy, learner.q_values(obs))
    clock.add(learner_s=time.perf_counter() - t)

    for step in range(total_steps):
        # -- act: epsilon-greedy on the online Q-values computed for this state ---------
        t0 = time.perf_counter()
        actions = explore.choose(step, q.argmax(dim=2).numpy())
        st = task.step(actions)
        probe.visit(obs, st.acting)  # the states acted from
        t1 = time.perf_counter()

        # -- Q of the state reached: acts at the next step, labels s_{t+d+1} (elastic) ---
        next_q, next_h = map(torch.from_numpy, learner.q_values(st.state))
        t2 = time.perf_counter()

        # -- store: the acting agents' transitions into their seed's buffer -------------
        feat, next_feat = (h, next_h) if hidden_features else (q, next_q)
        rows = collector.step(
            st.acting.reshape(streams),
            obs.reshape(streams, obs_dim),
            actions.reshape(streams),
            (st.reward * a.reward_scale).reshape(streams),
            st.real_next.reshape(streams, obs_dim),
            st.terminated.reshape(streams),
            st.truncated.reshape(streams),
            feat.reshape(streams, -1),
            next_feat.reshape(streams, -1),
        )
        t3 = time.perf_counter()
        if rows is not None:
            groups = seed_slots(rows.groups, k)
            buffer.add(groups, rows.obs, rows.actions, rows.rewards, rows.next_obs, rows.terminated, rows.steps)
            log.stored(groups, rows.steps)
        t4 = time.perf_counter()

        # -- learn: gradient_steps updates every train_freq env steps, TD errors back to the sampler ---
        learn_s = sampler_s = 0.0
        if not ready and step >= first_update:
            ready = True
            if int(np.min(buffer.sizes())) < a.batch_size:  # the bound of agents.collect.first_update_step
                raise RuntimeError(
                    f"step {step}: a buffer holds {int(np.min(buffer.sizes()))} transitions, "
                    f"fewer than agent.batch_size {a.batch_size}"
                )
        if ready and step % a.train_freq == 0:
            for _ in range(a.gradient_steps):
                dl, ds = updater.step()
                learn_s, sampler_s = learn_s + dl, sampler_s + ds
                log.loss(learner.last_loss, learner.last_td)
        if ready and by_env_steps and step % a.target_period == 0:
            learner.sync_target()

        # -- record episodes (an episode belongs to the epoch in which it ends) ----------
        log.step(st.step_reward, st.ended, st.success)
        obs, q, h = st.state, next_q, next_h
        clock.add(env_s=t1 - t0, learner_s=(t2 - t1) + learn_s, sampler_s=(t4 - t3) + sampler_s)

        if (step + 1) % tc.epoch_steps == 0:
            greedy = task.greedy(learner)
            now = time.perf_counter()
            clustering_now = collector.clustering_s
            noise, clusters = collector.noise_share, collector.clusters
            values = probe.close(learner)
            episodes = log.count.copy()
            rows_of_epoch = [{**row, **sdiag} for row, sdiag in zip(log.close(), updater.close_epoch())]
            extras = task.close_epoch(episodes)
            for i, row in enumerate(rows_of_epoch):
                g = greedy[i]
                curves[i].append(
                    {
                        "epoch": len(curves[i]) + 1,
                        "env_steps": step + 1,
                        **row,
                        **extras[i],
                        "epsilon": explore.epsilon(step),
                        "wall_s": now - epoch_start,
                        "clustering_s": clustering_now - clustering_mark,
                        "noise_share": None if noise is None else float(noise[i]),
                        "clusters": None if clusters is None else int(clusters[i]),
                        **values[i],
                        "greedy_success": g["success"],
                        "greedy_length": g["length"] if g["success"] else None,
                        "greedy_turns": g["turns"] if g["success"] else None,
                        "greedy_cycle": g.get("cycle"),
                        **g["curve"],
                    }
                )
                b = best[i]
                if g["success"] and (b is None or (g["length"], g["turns"]) < (b["length"], b["turns"])):
                    best[i] = {**g, "epoch": len(curves[i])}
            last_greedy = greedy
            clustering_mark = clustering_now
            if on_epoch is not None:
                # An exception from the hook (e.g. Optuna's TrialPruned) ends training here.
                on_epoch(len(curves[0]) - 1, np.array([c[-1]["success_rate"] for c in curves]))
            epoch_start = time.perf_counter()
        clock.step_done(step)

    wall = clock.finish(collector.clustering_s)
    if tc.eval_episodes:  # after the clock: steps_per_s and wall_s time the training alone
        task.evaluate(learner, tc.eval_episodes)
    flat = cfg.flat()
    chash = config_hash(cfg)
    results = []
    for i, seed in enumerate(seeds):
        rates = [e["success_rate"] for e in curves[i]]
        scored = all(r is not None for r in rates)  # a task without success (gym) has None rates
        fin = final_success(rates, tc.final_window) if scored else None
        common = dict(
            agent=cfg.label,
            sampler=cfg.sampler.name,
            seed=seed,
            config=flat,
            config_hash=chash,
            final_success=fin,
            convergence_epoch=convergence_epoch(rates, fin) if fin is not None else None,
            env_steps=total_steps,
            updates=learner.updates,
            wall_s=wall,
            steps_per_s=total_steps / wall,
            timing=dict(clock.split),
            d_hist=[int(x) for x in log.total_hist[i]],
            curve=curves[i],
            group_seeds=list(seeds),
        )
        results.append(task.result(i, common, last_greedy[i], best[i], curves[i], tc.final_window))
    return TrainedGroup(results, Networks(list(seeds), list(a.hidden), [p.clone() for p in learner.params]))
