from __future__ import annotations

import json

import pytest

from perdpp import agents
from perdpp.agents import config
from perdpp.agents.config import KEYS, build, config_hash, from_flat


def test_keys_documented_and_unique() -> None:
    names = [k.key for k in KEYS]
    assert len(names) == len(set(names))
    for required in (
        "agent.lr",
        "agent.gamma",
        "agent.target_period",
        "agent.batch_size",
        "agent.hidden",
        "agent.eps_start",
        "agent.eps_end",
        "agent.eps_decay_steps",
        "agent.learning_starts",
        "agent.train_freq",
        "agent.loss",
        "agent.double",
        "agent.n_step",
        "elastic.rule",
        "elastic.bank_size",
        "elastic.min_cluster_size",
        "elastic.refit_every",
        "elastic.noise",
        "elastic.max_d",
        "elastic.features",
        "sampler.name",
        "sampler.capacity",
        "sampler.alpha",
        "sampler.beta0",
        "sampler.candidate_multiple",
        "env.map",
        "env.max_episode_steps",
        "train.epochs",
        "train.epoch_steps",
    ):
        assert required in names
    assert all(k.doc and k.type for k in KEYS)


def test_flat_is_json_and_complete() -> None:
    cfg = build("dqn")
    flat = cfg.flat()
    assert set(flat) == {k.key for k in KEYS}
    json.dumps(flat)
    assert from_flat(flat) == cfg


def test_string_values_parsed_by_type() -> None:
    cfg = build(
        "nstep",
        overrides={
            "agent.lr": "3e-4",
            "agent.n_step": "5",
            "agent.double": "true",
            "agent.hidden": "128,32",
            "elastic.rule": "section",
        },
    )
    assert cfg.agent.lr == 3e-4 and cfg.agent.n_step == 5 and cfg.agent.double is True
    assert cfg.agent.hidden == (128, 32) and cfg.elastic.rule == "section"


def test_pded_is_elastic_with_per_dpp_and_its_paper_weights() -> None:
    a, b = build("pded"), build("elastic", "per_dpp", {"sampler.weights": "paper"})
    assert a == b and config_hash(a) == config_hash(b)
    assert a.label == "pded" and a.agent.name == "elastic" and a.sampler.weights == "paper"
    corrected = build("elastic", "per_dpp")
    assert corrected.sampler.weights == "inclusion" and corrected.label == "elastic"
    assert config_hash(build("elastic")) != config_hash(a) and config_hash(corrected) != config_hash(a)
    assert agents.default_sampler("pded") == "per_dpp"
    assert agents.default_sampler("dqn") == "uniform"


