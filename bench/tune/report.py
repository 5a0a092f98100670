"""``tuning.md``: what a study found, written from its storage.

The page has a header (study, storage, date, commit, agent, maps, seeds, epochs,
trial counts), the best parameters with their objective and final convergence
success, the top trials, parameter importances (Optuna's fANOVA over complete
trials), and two PNG figures beside it (``bench.tune.figures``).
"""

from __future__ import annotations

import datetime as dt
import subprocess
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import optuna
from optuna.trial import TrialState

from perdpp.bench.tune import figures
from perdpp.bench.tune.space import ParamSpec
from perdpp.bench.tune.storage import DEFAULT_STORAGE
from perdpp.bench.tune.study import ATTR, RUN_ATTR, load_existing, scored

OBJECTIVE_DOC = (
    "mean over maps and seeds of the area under the per-epoch success-rate curve, normalised by "
    "the number of epochs (= the mean success rate over training, in [0, 1]; higher is better). "
    "Final convergence success (the paper's: mean success rate of the last epochs) is shown beside it."
)


def _commit() -> str:
    """``abc1234`` or ``abc1234 (dirty)``; ``unknown`` outside a git checkout."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{sha} (dirty)" if dirty else sha


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|")


def _seeds(seeds: Sequence[int]) -> str:
    """``0-4`` for a run of consecutive seeds, else a comma list."""
    s = list(seeds)
    if len(s) > 2 and s == list(range(s[0], s[0] + len(s))):
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s))


def importances(study: optuna.Study) -> tuple[dict[str, float], str | None]:
    """fANOVA importances of the searched keys, or ``({}, reason)`` when they cannot be computed."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(complete) < 2:
        return {}, f"needs at least 2 complete trials, the study has {len(complete)}"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            imp = optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.FanovaImportanceEvaluator(seed=0)
            )
    except (ValueError, RuntimeError) as exc:
        return {}, str(exc).splitlines()[0]
    return dict(imp), None


def _ranges(sig: Mapping[str, object]) -> dict[str, str]:
    return {d["key"]: ParamSpec.from_dict(d).describe() for d in sig.get("space", [])}  # type: ignore[union-attr]


