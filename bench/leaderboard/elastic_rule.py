"""The elastic study's pre-registered step-length test and the rule that chooses Elastic DQN's defaults.

Both are fixed before the runs and printed on the ``elastic`` page above any
result (:data:`STEP_TEST`, :data:`DEFAULT_RULE`); the functions here are the
only place either is applied, so the text and the verdict cannot drift apart.

- :func:`step_test`: per seed, the mean stored length d+1 (curve key
  ``mean_steps``) over the first and over the last tenth of the epochs; the
  test passes when the 95% bootstrap CI of P(early > late) lies above 0.5.
- :func:`choose_default`: the uniform-replay configuration that passes on every
  map, ties broken by the text (rule, then cap, then noise); the Table 3.1
  reading (:data:`TABLE_3_1`) when none passes. Success rates never enter.
- :func:`default_from_store`: the outcome for a results store, as the page
  prints it (for recording the defaults in ``agents/config.py``).

The page is made from the ``elastic`` experiment plus its per_dpp follow-ups
(:data:`FOLLOW_UPS`, the ``elastic-pded`` preset), whose rows sit beside the
uniform ones; :func:`collect` builds it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard.model import Page, build_page
from perdpp.bench.leaderboard.sections.header import config_value
from perdpp.bench.store import Store

#: The experiment whose page this is (the ``elastic`` preset).
EXPERIMENT = "elastic"
#: The per_dpp follow-ups: the ``elastic-pded`` preset at the Table 3.1 reading, and the same preset
#: given the chosen configuration with ``--set`` under the second name.
FOLLOW_UPS = ("elastic-pded", "elastic-pded-chosen")
#: The page's sections in order: the rules come before any result.
PAGE_SECTIONS = (
    "header",
    "elastic_rules",
    "elastic_default",
    "elastic_cause",
    "elastic_configs",
    "elastic_curves",
    "sweep",
    "elastic",
)
#: The experiment that compares Elastic DQN with fixed n-step returns and other rewards
#: (the ``elastic-cause`` preset): its rows appear on the elastic page as the cause section.
CAUSE = "elastic-cause"
#: The configuration keys the study crosses.
KEYS = ("elastic.rule", "elastic.noise", "elastic.max_d")
#: The tie-break orders the text gives: the Table 3.1 reading first, then noise never matching.
RULE_ORDER = ("table", "section")
NOISE_ORDER = ("different", "same", "own-cluster")
#: The share of the epochs each window of the step-length test covers.
WINDOW = 0.1
#: Seeds that must count for the test to have an interval at all.
MIN_SEEDS = 2
#: The sampler whose runs choose the default.
CHOOSING_SAMPLER = "uniform"


@dataclass(frozen=True)
class Setting:
    """One elastic configuration of the study: segment rule, noise rule, cap."""

    rule: str
    noise: str
    max_d: int

    def order(self) -> tuple[int, int, int]:
        """The text's tie-break order: rule (table first), then the cap (smallest first), then noise."""

        def rank(seq: tuple[str, ...], v: str) -> int:
            return seq.index(v) if v in seq else len(seq)

        return (rank(RULE_ORDER, self.rule), int(self.max_d), rank(NOISE_ORDER, self.noise))

    def text(self) -> str:
        return f"rule={self.rule}, noise={self.noise}, max_d={self.max_d}"

    def variant(self) -> str:
        """As the grid names a sweep variant of these keys."""
        return ",".join(f"{k}={v}" for k, v in zip(KEYS, (self.rule, self.noise, self.max_d)))

    def sets(self) -> str:
        """The ``--set`` flags that give this configuration."""
        return " ".join(f"--set {k}={v}" for k, v in zip(KEYS, (self.rule, self.noise, self.max_d)))


#: The Table 3.1 reading as the seed writes it: the default kept when no configuration passes.
TABLE_3_1 = Setting("table", "different", 4)


