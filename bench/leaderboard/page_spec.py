"""What an experiment's page shows, declared by the experiment: its ``[page]`` table.

A preset or TOML experiment file (or ``perdpp bench``'s ``--page-sections``,
``--primary`` and ``--second``) names the page's extra sections and the comparisons it
fixes before the run; the leaderboard code reads them here and holds no experiment
names::

    [page]
    sections = ["crossing", "profiles", "sampler_diag"]  # after the header, before the task kind's
    replace = { vs_paper = "claims" }                      # a task-kind section shown as another
    layout = "default"                                     # or "elastic-rule": the elastic study's page
    primary = { x = "per_dpp", y = "per", question = "does the DPP stage add anything?" }
    second = { x = "elastic:per_dpp", y = "elastic:uniform", what = "the paper's comparison",
               x_label = "PDED", y_label = "Elastic DQN" }
    [page.reference]                                       # published values the page checks us against
    source = "CleanRL dqn.py, docs/rl-algorithms/dqn.md"   # where they come from
    score = "last100_return"                               # our result field scored as the source scores
    spread = "std over 3 seeds"                            # what the published +- is
    values = { "CartPole-v1" = [488.69, 16.11] }           # task -> [published mean, its +-]
    run = "dqn+uniform"                                    # the row compared (default dqn+uniform)

``reference`` (with the ``reference`` section) names published values and how they were
scored; the section judges each task by the rule it states (``sections.reference``).
``primary`` compares two samplers, pooled over the step mechanisms both ran with and over
the maps; ``second`` compares two combinations ``step:sampler``, or two samplers pooled as
the primary is; everything else on the page is exploratory. A sampler is named as the
page shows it: ``sampler.name``, and ``per_dpp[paper]`` for per_dpp with its paper
weights. A page's spec is the one its experiment was registered with; an experiment
recorded without one (a store made before pages were declared) takes the ``[page]`` of
the preset its source names, and otherwise shows the task kind's sections.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

#: Sections a page can add after its header (the rest come from its task kinds).
EXTRA_SECTIONS = ("crossing", "levelling", "transfer", "profiles", "sampler_diag", "reference")
#: The page layouts: the ordinary one, and the elastic study's (its rules first, its follow-ups joined).
LAYOUTS = ("default", "elastic-rule")
_FIELDS = ("sections", "replace", "layout", "primary", "second", "reference")
_PRIMARY = ("x", "y", "question")
_SECOND = ("x", "y", "what", "x_label", "y_label")
_REFERENCE = ("source", "score", "spread", "values", "run")
#: The result fields a reference may score by (``agents.gym_result.GymRunResult``).
REFERENCE_SCORES = ("last100_return", "eval_return", "final_return")


class PageSpecError(ValueError):
    """A ``[page]`` table that does not declare a page: one line naming the field and what is valid."""


@dataclass(frozen=True)
class Comparison:
    """X against Y, named before the run; the strings say how the page words it."""

    x: str
    y: str
    question: str = ""
    what: str = ""
    x_label: str = ""
    y_label: str = ""


@dataclass(frozen=True)
class Reference:
    """Published values a page checks its runs against: per task, the published mean and its +-."""

    source: str
    score: str
    spread: str
    values: Mapping[str, tuple[float, float]]
    run: str = "dqn+uniform"

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "score": self.score,
            "spread": self.spread,
            "values": {k: list(v) for k, v in self.values.items()},
            "run": self.run,
        }


@dataclass(frozen=True)
class PageSpec:
    """The declared page of one experiment (see the module docstring)."""

    sections: tuple[str, ...] = ()
    replace: Mapping[str, str] = field(default_factory=dict)
    layout: str = "default"
    primary: Comparison | None = None
    second: Comparison | None = None
    reference: Reference | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ``[page]`` table of this spec (empty fields left out)."""
        out: dict[str, Any] = {}
        if self.sections:
            out["sections"] = list(self.sections)
        if self.replace:
            out["replace"] = dict(self.replace)
        if self.layout != "default":
            out["layout"] = self.layout
        for name in ("primary", "second"):
            c = getattr(self, name)
            if c is not None:
                keys = _PRIMARY if name == "primary" else _SECOND
                out[name] = {k: getattr(c, k) for k in keys if getattr(c, k)}
        if self.reference is not None:
            out["reference"] = self.reference.to_dict()
        return out


