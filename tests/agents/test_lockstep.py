"""A seed is itself in any lockstep group: ``--group-size 1`` and ``--group-size 10`` train the same runs.

Learning starts at a step that depends on the configuration alone
(``agents.collect.first_update_step``): elastic buffers fill at seed-dependent rates, so a
start that waits for the group's slowest buffer would make a seed's run depend on its
group. The budget is tiny and puts ``agent.learning_starts`` below the step at which every
elastic buffer is sure to hold a batch, where such a start would differ.
"""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from perdpp import agents
from perdpp.agents.collect import first_update_step
from perdpp.bench.cli import main

TINY = [
    "--epochs",
    "2",
    "--set",
    "train.epoch_steps=60",
    "--set",
    "env.max_episode_steps=30",
    "--set",
    "agent.learning_starts=20",
    "--set",
    "agent.batch_size=8",
    "--set",
    "agent.hidden=16",
    "--set",
    "elastic.bank_size=16",
    "--set",
    "elastic.min_cluster_size=2",
    "--set",
    "elastic.refit_every=5",
    "--set",
    "sampler.capacity=500",
    "--quiet",
    "--json",
]
TIMING = {"wall_s", "steps_per_s", "timing", "clustering_s"}


def _timeless(x: object) -> object:
    if isinstance(x, dict):
        return {k: _timeless(v) for k, v in x.items() if k not in TIMING and k != "group_seeds"}
    if isinstance(x, list):
        return [_timeless(v) for v in x]
    return x


def _train(agent: str, group_size: int, *extra: str) -> list[dict]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert (
            main(
                [
                    "train",
                    "--agent",
                    agent,
                    "--map",
                    "map1",
                    "--seeds",
                    "0-9",
                    "--group-size",
                    str(group_size),
                    *TINY,
                    *extra,
                ]
            )
            == 0
        )
    return [_timeless(json.loads(line)) for line in out.getvalue().splitlines()]


@pytest.mark.parametrize("agent", ["dqn", "nstep", "elastic", "pded"])
def test_every_seed_is_the_same_alone_and_in_a_group_of_ten(agent: str) -> None:
    alone, grouped = _train(agent, 1), _train(agent, 10)
    assert [r["seed"] for r in grouped] == list(range(10))
    for a, g in zip(alone, grouped):
        assert a == g, f"seed {a['seed']}"
    assert all(r["updates"] > 0 for r in grouped)


def test_multi_agent_seed_is_the_same_alone_and_in_a_group() -> None:
    extra = ["--env", "multi", "--map", "multi_pair", "--seeds", "0-2"]
    alone, grouped = _train("pded", 1, *extra), _train("pded", 3, *extra)
    assert len(alone) == 3 and alone == grouped


def test_the_first_update_waits_only_where_a_buffer_might_hold_less_than_a_batch() -> None:
    over = {"agent.learning_starts": 20, "agent.batch_size": 8, "elastic.max_d": 4, "agent.n_step": 3}
    assert first_update_step(agents.build("dqn", overrides=over), 1) == 20
    assert first_update_step(agents.build("dqn", overrides={**over, "agent.learning_starts": 2}), 1) == 7
    assert first_update_step(agents.build("nstep", overrides={**over, "agent.learning_starts": 2}), 1) == 9
    assert first_update_step(agents.build("pded", overrides=over), 1) == 8 * 4 + 3 - 1
    assert first_update_step(agents.build("pded", overrides=over), 3) == 8 * 4 + 3 * 3 - 1
    assert first_update_step(agents.build("pded"), 1) == 1000  # the defaults: learning_starts decides


@pytest.mark.parametrize("sampler", ["laber", "per_laber"])
def test_laber_seeds_are_the_same_alone_and_in_a_group(sampler: str) -> None:
    """LaBER's candidates, their |TD| from the learner and the subsample: per seed, whatever the group."""
    alone, grouped = _train("dqn", 1, "--sampler", sampler), _train("dqn", 10, "--sampler", sampler)
    assert alone == grouped and all(r["updates"] > 0 for r in grouped)