def setting_of(run: Mapping[str, Any]) -> Setting:
    """A run's elastic configuration (a key the run's config lacks reads as its default)."""
    rule, noise, cap = (config_value(dict(run), k) for k in KEYS)
    return Setting(str(rule), str(noise), int(cap))


def sampler_of(run: Mapping[str, Any]) -> str:
    return str(run.get("sampler") or run["config"].get("sampler.name"))


# -- the step-length test ------------------------------------------------------------------------

STEP_TEST = [
    "For each configuration (rule, noise, cap, sampler) and map, per seed: *m_early* is the mean of the "
    "epoch curve `mean_steps` (the mean stored length d+1 of the epoch's transitions) over the first tenth "
    "of the epochs (epochs 1-10 of 100) and *m_late* the same over the last tenth (epochs 91-100). An epoch "
    "that stored no transition (`stored` = 0) is skipped; a seed with no epoch left in either window is "
    "left out.",
    "*P(early > late)* is the share of seeds with m_early > m_late, a tie counting 1/2. Its 95% CI is the "
    "percentile interval of the share over bootstrap resamples of the seeds (drawn with replacement, "
    "`perdpp.bench.stats.mean_ci`, generator seed 0; the page header gives the number of replicates).",
    "The test **passes** on a map when the whole interval lies above 0.5 (fewer than two seeds that count "
    "give no interval: the test fails).",
]

DEFAULT_RULE = [
    "The default is the configuration that, with uniform replay, passes the step-length test on all three maps.",
    "When several pass, the text alone breaks the tie: the Table 3.1 reading (`rule=table`) before the "
    "section 2.4 reading (`rule=section`); then the smallest cap (`elastic.max_d`); then noise `different` "
    "before `same` before `own-cluster`.",
    "Success rates never choose the default: choosing by them would tune the default to these results.",
    f"When none passes, the Table 3.1 reading stays ({TABLE_3_1.text()}) and the page says so.",
]


def _num(v: Any) -> float:
    """A curve value as a float: bools count 0/1, a missing or non-numeric value is NaN."""
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v)
    return float("nan")


def stored_something(epoch: Mapping[str, Any]) -> bool:
    """Whether the epoch stored a transition (an older curve without ``stored``: a non-zero ``mean_steps``)."""
    if epoch.get("stored") is not None:
        return _num(epoch["stored"]) > 0
    m = _num(epoch.get("mean_steps"))
    return m == m and m > 0


def windows(epochs: int) -> tuple[range, range]:
    """The epoch numbers (1-based) of the first and the last tenth of ``epochs`` (at least one each)."""
    k = max(1, int(epochs * WINDOW))
    return range(1, k + 1), range(epochs - k + 1, epochs + 1)


#: Curve keys that describe the epoch's stored transitions: an epoch that stored none has no value.
STORED_KEYS = frozenset({"mean_steps", "cap_share"})


def curve_mean(curve: Sequence[Mapping[str, Any]], key: str, span: range | None = None) -> float:
    """One seed's mean of curve ``key`` over the epochs in ``span`` (default: all).

    Epochs without the key (an older run) are left out, and for :data:`STORED_KEYS` so are
    epochs that stored no transition; NaN when no epoch is left.
    """
    vals = []
    for i, e in enumerate(curve):
        if span is not None and int(e.get("epoch", i + 1)) not in span:
            continue
        if key in STORED_KEYS and not stored_something(e):
            continue
        v = _num(e.get(key))
        if v == v:
            vals.append(v)
    return float(np.mean(vals)) if vals else float("nan")


def epoch_count(curve: Sequence[Mapping[str, Any]], epochs: int | None = None) -> int:
    """The run's epoch count: ``epochs`` when given, else the highest epoch number in the curve."""
    return epochs or max((int(e.get("epoch", i + 1)) for i, e in enumerate(curve)), default=0)