def _strings(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise PageSpecError(f"{where} must be a list of names, got {json.dumps(value)[:60]}")
    return value


def _comparison(value: Any, where: str, keys: tuple[str, ...], combos: bool) -> Comparison:
    if not isinstance(value, Mapping):
        raise PageSpecError(f"{where} must be a table with {' and '.join(keys[:2])}, got {json.dumps(value)[:60]}")
    unknown = sorted(set(value) - set(keys))
    if unknown:
        raise PageSpecError(f"{where}: unknown field {unknown[0]!r} (valid: {', '.join(keys)})")
    # combos: x and y are both combinations step:sampler or both sampler names; else sampler names.
    as_combo = combos and isinstance(value.get("x"), str) and ":" in value["x"]
    for k in ("x", "y"):
        v = value.get(k)
        if not isinstance(v, str) or not v or v.count(":") != (1 if as_combo else 0):
            if as_combo:
                want = "a combination step:sampler like x (e.g. elastic:per_dpp)"
            else:
                want = "a sampler name like x (e.g. per)" if combos else "a sampler name (e.g. per)"
            raise PageSpecError(f"{where}.{k} must be {want}, got {json.dumps(v)}")
    for k in keys[2:]:
        if k in value and not isinstance(value[k], str):
            raise PageSpecError(f"{where}.{k} must be a string, got {json.dumps(value[k])[:60]}")
    return Comparison(**{k: value[k] for k in keys if k in value})


def _reference(value: Any, where: str) -> Reference:
    if not isinstance(value, Mapping):
        raise PageSpecError(f"{where} must be a table with {', '.join(_REFERENCE[:4])}")
    unknown = sorted(set(value) - set(_REFERENCE))
    if unknown:
        raise PageSpecError(f"{where}: unknown field {unknown[0]!r} (valid: {', '.join(_REFERENCE)})")
    for k in ("source", "score", "spread", "run"):
        if k in value and (not isinstance(value[k], str) or not value[k]):
            raise PageSpecError(f"{where}.{k} must be a non-empty string, got {json.dumps(value[k])[:60]}")
        if k != "run" and k not in value:
            raise PageSpecError(f"{where}.{k} is missing")
    if value["score"] not in REFERENCE_SCORES:
        raise PageSpecError(f"{where}.score: unknown score {value['score']!r} (valid: {', '.join(REFERENCE_SCORES)})")
    values = value.get("values")
    if not isinstance(values, Mapping) or not values:
        raise PageSpecError(f"{where}.values must be a table of task = [published mean, its +-]")
    out: dict[str, tuple[float, float]] = {}
    for task, pair in values.items():
        ok = isinstance(pair, list) and len(pair) == 2
        ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in pair)
        if not ok or pair[1] < 0:
            raise PageSpecError(
                f"{where}.values.{task} must be [published mean, its +- (>= 0)], got {json.dumps(pair)[:60]}"
            )
        out[str(task)] = (float(pair[0]), float(pair[1]))
    return Reference(value["source"], value["score"], value["spread"], out, value.get("run", "dqn+uniform"))


def from_mapping(data: Any, origin: str) -> PageSpec:
    """A spec from a decoded ``[page]`` table; ``origin`` names its file in errors."""
    where = f"{origin}: page"
    if not isinstance(data, Mapping):
        raise PageSpecError(f"{where} must be a table (valid fields: {', '.join(_FIELDS)})")
    unknown = sorted(set(data) - set(_FIELDS))
    if unknown:
        raise PageSpecError(f"{where}: unknown field {unknown[0]!r} (valid: {', '.join(_FIELDS)})")
    sections = tuple(_strings(data.get("sections", []), f"{where}.sections"))
    bad = [s for s in sections if s not in EXTRA_SECTIONS]
    if bad:
        raise PageSpecError(f"{where}.sections: unknown section {bad[0]!r} (valid: {', '.join(EXTRA_SECTIONS)})")
    replace = data.get("replace", {})
    if not isinstance(replace, Mapping) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in replace.items()
    ):
        raise PageSpecError(f"{where}.replace must be a table of section = section")
    layout = data.get("layout", "default")
    if layout not in LAYOUTS:
        raise PageSpecError(f"{where}.layout: unknown layout {layout!r} (valid: {', '.join(LAYOUTS)})")
    primary = _comparison(data["primary"], f"{where}.primary", _PRIMARY, False) if "primary" in data else None
    second = _comparison(data["second"], f"{where}.second", _SECOND, True) if "second" in data else None
    reference = _reference(data["reference"], f"{where}.reference") if "reference" in data else None
    if (reference is None) != ("reference" not in sections):
        raise PageSpecError(f"{where}: the reference section and a reference table go together (give both or neither)")
    return PageSpec(sections, dict(replace), layout, primary, second, reference)


def of_experiment(meta: Mapping[str, Any], preset_page: Callable[[str], Mapping[str, Any] | None]) -> PageSpec:
    """The page an experiment row of the store declares (see the module docstring).

    ``preset_page(name)``: the ``[page]`` table of the shipped preset ``name`` (None if there is none).
    """
    spec = json.loads(meta.get("spec_json") or "{}")
    page = spec.get("page") if isinstance(spec, dict) else None
    if page:
        return from_mapping(page, f"experiment {meta.get('name')}")
    source = str(meta.get("source") or "")
    if source.startswith("preset "):
        table = preset_page(source.removeprefix("preset "))
        if table:
            return from_mapping(table, source)
    return PageSpec()