def test_hash_stable_and_sensitive() -> None:
    assert config_hash(build("dqn")) == config_hash(build("dqn", overrides={"agent.lr": 1e-3}))
    assert config_hash(build("dqn")) != config_hash(build("dqn", overrides={"agent.lr": 2e-3}))
    assert len(config_hash(build("dqn"))) == 64


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("agent.lrr", 1, "unknown config key 'agent.lrr'.*agent.lr"),
        ("nope", 1, "unknown config key 'nope'"),
        ("agent.lr", "fast", "agent.lr: bad value 'fast'"),
        ("agent.lr", -1, "agent.lr: bad value"),
        ("agent.batch_size", "3.5", "agent.batch_size: bad value"),
        ("agent.double", "maybe", "agent.double: bad value.*true or false"),
        ("elastic.rule", "sideways", "elastic.rule: bad value 'sideways' \\(valid: table, section\\)"),
        ("agent.hidden", "64,-1", "agent.hidden: bad value"),
        ("sampler.name", "magic", "sampler.name: unknown sampler 'magic'"),
        ("train.epoch_steps", 50, "train.epoch_steps: 50 is below env.max_episode_steps"),
    ],
)
def test_bad_keys_and_values(key: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build("dqn", overrides={key: value})


def test_unknown_agent_lists_valid() -> None:
    with pytest.raises(ValueError, match="unknown agent 'dqnn'.*dqn, elastic, nstep, pded"):
        build("dqnn")
    assert agents.available() == ["dqn", "elastic", "nstep", "pded"]


def test_make_returns_configured_agent() -> None:
    agent = agents.make("pded", overrides={"agent.lr": "0.002"}, train__epochs=3)
    assert agent.config.label == "pded" and agent.config.agent.lr == 0.002 and agent.config.train.epochs == 3


def test_sampler_keys_are_the_samplers_params() -> None:
    import dataclasses

    from perdpp import samplers

    keys = {k.key: k for k in config.KEYS}
    for name in samplers.available():
        for f in dataclasses.fields(samplers.get(name).Params):
            spec = keys[f"sampler.{f.name}"]
            assert spec.default == f.default and spec.doc == f.metadata["doc"], f.name
            assert f"{f.name}: {f.metadata['doc']}" in (samplers.get(name).Params.__doc__ or "")
    # The value training uses is the one default: beta anneals over 50000 samples, bandwidth 0 = median.
    assert keys["sampler.beta_steps"].default == samplers.param_defaults("per")["beta_steps"] == 50_000
    assert keys["sampler.bandwidth"].default == samplers.param_defaults("dpp")["bandwidth"] == 0.0


def test_unknown_sampler_key_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown config key 'sampler\.alpah'.*valid sampler keys: .*sampler\.alpha"):
        config.build("pded", overrides={"sampler.alpah": 0.5})


def test_plugin_sampler_gets_config_keys_and_leaves_hashes_alone() -> None:
    import subprocess
    import sys

    code = """
import dataclasses
from perdpp import samplers
from perdpp.samplers.registry import param
from perdpp.samplers.uniform import UniformSampler

@dataclasses.dataclass(frozen=True)
class TempParams:
    temperature: float = param(1.0, "softmax temperature", lo=0.0, lo_open=True)

@samplers.register("plugin_soft")
class Soft(UniformSampler):
    Params = TempParams

from perdpp.agents import config
cfg = config.build("dqn", "plugin_soft", {"sampler.temperature": "2.5"})
print(cfg.sampler.temperature, config.config_hash(config.build("dqn")))
try:
    config.build("dqn", "plugin_soft", {"sampler.temperature": 0})
except ValueError as exc:
    print(exc)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.splitlines()
    assert out[0] == f"2.5 {config.config_hash(config.build('dqn'))}"
    assert "sampler.temperature" in out[1]


def test_env_kinds_are_the_task_kinds() -> None:
    import dataclasses

    from perdpp.agents.tasks import TASK_KINDS

    kind = next(k for k in config.KEYS if k.key == "env.kind")
    assert set(kind.choices) == set(TASK_KINDS)
    for name, tk in TASK_KINDS.items():
        assert tk.name == name and tk.primary_metric in {f.name for f in dataclasses.fields(tk.result_type)}


def test_task_kinds_name_the_leaderboard_sections_that_exist() -> None:
    from perdpp.agents.tasks import TASK_KINDS
    from perdpp.bench.leaderboard import sections

    for name, kind in TASK_KINDS.items():
        assert kind.sections == sections.kind_sections()[name]
        for s in kind.sections:
            sections.get(s)
    assert sections.page_order()[0] == "header"


def test_a_key_outside_the_frozen_set_enters_the_hash_only_off_its_default(monkeypatch) -> None:
    from perdpp.agents import config as config_mod

    cfg = config_mod.build("elastic", None, {})
    before = config_mod.config_hash(cfg)
    # As if elastic.max_d had been added after the rule was made: at its default it leaves the hash.
    monkeypatch.setattr(config_mod, "_HASHED_ALWAYS", config_mod._HASHED_ALWAYS - {"elastic.max_d"})
    dropped = config_mod.config_hash(cfg)
    assert dropped != before
    blob = {k: v for k, v in cfg.flat().items() if k in config_mod._HASHED_ALWAYS}  # every other key is at default
    import hashlib
    import json

    assert dropped == hashlib.sha256(json.dumps(blob, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    off = config_mod.build("elastic", None, {"elastic.max_d": 8})
    assert config_mod.config_hash(off) != dropped