def early_late(curve: Sequence[Mapping[str, Any]], epochs: int | None = None) -> tuple[float, float]:
    """A seed's m_early and m_late (NaN where its window has no epoch that stored a transition).

    ``epochs``: the run's epoch count (default: the highest epoch number in the curve).
    """
    total = epoch_count(curve, epochs)
    if total <= 0:
        return float("nan"), float("nan")
    first, last = windows(total)
    return curve_mean(curve, "mean_steps", first), curve_mean(curve, "mean_steps", last)


@dataclass(frozen=True)
class StepTest:
    """The step-length test of one configuration on one map."""

    early: np.ndarray  # m_early per seed (NaN: left out)
    late: np.ndarray
    prob: stats.Interval | None  # P(early > late) with its CI; None when no seed counts

    @property
    def seeds(self) -> int:
        """Seeds that count (both windows present)."""
        return int(np.sum(~np.isnan(self.early) & ~np.isnan(self.late)))

    @property
    def passed(self) -> bool:
        return self.prob is not None and self.seeds >= MIN_SEEDS and self.prob.low > 0.5


def step_test(early: Sequence[float], late: Sequence[float], *, reps: int = stats.DEFAULT_REPS) -> StepTest:
    """The test on per-seed window means: P(early > late) per seed (tie 1/2), bootstrapped over seeds."""
    e, lt = np.asarray(early, dtype=float), np.asarray(late, dtype=float)
    ok = ~np.isnan(e) & ~np.isnan(lt)
    if not ok.any():
        return StepTest(e, lt, None)
    wins = np.where(e[ok] > lt[ok], 1.0, np.where(e[ok] == lt[ok], 0.5, 0.0))
    return StepTest(e, lt, stats.mean_ci(wins, reps=reps, seed=0))


def run_test(runs: Iterable[Mapping[str, Any]], *, reps: int = stats.DEFAULT_REPS) -> StepTest:
    """The test over runs (one per seed) of one configuration on one map."""
    pairs = [early_late(r["result"].get("curve") or [], run_epochs(r)) for r in runs]
    return step_test([p[0] for p in pairs], [p[1] for p in pairs], reps=reps)


def run_epochs(run: Mapping[str, Any]) -> int | None:
    """The run's configured epoch count (None when its config does not say)."""
    n = run["config"].get("train.epochs")
    return int(n) if isinstance(n, (int, float)) and n > 0 else None


# -- the default-choosing rule -------------------------------------------------------------------


@dataclass(frozen=True)
class Choice:
    """The outcome of the default-choosing rule."""

    setting: Setting
    by_rule: bool  # True: the rule chose it; False: none passed and the Table 3.1 reading stays
    candidates: tuple[Setting, ...]  # every configuration passing on all maps, in tie-break order
    maps: tuple[str, ...]

    def reason(self) -> str:
        """One sentence: which configuration and why."""
        where = ", ".join(self.maps)
        if not self.by_rule:
            return (
                f"No configuration passes the step-length test on all of {where}: the Table 3.1 reading "
                f"stays the default ({self.setting.text()})."
            )
        if len(self.candidates) == 1:
            return f"{self.setting.text()} is the only configuration that passes the step-length test on {where}."
        return (
            f"{len(self.candidates)} configurations pass the step-length test on all of {where}; the text's "
            f"tie-break (rule table first, then the smallest cap, then noise different, same, own-cluster) "
            f"picks {self.setting.text()}."
        )


def choose_default(passes: Mapping[Setting, Mapping[str, bool]], maps: Sequence[str]) -> Choice:
    """The default from each configuration's per-map verdicts (a map a configuration lacks fails it)."""
    ok = sorted((s for s, by_map in passes.items() if all(by_map.get(m, False) for m in maps)), key=Setting.order)
    if not ok:
        return Choice(TABLE_3_1, False, (), tuple(maps))
    return Choice(ok[0], True, tuple(ok), tuple(maps))


