"""The search space: which configuration keys a study varies, and over what range.

Optuna parameter names are the configuration namespace's dotted keys
(``sampler.alpha``), so a trial's parameters are ``--set`` overrides as they are.

Default space (PDED's replay parameters):

==============================  =====  ==============  =============================================
key                             type   range           why this range
==============================  =====  ==============  =============================================
``sampler.candidate_multiple``  int    1 .. 16         K = c * B candidates; c = 1 is plain PER, c =
                                                       16 is 512 candidates at B = 32 (greedy MAP
                                                       still ~1 ms)
``sampler.alpha``               float  0 .. 1          PER priority exponent: 0 uniform, 1 fully
                                                       proportional
``sampler.beta0``               float  0 .. 1          initial IS-weight exponent (annealed to 1)
==============================  =====  ==============  =============================================

Extras, switched on by name with ``--extra NAME[,NAME...]`` (see ``EXTRAS``):

- ``lr``: ``agent.lr``, float, log 1e-4 .. 3e-3 (Adam; the default 1e-3 sits inside).
- ``target_period``: ``agent.target_period``, int, log 50 .. 2000 gradient updates.
- ``bandwidth_scale``: ``sampler.bandwidth``, float, log 0.1 .. 10, the DPP Gaussian
  kernel's bandwidth in feature units (the config's default 0 means "median pairwise
  distance", which a log range cannot express; searching replaces it).
- ``eps_schedule``: ``agent.eps_decay_steps`` int log 1000 .. 20000 env steps and
  ``agent.eps_end`` float 0.01 .. 0.2.

A ``--space FILE`` (TOML) overrides ranges. Each parameter is a table named by its key,
either nested (``[sampler.alpha]``) or quoted (``["sampler.alpha"]``), with the fields
``low``, ``high``, ``log``, ``step``, ``choices`` and ``enabled``::

    [sampler.candidate_multiple]
    low = 2
    high = 8

    [agent.lr]            # an extra: naming it switches it on
    low = 1e-4
    high = 1e-3
    log = true

    [sampler.beta0]
    enabled = false       # not searched: the config default (or --set) applies

    [agent.gamma]         # any numeric config key may be added with a full range
    low = 0.9
    high = 0.99

    [elastic.rule]        # categorical keys take choices
    choices = ["table", "section"]

Unknown keys or fields, an empty or inverted range (``low >= high``), a log range with
``low <= 0`` and an empty ``choices`` list raise ``ValueError`` with one line.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import optuna

Kind = Literal["int", "float", "categorical"]
Scalar = int | float | str | bool

_FIELDS = ("low", "high", "log", "step", "choices", "enabled")


@dataclass(frozen=True)
class ParamSpec:
    """One searched key: its Optuna distribution and why the range is what it is."""

    key: str
    kind: Kind
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple[Scalar, ...] = ()
    doc: str = ""

    def check(self) -> None:
        """Raise ``ValueError`` (one line naming the key) if the range is unusable."""
        if self.kind == "categorical":
            if not self.choices:
                raise ValueError(f"search space: {self.key}: empty choices")
            if len(set(self.choices)) != len(self.choices):
                raise ValueError(f"search space: {self.key}: repeated choices {list(self.choices)}")
            return
        if self.low is None or self.high is None:
            raise ValueError(f"search space: {self.key}: needs both low and high")
        for name, v in (("low", self.low), ("high", self.high)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"search space: {self.key}: {name} must be a finite number, got {v!r}")
            if self.kind == "int" and not float(v).is_integer():
                raise ValueError(f"search space: {self.key}: {name} must be an integer, got {v!r}")
        if self.low >= self.high:
            what = "empty" if self.low == self.high else "inverted"
            raise ValueError(f"search space: {self.key}: {what} range [{self.low}, {self.high}] (need low < high)")
        if self.log and self.low <= 0:
            raise ValueError(f"search space: {self.key}: log range needs low > 0, got {self.low}")
        if self.step is not None:
            if self.log:
                raise ValueError(f"search space: {self.key}: step and log cannot be combined")
            if isinstance(self.step, bool) or not isinstance(self.step, (int, float)) or self.step <= 0:
                raise ValueError(f"search space: {self.key}: step must be a positive number, got {self.step!r}")
            if self.kind == "int" and not float(self.step).is_integer():
                raise ValueError(f"search space: {self.key}: step must be an integer, got {self.step!r}")

    def distribution(self) -> optuna.distributions.BaseDistribution:
        """The Optuna distribution of this parameter (the range must have passed ``check``)."""
        if self.kind == "categorical":
            return optuna.distributions.CategoricalDistribution(list(self.choices))
        if self.kind == "int":
            return optuna.distributions.IntDistribution(
                int(self.low), int(self.high), log=self.log, step=int(self.step or 1)
            )  # type: ignore[arg-type]
        return optuna.distributions.FloatDistribution(
            float(self.low),
            float(self.high),
            log=self.log,  # type: ignore[arg-type]
            step=None if self.step is None else float(self.step),
        )

    def suggest(self, trial: optuna.Trial) -> Scalar:
        """Draw (or, for an enqueued retry, replay) this parameter's value in ``trial``."""
        if self.kind == "categorical":
            return trial.suggest_categorical(self.key, list(self.choices))  # type: ignore[arg-type]
        if self.kind == "int":
            return trial.suggest_int(
                self.key,
                int(self.low),
                int(self.high),  # type: ignore[arg-type]
                step=int(self.step or 1),
                log=self.log,
            )
        return trial.suggest_float(
            self.key,
            float(self.low),
            float(self.high),  # type: ignore[arg-type]
            step=None if self.step is None else float(self.step),
            log=self.log,
        )

    def midpoint(self) -> Scalar:
        """A value inside the range, used to validate the configuration before any trial runs."""
        if self.kind == "categorical":
            return self.choices[0]
        lo, hi = float(self.low), float(self.high)  # type: ignore[arg-type]
        mid = math.sqrt(lo * hi) if self.log else (lo + hi) / 2
        return int(round(mid)) if self.kind == "int" else mid

    def describe(self) -> str:
        """``int 1..16``, ``float log 0.0001..0.003`` or ``one of table, section``."""
        if self.kind == "categorical":
            return "one of " + ", ".join(str(c) for c in self.choices)
        scale = " log" if self.log else ""
        step = f" step {self.step}" if self.step is not None else ""
        return f"{self.kind}{scale} {self.low}..{self.high}{step}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form, stored in the study so a resumed run can check it searches the same space."""
        return {
            "key": self.key,
            "kind": self.kind,
            "low": self.low,
            "high": self.high,
            "log": self.log,
            "step": self.step,
            "choices": list(self.choices),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ParamSpec:
        """Inverse of ``to_dict``."""
        return cls(
            key=d["key"],
            kind=d["kind"],
            low=d.get("low"),
            high=d.get("high"),
            log=bool(d.get("log")),
            step=d.get("step"),
            choices=tuple(d.get("choices") or ()),
        )


DEFAULT: tuple[ParamSpec, ...] = (
    ParamSpec(
        "sampler.candidate_multiple",
        "int",
        1,
        16,
        doc="K = c * B PER candidates before the DPP picks B; 1 is plain PER",
    ),
    ParamSpec("sampler.alpha", "float", 0.0, 1.0, doc="PER priority exponent: 0 uniform, 1 proportional"),
    ParamSpec("sampler.beta0", "float", 0.0, 1.0, doc="initial IS-weight exponent, annealed linearly to 1"),
)

EXTRAS: dict[str, tuple[ParamSpec, ...]] = {
    "lr": (ParamSpec("agent.lr", "float", 1e-4, 3e-3, log=True, doc="Adam learning rate"),),
    "target_period": (
        ParamSpec(
            "agent.target_period", "int", 50, 2000, log=True, doc="gradient updates between target-network copies"
        ),
    ),
    "bandwidth_scale": (
        ParamSpec(
            "sampler.bandwidth", "float", 0.1, 10.0, log=True, doc="DPP Gaussian kernel bandwidth in feature units"
        ),
    ),
    "eps_schedule": (
        ParamSpec(
            "agent.eps_decay_steps", "int", 1000, 20000, log=True, doc="env steps over which epsilon decays linearly"
        ),
        ParamSpec("agent.eps_end", "float", 0.01, 0.2, doc="final exploration probability"),
    ),
}


@dataclass(frozen=True)
class Space:
    """An ordered set of searched parameters (order = the order trials suggest them)."""

    params: tuple[ParamSpec, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        """The searched dotted keys."""
        return tuple(p.key for p in self.params)

    def suggest(self, trial: optuna.Trial) -> dict[str, Scalar]:
        """One trial's overrides ``{dotted key: value}``."""
        return {p.key: p.suggest(trial) for p in self.params}

    def midpoint(self) -> dict[str, Scalar]:
        """Overrides with every parameter at the middle of its range."""
        return {p.key: p.midpoint() for p in self.params}

    def to_list(self) -> list[dict[str, Any]]:
        """JSON-able form (see ``ParamSpec.to_dict``)."""
        return [p.to_dict() for p in self.params]


def extra_names() -> list[str]:
    """Names accepted by ``--extra``."""
    return sorted(EXTRAS)


def parse_extras(text: str | Sequence[str] | None) -> list[str]:
    """``"lr,target_period"`` -> ``["lr", "target_period"]``; unknown names raise ``ValueError``.

    A dotted key of an extra (``agent.lr``) is accepted for its name.
    """
    if text is None:
        return []
    items = text.split(",") if isinstance(text, str) else list(text)
    by_key = {p.key: name for name, specs in EXTRAS.items() for p in specs}
    out: list[str] = []
    for raw in items:
        item = raw.strip()
        if not item:
            raise ValueError(f"--extra: empty name in {text!r} (valid: {', '.join(extra_names())})")
        name = by_key.get(item, item)
        if name not in EXTRAS:
            raise ValueError(f"--extra: unknown parameter {item!r} (valid: {', '.join(extra_names())})")
        if name not in out:
            out.append(name)
    return out


def _flatten(table: Mapping[str, Any], path: str, where: str) -> dict[str, dict[str, Any]]:
    """Nested TOML tables -> ``{dotted key: field table}``; a table holding any spec field is a leaf."""
    out: dict[str, dict[str, Any]] = {}
    for name, value in table.items():
        key = f"{path}.{name}" if path else name
        if not isinstance(value, dict):
            raise ValueError(f"{where}: {key} must be a table with low/high or choices, got {value!r}")
        if any(f in value for f in _FIELDS):
            unknown = [f for f in value if f not in _FIELDS]
            if unknown:
                raise ValueError(f"{where}: {key}: unknown field {unknown[0]!r} (valid: {', '.join(_FIELDS)})")
            out[key] = dict(value)
        elif not value:
            raise ValueError(f"{where}: {key}: empty table (give low/high, choices or enabled)")
        else:
            out.update(_flatten(value, key, where))
    return out


def read_space_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Parse a ``--space`` TOML file into ``{dotted key: fields}``; errors name the file (and line)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ValueError(f"--space {p}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"--space {p}: not a TOML file (not UTF-8 text: byte {exc.start} is 0x{exc.object[exc.start]:02x})"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--space {p}: invalid TOML: {exc}") from None
    if not data:
        raise ValueError(f"--space {p}: no parameters in the file")
    return _flatten(data, "", f"--space {p}")


def _kind_of(key_type: str, fields: Mapping[str, Any]) -> Kind:
    if "choices" in fields:
        return "categorical"
    if key_type in ("int", "float"):
        return key_type  # type: ignore[return-value]
    raise ValueError(f"search space: {key_type} key needs choices, not a numeric range")


def build_space(
    key_types: Mapping[str, str],
    extras: Iterable[str] = (),
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    where: str = "--space",
    unused: tuple[str, frozenset[str]] = ("", frozenset()),
) -> Space:
    """The default space, plus the named extras, with the ranges of ``overrides`` applied.

    ``key_types`` maps every valid configuration key to its type name (``"int"``,
    ``"float"``, ``"str"``, ``"bool"``...). ``unused`` is ``(who, keys)`` from the
    trainer's ``unused_keys``: default parameters among ``keys`` are left out (PER's alpha
    means nothing to the uniform sampler), and naming one as an extra or in the file is an
    error. Raises ``ValueError`` with one line on an unknown or unused key, an empty or
    inverted range, or a key the configuration does not have.
    """
    who, ignored = unused
    params: dict[str, ParamSpec] = {p.key: p for p in DEFAULT if p.key not in ignored}
    for name in parse_extras(list(extras)):
        for p in EXTRAS[name]:
            if p.key in ignored:
                raise ValueError(f"--extra {name}: {p.key}: {who} does not use it")
            params[p.key] = p
    named = bool(params) or any(f.get("enabled", True) is not False for f in (overrides or {}).values())
    if not named:
        skipped = ", ".join(p.key for p in DEFAULT)
        raise ValueError(
            f"search space: {who} uses none of the default parameters ({skipped}); name what to "
            f"search with --extra ({', '.join(extra_names())}) or --space FILE"
        )
    catalogue = {p.key: p for specs in (DEFAULT, *EXTRAS.values()) for p in specs}
    for key, fields in (overrides or {}).items():
        if key not in key_types:
            raise ValueError(
                f"{where}: unknown parameter {key!r} (not a configuration key; perdpp config --list shows them)"
            )
        if fields.get("enabled", True) is False:
            params.pop(key, None)
            continue
        if key in ignored:
            raise ValueError(f"{where}: {key}: {who} does not use it")
        if not isinstance(fields.get("enabled", True), bool):
            raise ValueError(f"{where}: {key}: enabled must be true or false")
        base = params.get(key) or catalogue.get(key)
        try:
            kind = _kind_of(key_types[key], fields) if base is None or "choices" in fields else base.kind
        except ValueError as exc:
            raise ValueError(f"{where}: {key}: {exc}".replace("search space: ", "")) from None
        if base is None or base.kind != kind:
            base = ParamSpec(key, kind, doc="from the space file")
        choices = fields.get("choices", base.choices)
        if not isinstance(choices, (list, tuple)):
            raise ValueError(f"{where}: {key}: choices must be a list")
        log = fields.get("log", base.log)
        if not isinstance(log, bool):
            raise ValueError(f"{where}: {key}: log must be true or false")
        params[key] = replace(
            base,
            low=fields.get("low", base.low),
            high=fields.get("high", base.high),
            log=log,
            step=fields.get("step", base.step),
            choices=tuple(choices),
        )
    for p in params.values():
        if p.key not in key_types:
            raise ValueError(f"search space: parameter {p.key!r} is not a configuration key of this trainer")
        p.check()
    if not params:
        raise ValueError(f"{where}: every parameter is disabled: nothing to search")
    return Space(tuple(params.values()))