def render(study: optuna.Study, storage: str, figs: Mapping[str, str], top: int = 10) -> str:
    """The markdown page; ``figs`` maps ``history``/``parallel`` to the PNGs' paths relative to the page."""
    trials = study.get_trials(deepcopy=False)
    sig: Mapping[str, object] = study.user_attrs.get(ATTR, {})
    run: Mapping[str, object] = study.user_attrs.get(RUN_ATTR, {})
    ranges = _ranges(sig)
    keys = list(ranges) or sorted({k for t in trials for k in t.params})
    by_state = {s: sum(t.state == s for t in trials) for s in TrialState}
    finite, unscored = scored(trials)
    complete = sorted(finite, key=lambda t: -float(t.value))
    retried = sum("retry_of" in t.user_attrs or bool(t.system_attrs.get("retry_history")) for t in trials)
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    fixed = sig.get("fixed") or {}
    lines = [
        f"# Tuning: study `{study.study_name}`",
        "",
        f"Generated {now} from `{storage}`, commit {_commit()}, optuna {optuna.__version__}.",
        "",
        f"- Agent `{sig.get('agent', '?')}` on {', '.join(map(str, sig.get('maps', [])))}; "  # type: ignore[arg-type]
        f"tuning seeds {_seeds(sig.get('seeds', []))}; {sig.get('epochs', '?')} epochs per map per trial"  # type: ignore[arg-type]
        + (f"; fixed: {', '.join(f'`{k}={v}`' for k, v in fixed.items())}" if fixed else "")
        + ".",  # type: ignore[union-attr]
        f"- Objective (maximised): {OBJECTIVE_DOC}",
        f"- Trials: {by_state[TrialState.COMPLETE] + by_state[TrialState.PRUNED]} finished "
        f"({by_state[TrialState.COMPLETE]} complete, {by_state[TrialState.PRUNED]} pruned), "
        f"{by_state[TrialState.FAIL]} failed, {by_state[TrialState.RUNNING]} running, "
        f"{by_state[TrialState.WAITING]} waiting; {retried} were retries of failed trials."
        + (
            f" {len(unscored)} complete trial(s) without a finite objective (trial "
            f"{', '.join(str(t.number) for t in unscored)}) are left out of every ranking."
            if unscored
            else ""
        ),
        f"- Sampler: TPE, seed {run.get('sampler_seed', '?')}; pruner: {_pruner_text(run)}; "
        f"latest run: {run.get('workers', '?')} worker(s), target {run.get('trials', '?')} trials.",
        "",
        "## Best parameters",
        "",
    ]
    if complete:
        best = complete[0]
        lines += [
            f"Trial {best.number}: objective **{best.value:.4f}**, final convergence success "
            f"{_fmt(best.user_attrs.get('final_success', float('nan')))}.",
            "",
            "| key | value | searched range |",
            "|---|---|---|",
        ]
        lines += [f"| `{k}` | {_fmt(best.params.get(k, '-'))} | {ranges.get(k, '-')} |" for k in keys]
        lines += [
            "",
            f"Use them with `perdpp bench ... --params best:{study.study_name}` "
            f"(or `bench.tune.best_params({study.study_name!r}, {storage!r})`).",
        ]
    else:
        lines.append("No complete trial yet.")
    lines += ["", f"## Top {min(top, len(complete))} trials", ""]
    if complete:
        maps = list(sig.get("maps", []))  # type: ignore[arg-type]
        head = [
            "trial",
            "objective",
            "final success",
            *[f"AUC {m}" for m in maps],
            *[f"`{k}`" for k in keys],
            "seconds",
        ]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for t in complete[:top]:
            auc_map: Mapping[str, float] = t.user_attrs.get("auc_by_map", {})
            secs = t.duration.total_seconds() if t.duration is not None else float("nan")
            row = [
                str(t.number),
                f"{t.value:.4f}",
                _fmt(t.user_attrs.get("final_success", float("nan"))),
                *[_fmt(auc_map.get(m, float("nan"))) for m in maps],
                *[_fmt(t.params.get(k, "-")) for k in keys],
                f"{secs:.1f}",
            ]
            lines.append("| " + " | ".join(row) + " |")
    lines += ["", "## Parameter importances", ""]
    imp, why = importances(study)
    if imp:
        lines += [
            "fANOVA (Optuna's default evaluator, seed 0) over the complete trials: the share of the "
            "objective's variance each key explains.",
            "",
            "| key | importance |",
            "|---|---|",
        ]
        lines += [f"| `{k}` | {v:.3f} |" for k, v in imp.items()]
    else:
        lines.append(f"Not available: {why}.")
    lines += [
        "",
        "## Figures",
        "",
        f"![optimisation history]({figs['history']})",
        "",
        f"![parallel coordinates]({figs['parallel']})",
        "",
    ]
    return "\n".join(lines)


def write_report(
    study_name: str, storage: str | None = None, out: str | Path = "results/leaderboards", top: int = 10
) -> Path:
    """Write ``OUT/tuning.md`` and its figures ``OUT/tuning_history.png``, ``OUT/tuning_parallel.png``.

    ``ValueError`` (one line) when the storage or the study does not exist.
    """
    target = storage or DEFAULT_STORAGE
    study = load_existing(study_name, target)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    trials = study.get_trials(deepcopy=False)
    keys = [d["key"] for d in study.user_attrs.get(ATTR, {}).get("space", [])] or sorted(
        {k for t in trials for k in t.params}
    )
    title = f"study {study_name}"
    hist = figures.history(trials, out_dir / "tuning_history.png", title)
    par = figures.parallel(trials, keys, out_dir / "tuning_parallel.png", title)
    page = render(study, target, {"history": hist.name, "parallel": par.name}, top=top)
    path = out_dir / "tuning.md"
    path.write_text(page, encoding="utf-8")
    return path


def _pruner_text(run: Mapping[str, object]) -> str:
    """The pruner and, when they were given, its warm-up and startup settings."""
    text = str(run.get("pruner", "?"))
    extra = [
        f"{label} {run[key]}"
        for key, label in (("pruner_warmup", "warm-up"), ("pruner_startup", "startup"))
        if run.get(key) is not None and not (key == "pruner_startup" and run[key] == 5)
    ]
    return f"{text} ({', '.join(extra)})" if extra else text