def groups(runs: Iterable[Mapping[str, Any]]) -> dict[tuple[Setting, str], dict[str, list[Mapping[str, Any]]]]:
    """Elastic runs (others left out) by (configuration, sampler) and map.

    Keys come in the text's tie-break order, the choosing sampler first within a configuration.
    """
    out: dict[tuple[Setting, str], dict[str, list[Mapping[str, Any]]]] = {}
    for r in runs:
        if r["config"].get("agent.name") == "elastic":
            out.setdefault((setting_of(r), sampler_of(r)), {}).setdefault(str(r["map"]), []).append(r)
    keys = sorted(out, key=lambda k: (k[0].order(), k[1] != CHOOSING_SAMPLER, k[1]))
    return {k: out[k] for k in keys}


def tests(
    runs: Iterable[Mapping[str, Any]], *, reps: int = stats.DEFAULT_REPS
) -> dict[tuple[Setting, str], dict[str, StepTest]]:
    """The test per (configuration, sampler) and map, in :func:`groups` order."""
    return {k: {m: run_test(rs, reps=reps) for m, rs in by_map.items()} for k, by_map in groups(runs).items()}


def study_maps(page: Page) -> list[str]:
    """The maps the rule requires: the experiment's own (its spec), else every map on the page."""
    import json

    try:
        maps = json.loads(page.meta.get("spec_json") or "{}").get("maps") or []
    except json.JSONDecodeError:
        maps = []
    from perdpp.bench.grid import expand_maps

    return expand_maps([str(m) for m in maps]) if maps else list(page.maps)


def map_order(page: Page) -> Callable[[str], tuple[int, str]]:
    """A sort key for maps: the study's maps in their order, then any other by name."""
    maps = study_maps(page)
    return lambda m: (maps.index(m) if m in maps else len(maps), m)


def page_choice(page: Page, results: Mapping[tuple[Setting, str], Mapping[str, StepTest]] | None = None) -> Choice:
    """The rule's outcome on a page (``results``: :func:`tests` of its runs, computed when not given)."""
    results = tests(page.runs, reps=page.reps) if results is None else results
    passes = {
        s: {m: t.passed for m, t in by_map.items()}
        for (s, sampler), by_map in results.items()
        if sampler == CHOOSING_SAMPLER
    }
    return choose_default(passes, study_maps(page))


def collect(store: Store, experiment: Mapping[str, Any], reps: int, source: str = "") -> Page:
    """The elastic page: the experiment's runs plus those of the follow-ups the store holds.

    Every run is tagged with its ``experiment``; a follow-up run's variant names its elastic
    configuration as the grid names a sweep variant, so its rows stay apart and line up with the sweep.
    """
    name = str(experiment["name"])
    runs = [{**r, "experiment": name} for r in store.runs(name)]
    held = {e["name"] for e in store.experiments()}
    for follow in FOLLOW_UPS:
        if follow in held and follow != name:
            runs += [{**r, "experiment": follow, "variant": setting_of(r).variant()} for r in store.runs(follow)]
    meta = dict(experiment)
    if CAUSE in held and CAUSE != name:
        cause = next(e for e in store.experiments() if e["name"] == CAUSE)
        meta["cause_page"] = build_page(CAUSE, dict(cause), store.runs(CAUSE), reps, source or str(store.path))
    return build_page(name, meta, runs, reps, source or str(store.path))


def default_from_store(store: Store, experiment: str = EXPERIMENT, *, reps: int = stats.DEFAULT_REPS) -> Choice:
    """The rule's outcome for ``experiment`` of ``store``, as its page prints it.

    Raises ``ValueError`` naming the experiments there are when ``experiment`` is not one.
    """
    known = {e["name"]: e for e in store.experiments()}
    if experiment not in known:
        raise ValueError(f"unknown experiment {experiment!r} in the store (valid: {', '.join(known) or 'none'})")
    return page_choice(collect(store, known[experiment], reps))
