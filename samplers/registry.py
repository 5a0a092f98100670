"""Sampler registry: a dict filled by a decorator and the ``perdpp.samplers`` entry points.

A sampler's parameters are the fields of its frozen dataclass ``Params``, each declared
with :func:`param` (default, one-line doc, and the bounds or choices the config checks).
They are the config keys ``sampler.<field>`` (:func:`config_fields`: one key per field
name over every registered sampler, plugins included), and the Params docstring lists
them, generated from the same declarations.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from perdpp.samplers.base import Sampler
    from perdpp.samplers.buffer import ReplayBuffer
    from perdpp.samplers.group import GroupedReplay

ENTRY_POINT_GROUP = "perdpp.samplers"

_REGISTRY: dict[str, type[Sampler]] = {}
_entry_points_loaded = False


def param(
    default: Any,
    doc: str,
    *,
    choices: tuple[str, ...] | None = None,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> Any:
    """A ``Params`` field: its default, a one-line doc and what the config accepts (``choices`` or a range)."""
    return dataclasses.field(
        default=default, metadata={"doc": doc, "choices": choices, "lo": lo, "hi": hi, "lo_open": lo_open}
    )


def _document(params: type) -> None:
    """Append each field's doc and default to the ``Params`` docstring (once)."""
    if getattr(params, "_documented", None) is params:
        return
    lines = [
        f"    {f.name}: {f.metadata['doc']}. Default {f.default!r}."
        for f in dataclasses.fields(params)
        if "doc" in f.metadata
    ]
    if lines:
        params.__doc__ = (params.__doc__ or "").rstrip() + "\n\n    Attributes:\n" + "\n".join(lines) + "\n"
    params._documented = params  # type: ignore[attr-defined]


def register(name: str) -> Callable[[type[Sampler]], type[Sampler]]:
    """Class decorator: register a :class:`samplers.Sampler` subclass under ``name``."""

    def deco(cls: type[Sampler]) -> type[Sampler]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"sampler {name!r} is already registered by {_REGISTRY[name].__qualname__}")
        cls.name = name
        _REGISTRY[name] = cls
        if dataclasses.is_dataclass(cls.Params):
            _document(cls.Params)
        return cls

    return deco


def _load_entry_points() -> None:
    # Third-party samplers: an entry point ``name = "pkg.module:SamplerClass"``.
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            cls = ep.load()
            register(ep.name)(cls)


def available() -> list[str]:
    """Sorted names of all registered samplers (built-ins and entry points)."""
    _load_entry_points()
    return sorted(_REGISTRY)


def get(name: str) -> type[Sampler]:
    """The sampler class registered as ``name``; ValueError listing valid names otherwise."""
    _load_entry_points()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown sampler {name!r}; valid: {', '.join(sorted(_REGISTRY))}") from None


def param_defaults(name: str) -> dict[str, Any]:
    """``{param: default}`` of sampler ``name`` (the config keys ``sampler.<param>``)."""
    return {f.name: f.default for f in dataclasses.fields(get(name).Params)}


def config_fields() -> dict[str, tuple[dataclasses.Field, bool]]:
    """Every sampler parameter as one config key: ``{field name: (field, built in)}``.

    Built-in samplers first (``per_dpp``, whose fields include those of ``per`` and
    ``dpp``, sets the order), then plugins in name order. ``built in`` is False for a
    key only plugins have. Two samplers declaring one name with different defaults or
    types is a ValueError naming both: a key has one default.
    """
    names = available()
    builtin = [n for n in names if _REGISTRY[n].__module__.startswith("perdpp.samplers.")]
    ordered = sorted(builtin, key=lambda n: -len(dataclasses.fields(_REGISTRY[n].Params))) + [
        n for n in names if n not in builtin
    ]
    out: dict[str, tuple[dataclasses.Field, bool]] = {}
    owner: dict[str, str] = {}
    for n in ordered:
        for f in dataclasses.fields(_REGISTRY[n].Params):
            if f.name in ("name", "capacity"):
                raise ValueError(f"sampler {n!r}: parameter {f.name!r} clashes with the config key sampler.{f.name}")
            if f.name in out:
                seen = out[f.name][0]
                if (seen.default, str(seen.type)) != (f.default, str(f.type)):
                    raise ValueError(
                        f"samplers {owner[f.name]!r} and {n!r} both declare parameter {f.name!r} with "
                        f"different defaults or types ({seen.default!r}: {seen.type}, "
                        f"{f.default!r}: {f.type}); a config key has one default"
                    )
                continue
            out[f.name], owner[f.name] = (f, n in builtin), n
    return out


