"""One configuration namespace: every tunable is one dotted key (``agent.lr``, ``elastic.rule``...).

The same keys are used by ``perdpp train --set key=value``, TOML experiment files, the
tuning search space, the results store's config hash and the leaderboards.

- ``KEYS``: every key with its default, type and meaning (``perdpp config --list``).
- ``build(agent, sampler, overrides)``: an ``ExperimentConfig`` from a registry name and
  overrides (values may be strings from the CLI; they are parsed by the key's type).
- ``ExperimentConfig.flat()``: ``{key: value}`` for every key, JSON-able.
- ``config_hash(cfg)``: a stable sha256 of the flat dict (no seed is part of a config).

``pded`` is a named combination, ``elastic`` + ``per_dpp``: its config is the elastic
config with the per_dpp sampler, so the two spellings have the same hash.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from perdpp.agents.mechanisms import LEARNERS

# ---------------------------------------------------------------------------
# Field helper: the documentation and validity rule live next to the default.


def _f(
    default: Any,
    doc: str,
    *,
    choices: tuple[str, ...] | None = None,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> Any:
    return field(default=default, metadata={"doc": doc, "choices": choices, "lo": lo, "hi": hi, "lo_open": lo_open})


@dataclass(frozen=True)
class AgentConfig:
    """The learner: Q-network, DQN update, exploration."""

    name: str = _f(
        "dqn", f"learner: {' | '.join(LEARNERS)} (pded = elastic + per_dpp with the paper's weights)", choices=LEARNERS
    )
    hidden: tuple[int, ...] = _f(
        (64, 64), "hidden layer sizes of the MLP Q-network (network=minatar: its one dense layer), comma-separated"
    )
    network: str = _f(
        "mlp",
        "the Q-network: mlp (ReLU layers of agent.hidden; agents.mlp) | minatar (the MinAtar paper's: one 3x3 "
        "convolution to 16 channels, stride 1, no padding, ReLU, one dense ReLU layer of agent.hidden, an output "
        "per action; agents.convnet), for image observations (height, width, channels)",
        choices=("mlp", "minatar"),
    )
    lr: float = _f(1e-3, "the optimiser's learning rate", lo=0.0, lo_open=True)
    adam_eps: float = _f(1e-8, "Adam epsilon", lo=0.0, lo_open=True)
    optimizer: str = _f(
        "adam",
        "adam (Kingma and Ba, as torch.optim.Adam) | rmsprop (as torch.optim.RMSprop without momentum; agents.rmsprop)",
        choices=("adam", "rmsprop"),
    )
    rmsprop_alpha: float = _f(0.99, "rmsprop: smoothing constant of the averages (torch's alpha)", lo=0.0, hi=1.0)
    rmsprop_eps: float = _f(1e-8, "rmsprop: added to the root of the mean square", lo=0.0, lo_open=True)
    rmsprop_centered: bool = _f(False, "rmsprop: centred (divide by the gradient's estimated standard deviation)")
    gamma: float = _f(
        0.9,
        "discount factor per env step (the paper reward pays +100 per closer step, so with gamma >~ 0.95 a "
        "closer-closer-closer-farther loop outvalues the goal)",
        lo=0.0,
        hi=1.0,
        lo_open=True,
    )
    batch_size: int = _f(32, "transitions per seed per gradient update", lo=1)
    learning_starts: int = _f(1000, "env steps per seed before the first update", lo=0)
    train_freq: int = _f(1, "env steps between training steps (1 = one training step per env step)", lo=1)
    gradient_steps: int = _f(
        1, "gradient updates at each training step, each on its own sampled batch (SB3's gradient_steps)", lo=1
    )
    target_period: int = _f(
        500, "hard copies of the online net into the target net every this many agent.target_unit", lo=1
    )
    target_unit: str = _f(
        "updates",
        "what agent.target_period counts: updates (gradient updates) | env_steps (env steps per seed: the "
        "copy follows the training of every step t with t % target_period == 0 from the first update on, "
        "as CleanRL and SB3 count theirs)",
        choices=("updates", "env_steps"),
    )
    eps_start: float = _f(1.0, "epsilon-greedy: initial exploration probability", lo=0.0, hi=1.0)
    eps_end: float = _f(0.05, "epsilon-greedy: final exploration probability", lo=0.0, hi=1.0)
    eps_decay_steps: int = _f(20000, "env steps over which epsilon decays linearly from eps_start to eps_end", lo=1)
    eps_decay_start: int = _f(0, "env step at which the decay begins (epsilon is eps_start before it)", lo=0)
    loss: str = _f(
        "huber",
        "TD loss: huber (smooth L1, delta 1) | mse; weighted by the sampler's IS weights",
        choices=("huber", "mse"),
    )
    double: bool = _f(False, "Double-DQN target (online net picks a', target net values it)")
    n_step: int = _f(3, "nstep only: fixed number of rewards per transition (Eq. 3.1)", lo=1)
    reward_scale: float = _f(
        0.01,
        "rewards are multiplied by this before storage (paper rewards are +-100..500); "
        "reported returns stay in paper units; at most 1e30, so that stored rewards stay finite in float32",
        lo=0.0,
        hi=1e30,
        lo_open=True,
    )
    max_grad_norm: float = _f(10.0, "clip each seed's gradient to this global L2 norm (0 = no clipping)", lo=0.0)


@dataclass(frozen=True)
class ElasticConfig:
    """The elastic step (Table 3.1 / section 2.4): memory bank, HDBSCAN, segment rule."""

    rule: str = _f(
        "section",
        "section: section 2.4 / Elastic Step DQN (same label -> extend, different -> store) | "
        "table: Table 3.1 as written (same label -> store, different -> extend). The default is the "
        "elastic study's choice (leaderboards/elastic.md, rule fixed before its runs: the configuration "
        "whose mean step d+1 is large early and decreases on all three maps, as section 3.4 observed; "
        "ties: table, smallest cap, noise different). No table configuration passed; section, "
        "noise different, cap 4 did",
        choices=("table", "section"),
    )
    bank_size: int = _f(256, "memory bank: most recent visited-state feature vectors clustered by HDBSCAN", lo=8)
    min_cluster_size: int = _f(5, "HDBSCAN min_cluster_size", lo=2)
    min_samples: int = _f(0, "HDBSCAN min_samples (0 = min_cluster_size, scikit-learn's default)", lo=0)
    refit_every: int = _f(
        10,
        "refit HDBSCAN every k env steps; in between, a state takes the label of its "
        "nearest neighbour in the last fitted bank",
        lo=1,
    )
    noise: str = _f(
        "different",
        "how HDBSCAN's noise label -1 compares: different (noise never matches) | "
        "same (noise matches noise) | own-cluster (each noise point is its own cluster)",
        choices=("different", "same", "own-cluster"),
    )
    max_d: int = _f(
        4,
        "cap on a segment's length in env steps (the buffer's steps = d+1); a full segment is stored. "
        "4: the smallest of the elastic study's caps (4, 8, 16) that passed its step-length test",
        lo=1,
    )
    features: str = _f(
        "q", "what is clustered: q (Q-value vectors, the paper) | hidden (penultimate layer)", choices=("q", "hidden")
    )


def _with_source(name: str) -> str:
    """A sampler's name with where its rule comes from, as ``config --list`` shows it."""
    from perdpp.samplers.registry import get

    source = getattr(get(name), "source", "")
    return f"{name} ({source})" if source else name