def build_params(name: str, params: dict[str, Any]) -> Any:
    """Validated ``Params`` instance of sampler ``name``; ValueError on unknown/bad values."""
    cls = get(name)
    valid = [f.name for f in dataclasses.fields(cls.Params)]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {', '.join(map(repr, unknown))} for sampler {name!r}; "
            f"valid: {', '.join(valid) if valid else '(none)'}"
        )
    return cls.Params(**params)


def _obs_shape(obs_shape: int | Sequence[int]) -> tuple[int, ...]:
    if isinstance(obs_shape, (int,)) and not isinstance(obs_shape, bool):
        return (int(obs_shape),)
    shape = tuple(int(x) for x in obs_shape)
    if any(x < 1 for x in shape):
        raise ValueError(f"obs_shape entries must be >= 1, got {tuple(obs_shape)}")
    return shape


def make_group(
    name: str,
    num_groups: int,
    capacity: int,
    obs_shape: int | Sequence[int],
    seeds: Sequence[int],
    *,
    num_actions: int | None = None,
    obs_dtype: Any = np.float32,
    **params: Any,
) -> GroupedReplay:
    """``num_groups`` independent buffers of rule ``name`` driven in lockstep.

    Buffer ``s`` draws only from ``np.random.default_rng(seeds[s])``, so it
    behaves exactly like ``make(name, capacity, obs_shape, seed=seeds[s], **params)``
    fed the same transitions. ``num_actions``: actions outside ``[0, num_actions)``
    are refused on ``add`` (without it, negative ones are). ``obs_dtype``: how
    observations are stored, float32 (default) or bool (one byte per element, for
    observations that are all 0 or 1, which ``add`` checks; see
    :mod:`samplers.storage`). Batches are float32 either way, with the same values.
    """
    from perdpp.samplers.group import GroupedReplay
    from perdpp.samplers.storage import check_obs_dtype

    cls = get(name)
    p = build_params(name, params)
    if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
        raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
    if isinstance(num_groups, bool) or not isinstance(num_groups, int) or num_groups < 1:
        raise ValueError(f"num_groups must be an integer >= 1, got {num_groups!r}")
    seeds = [int(s) for s in seeds]
    if len(seeds) != num_groups:
        raise ValueError(f"seeds must have num_groups={num_groups} entries, got {len(seeds)}")
    if num_actions is not None and (
        isinstance(num_actions, bool) or not isinstance(num_actions, int) or num_actions < 1
    ):
        raise ValueError(f"num_actions must be an integer >= 1, got {num_actions!r}")
    return GroupedReplay(
        cls, num_groups, capacity, _obs_shape(obs_shape), seeds, p, num_actions, check_obs_dtype(obs_dtype)
    )


def make(
    name: str,
    capacity: int,
    obs_shape: int | Sequence[int],
    seed: int = 0,
    *,
    num_actions: int | None = None,
    obs_dtype: Any = np.float32,
    **params: Any,
) -> ReplayBuffer:
    """A replay buffer of ``capacity`` transitions sampled by rule ``name``.

    ``params`` are the rule's parameters (see ``param_defaults(name)``).
    Unknown names or parameters, and bad values, raise ValueError. ``num_actions``
    and ``obs_dtype`` as in :func:`make_group`.
    """
    from perdpp.samplers.buffer import ReplayBuffer

    return ReplayBuffer(
        make_group(name, 1, capacity, obs_shape, [seed], num_actions=num_actions, obs_dtype=obs_dtype, **params)
    )