def _sampler_config() -> type:
    """``SamplerConfig``: ``name`` and ``capacity``, then one key per parameter of the registered samplers.

    The parameters' defaults, docs and checks are the samplers' own (``Params`` fields,
    ``samplers.registry.config_fields``), so a sampler with parameters, a plugin's
    included, is one file; a parameter a sampler does not have is ignored by it.
    """
    from perdpp.samplers.registry import available, config_fields

    fields: list[tuple[str, Any, Any]] = [
        ("name", str, _f("uniform", f"replay sampler: {' | '.join(_with_source(n) for n in available())}")),
        ("capacity", int, _f(50000, "replay capacity per seed (transitions or segments)", lo=1)),
    ]
    for name, (f, _) in config_fields().items():
        md = f.metadata
        fields.append(
            (
                name,
                f.type,
                _f(
                    f.default,
                    md.get("doc", f"sampler parameter {name}"),
                    choices=md.get("choices"),
                    lo=md.get("lo"),
                    hi=md.get("hi"),
                    lo_open=md.get("lo_open", False),
                ),
            )
        )
    cls = dataclasses.make_dataclass("SamplerConfig", fields, frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = "The replay sampler (samplers package); parameters a sampler does not use are ignored by it."
    return cls


SamplerConfig = _sampler_config()


@dataclass(frozen=True)
class EnvConfig:
    """The task: the maze, the multi-agent maze, or a Gymnasium id (``env.kind``)."""

    map: str = _f(
        "map1",
        "map1..map3, <family>@<seed> (e.g. sparse16@3), or a map file path; with env.kind=gym the "
        "Gymnasium id (e.g. CartPole-v1)",
    )
    max_episode_steps: int = _f(
        100,
        "maze episode truncation (a truncated episode is a failure); not for env.kind=gym, whose episodes "
        "end at the id's registered time limit (CartPole-v1: 500)",
        lo=1,
    )
    random_start: bool = _f(
        False, "maze only: start training episodes from random free cells instead of the map's start"
    )
    reward: str = _f(
        "paper",
        "paper: eq. 3.2 (+100 closer, -100 farther; a loop of closer moves earns almost as much "
        "as the goal) | potential: goal, obstacle and stationary rewards plus potential-based shaping "
        "gamma*phi(s') - phi(s), phi = -100 * distance to the goal, at agent.gamma (in discounted return a loop "
        "earns nothing from it; it did not stop the Table 3.1 reading's loops: leaderboards/elastic.md)",
        choices=("paper", "potential"),
    )
    kind: str = _f(
        "single",
        "single: the paper's maze, one agent | multi: the PettingZoo multi-agent maze, "
        "parameter-shared agents (agents.multi; env.map may be a letters map such as multi_cross) | "
        "gym: the Gymnasium id in env.map (any with a Discrete action space and a float or boolean Box "
        "observation, flattened; MinAtar/ ids with the minatar extra; its registered time limit, not "
        "env.max_episode_steps; metric: episode return, "
        "result agents.gym_result.GymRunResult; env.max_episode_steps, env.random_start, env.reward, "
        "env.agents and env.placement_seed are refused off their defaults)",
        choices=("single", "multi", "gym"),
    )
    agents: int = _f(
        0, "multi only: number of agents; 0 = every agent of a letters map, or 3 placed on a single-agent map", lo=0
    )
    placement_seed: int = _f(0, "multi only: seed that places the agents' starts and goals on a single-agent map", lo=0)


@dataclass(frozen=True)
class TrainConfig:
    """The paper's protocol: epochs of E env steps per seed."""

    epochs: int = _f(100, "number of epochs", lo=1)
    epoch_steps: int = _f(500, "env steps per seed per epoch (mazes: must be >= env.max_episode_steps)", lo=1)
    final_window: int = _f(
        10, "final convergence success = mean success rate of the last N epochs (all if fewer)", lo=1
    )
    eval_episodes: int = _f(
        0,
        "gym only: greedy episodes per seed after the last epoch, from the seed's evaluation stream (the "
        "first reset seeded, the rest continuing it); their mean return is the result's eval_return",
        lo=0,
    )


SECTIONS: dict[str, type] = {
    "agent": AgentConfig,
    "elastic": ElasticConfig,
    "sampler": SamplerConfig,
    "env": EnvConfig,
    "train": TrainConfig,
}


@dataclass(frozen=True)
class ExperimentConfig:
    """One cell of an experiment: everything except the seed."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    elastic: ElasticConfig = field(default_factory=ElasticConfig)
    sampler: SamplerConfig = field(default_factory=SamplerConfig)  # type: ignore[valid-type]
    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    @property
    def label(self) -> str:
        """The name results are shown under: ``pded`` for elastic + per_dpp with the paper's weights (the
        paper's algorithm), else the learner's name."""
        if (
            self.agent.name == "elastic"
            and self.sampler.name == "per_dpp"
            and getattr(self.sampler, "weights", None) == "paper"
        ):
            return "pded"
        return self.agent.name

    def flat(self) -> dict[str, object]:
        """``{dotted key: value}`` for every key, JSON-able (tuples become lists)."""
        out: dict[str, object] = {}
        for section in SECTIONS:
            obj = getattr(self, section)
            for f in dataclasses.fields(obj):
                v = getattr(obj, f.name)
                out[f"{section}.{f.name}"] = list(v) if isinstance(v, tuple) else v
        return out

    def get(self, key: str) -> object:
        """The value of one dotted key."""
        section, _, name = key.partition(".")
        if section not in SECTIONS or name not in _FIELDS[section]:
            raise ValueError(_unknown(key))
        return getattr(getattr(self, section), name)

    def replace(self, overrides: Mapping[str, object]) -> ExperimentConfig:
        """A copy with some keys changed (parsed and validated like ``build``'s overrides)."""
        return _apply(self, overrides)


@dataclass(frozen=True)
class KeySpec:
    """One configuration key as ``perdpp config --list`` shows it."""

    key: str
    default: object
    type: str
    doc: str
    choices: tuple[str, ...] | None


_FIELDS: dict[str, dict[str, dataclasses.Field]] = {
    s: {f.name: f for f in dataclasses.fields(cls)} for s, cls in SECTIONS.items()
}


def _type_name(f: dataclasses.Field) -> str:
    t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    return {"tuple[int, ...]": "int list"}.get(t, t)


KEYS: tuple[KeySpec, ...] = tuple(
    KeySpec(
        f"{s}.{f.name}",
        list(f.default) if isinstance(f.default, tuple) else f.default,
        _type_name(f),
        f.metadata["doc"],
        f.metadata["choices"],
    )
    for s in SECTIONS
    for f in _FIELDS[s].values()
)
KEY_NAMES: tuple[str, ...] = tuple(k.key for k in KEYS)


def _unknown(key: str) -> str:
    import difflib

    section = key.partition(".")[0]
    close = difflib.get_close_matches(key, KEY_NAMES, n=3)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    if section in SECTIONS:
        hint += f"; valid {section} keys: {', '.join(f'{section}.{n}' for n in _FIELDS[section])}"
    elif not close:
        hint = f" (valid sections: {', '.join(SECTIONS)}; perdpp config --list shows every key)"
    return f"unknown config key {key!r}{hint}"


_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _parse(key: str, f: dataclasses.Field, raw: object) -> object:
    """Parse one value (a string from the CLI or a typed value from code/TOML) and validate it."""
    t = _type_name(f)
    md = f.metadata
    try:
        if t == "bool":
            if isinstance(raw, bool):
                val: object = raw
            elif isinstance(raw, str) and raw.strip().lower() in _TRUE | _FALSE:
                val = raw.strip().lower() in _TRUE
            else:
                raise ValueError
        elif t == "int":
            if isinstance(raw, bool):
                raise ValueError
            if isinstance(raw, int):
                val = raw
            elif isinstance(raw, float) and raw.is_integer():
                val = int(raw)
            elif isinstance(raw, str):
                val = int(raw.strip().replace("_", ""))
            else:
                raise ValueError
        elif t == "float":
            if isinstance(raw, bool):
                raise ValueError
            val = float(raw.strip()) if isinstance(raw, str) else float(raw)  # type: ignore[arg-type]
            if val != val or val in (float("inf"), float("-inf")):
                raise ValueError
        elif t == "str":
            if not isinstance(raw, str) or not raw.strip():
                raise ValueError
            val = raw.strip()
        elif t == "int list":
            items = raw.split(",") if isinstance(raw, str) else list(raw)  # type: ignore[arg-type]
            val = tuple(int(x) if not isinstance(x, str) else int(x.strip()) for x in items)
            if not val or any(v < 1 for v in val):
                raise ValueError
        else:  # pragma: no cover - a field type we forgot to handle is our bug
            raise TypeError(f"config key {key}: unhandled type {t}")
    except (ValueError, TypeError, AttributeError):
        raise ValueError(f"config key {key}: bad value {raw!r} (expected {_expect(t, md)})") from None
    choices = md["choices"]
    if choices and val not in choices:
        raise ValueError(f"config key {key}: bad value {raw!r} (valid: {', '.join(choices)})")
    lo, hi = md["lo"], md["hi"]
    if lo is not None and (val < lo or (md["lo_open"] and val == lo)):  # type: ignore[operator]
        raise ValueError(f"config key {key}: bad value {raw!r} (expected {_expect(t, md)})")
    if hi is not None and val > hi:  # type: ignore[operator]
        raise ValueError(f"config key {key}: bad value {raw!r} (expected {_expect(t, md)})")
    return val


def _expect(t: str, md: Mapping[str, Any]) -> str:
    if md["choices"]:
        return "one of " + ", ".join(md["choices"])
    rng = ""
    lo, hi = md["lo"], md["hi"]
    if lo is not None and hi is not None:
        rng = f" in {'(' if md['lo_open'] else '['}{lo}, {hi}]"
    elif lo is not None:
        rng = f" {'>' if md['lo_open'] else '>='} {lo}"
    return {"bool": "true or false", "int list": "comma-separated positive ints, e.g. 64,64"}.get(t, f"{t}{rng}")


def _apply(cfg: ExperimentConfig, overrides: Mapping[str, object]) -> ExperimentConfig:
    changes: dict[str, dict[str, object]] = {}
    for key, raw in overrides.items():
        section, _, name = str(key).partition(".")
        if section not in SECTIONS or name not in _FIELDS[section]:
            raise ValueError(_unknown(str(key)))
        changes.setdefault(section, {})[name] = _parse(str(key), _FIELDS[section][name], raw)
    new = dataclasses.replace(cfg, **{s: dataclasses.replace(getattr(cfg, s), **kv) for s, kv in changes.items()})
    validate(new)
    return new


def validate(cfg: ExperimentConfig) -> None:
    """Cross-key checks; raises ``ValueError`` naming the keys."""
    from perdpp.samplers import available as sampler_names

    names = sampler_names()
    if cfg.sampler.name not in names:
        raise ValueError(f"config key sampler.name: unknown sampler {cfg.sampler.name!r} (valid: {', '.join(names)})")
    if cfg.env.kind == "gym":
        _validate_gym(cfg)
    elif cfg.train.eval_episodes:
        raise ValueError(
            "config key train.eval_episodes: only with env.kind=gym (a maze's greedy evaluation is its "
            "end-of-epoch rollout)"
        )
    elif cfg.train.epoch_steps < cfg.env.max_episode_steps:
        raise ValueError(
            f"config key train.epoch_steps: {cfg.train.epoch_steps} is below env.max_episode_steps "
            f"{cfg.env.max_episode_steps} (every epoch must be able to end an episode)"
        )
    if cfg.sampler.capacity < cfg.agent.batch_size:
        raise ValueError(
            f"config key sampler.capacity: {cfg.sampler.capacity} is below agent.batch_size {cfg.agent.batch_size}"
        )
    if cfg.agent.network == "minatar" and (cfg.env.kind != "gym" or len(cfg.agent.hidden) != 1):
        key = "env.kind" if cfg.env.kind != "gym" else "agent.hidden"
        raise ValueError(
            f"config key {key}: agent.network=minatar takes an image observation (env.kind=gym, a MinAtar/ id) and "
            "one dense layer (agent.hidden=128, the paper's)"
        )
    if cfg.agent.eps_end > cfg.agent.eps_start:
        raise ValueError("config key agent.eps_end: must not exceed agent.eps_start")
    if cfg.env.kind != "multi" and (cfg.env.agents or cfg.env.placement_seed):
        key = "env.agents" if cfg.env.agents else "env.placement_seed"
        raise ValueError(f"config key {key}: only meaningful with env.kind=multi")
    if cfg.env.kind == "multi" and cfg.env.reward != "paper":
        raise ValueError("config key env.reward: the multi-agent maze has the paper's reward only (valid: paper)")
    if cfg.elastic.min_samples > cfg.elastic.bank_size or cfg.elastic.min_cluster_size > cfg.elastic.bank_size:
        raise ValueError("config key elastic.min_cluster_size: must not exceed elastic.bank_size")


def _validate_gym(cfg: ExperimentConfig) -> None:
    """The maze-only keys stay at their defaults with ``env.kind = "gym"`` (the id itself is checked where the
    task is made: ``envs.gym_spec.load_gym_task``)."""
    env = cfg.env
    if env.max_episode_steps != _FIELDS["env"]["max_episode_steps"].default:
        raise ValueError(
            "config key env.max_episode_steps: not with env.kind=gym (a Gymnasium task ends at its "
            "registered time limit)"
        )
    for key in ("random_start", "reward"):
        if getattr(env, key) != _FIELDS["env"][key].default:
            raise ValueError(f"config key env.{key}: maze only, not with env.kind=gym")


def build(agent: str, sampler: str | None = None, overrides: Mapping[str, object] | None = None) -> ExperimentConfig:
    """The configuration of a registered agent with optional sampler and key overrides.

    ``agent`` is a registry name (``agents.available()``); ``sampler`` defaults to the
    agent's documented default sampler (``agents.default_sampler``). ``overrides`` maps
    dotted keys to values (strings are parsed by type). Unknown agent, key or a bad value
    raises ``ValueError`` naming it and what is valid.
    """
    from perdpp.agents.registry import spec

    sp = spec(agent)
    overrides = dict(overrides or {})
    for key, given in (("agent.name", sp.learner), ("sampler.name", sampler)):
        if key in overrides and given is not None and str(overrides[key]).strip() != given:
            if key == "agent.name":
                raise ValueError(f"config key agent.name: {overrides[key]!r} contradicts agent {agent!r}")
            raise ValueError(f"config key sampler.name: {overrides[key]!r} contradicts sampler {sampler!r}")
    base = dict(sp.overrides)
    base["agent.name"] = sp.learner
    base["sampler.name"] = sampler if sampler is not None else overrides.get("sampler.name", sp.default_sampler)
    base.update({k: v for k, v in overrides.items() if k not in ("agent.name", "sampler.name")})
    return _apply(ExperimentConfig(), base)


def from_flat(flat: Mapping[str, object]) -> ExperimentConfig:
    """Rebuild a config from ``flat()`` output (e.g. a saved run); unknown keys raise."""
    return _apply(ExperimentConfig(), dict(flat))


#: The keys that were in every config hash when the general rule below was made, hashed
#: always so that those hashes (and the stores keyed by them) stay as they were. Never
#: add to this set: any other key enters the hash only when it differs from its
#: default, so adding a key never invalidates a store.
_HASHED_ALWAYS = frozenset(
    {
        "agent.name",
        "agent.hidden",
        "agent.lr",
        "agent.adam_eps",
        "agent.gamma",
        "agent.batch_size",
        "agent.learning_starts",
        "agent.train_freq",
        "agent.target_period",
        "agent.eps_start",
        "agent.eps_end",
        "agent.eps_decay_steps",
        "agent.loss",
        "agent.double",
        "agent.n_step",
        "agent.reward_scale",
        "agent.max_grad_norm",
        "elastic.rule",
        "elastic.bank_size",
        "elastic.min_cluster_size",
        "elastic.min_samples",
        "elastic.refit_every",
        "elastic.noise",
        "elastic.max_d",
        "elastic.features",
        "sampler.name",
        "sampler.capacity",
        "sampler.alpha",
        "sampler.beta0",
        "sampler.beta_steps",
        "sampler.eps",
        "sampler.weight_norm",
        "sampler.candidate_multiple",
        "sampler.refresh",
        "sampler.kernel",
        "sampler.bandwidth",
        "sampler.map_eps",
        "env.map",
        "env.max_episode_steps",
        "env.random_start",
        "train.epochs",
        "train.epoch_steps",
        "train.final_window",
    }
)

_DEFAULTS: dict[str, object] = {k.key: k.default for k in KEYS}


def sampler_label(flat: Mapping[str, object]) -> str:
    """How results name a flat config's sampler: ``sampler.name``, and ``per_dpp[paper]`` for per_dpp with its
    paper weights (a config recorded before ``sampler.weights`` existed had them)."""
    name = str(flat.get("sampler.name"))
    if name == "per_dpp" and flat.get("sampler.weights", "paper") == "paper":
        return "per_dpp[paper]"
    return name


def config_hash(cfg: ExperimentConfig) -> str:
    """Stable sha256 (hex) of the flat config: sorted keys, canonical JSON; seeds are not part of it.

    A key outside ``_HASHED_ALWAYS`` (the multi-agent keys, plugin samplers' keys, every
    key added since) enters it only when it differs from its default.
    """
    flat = {
        k: v
        for k, v in cfg.flat().items()
        if k != "seed" and (k in _HASHED_ALWAYS or k not in _DEFAULTS or v != _DEFAULTS[k])
    }
    blob = json.dumps(flat, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()
