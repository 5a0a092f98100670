"""The page header: provenance (commits, results revisions, versions, machines), protocol, configuration."""

from __future__ import annotations

import datetime as _dt
import json
import shlex
from typing import Any

from perdpp.agents.config import KEYS
from perdpp.bench import revision
from perdpp.bench.leaderboard.format import seed_text
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.replay import is_gym


def section(page: Page, figs: FigureDir) -> list[str]:
    meta, runs = page.meta, page.all_runs
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    commits: dict[tuple[str, bool], int] = {}
    for r in runs:
        key = (r["git_commit"], bool(r["git_dirty"]))
        commits[key] = commits.get(key, 0) + 1
    commit_text = ", ".join(f"`{c[:10]}`{' (dirty)' if d else ''} ({n} runs)" for (c, d), n in commits.items())
    versions: dict[str, set[str]] = {}
    for r in runs:
        for k, v in r["packages"].items():
            versions.setdefault(k, set()).add(v)
    ver_text = ", ".join(f"{k} {'/'.join(sorted(v))}" for k, v in sorted(versions.items()))
    machines: dict[tuple[Any, Any, Any], int] = {}
    for m in (r["machine"] for r in runs):
        key = (m.get("cpu", "?"), m.get("cpus", "?"), m.get("system", "?"))
        machines[key] = machines.get(key, 0) + 1
    mach_text = "; ".join(
        f"{cpu}, {n} CPUs, {sysname}" + (f" ({count} runs)" if len(machines) > 1 else "")
        for (cpu, n, sysname), count in sorted(machines.items(), key=str)
    )
    seeds = sorted({int(r["seed"]) for r in runs})
    wall = sum(float(r["result"].get("wall_s") or 0.0) / max(1, len(str(r["group_seeds"]).split(","))) for r in runs)
    lines = [
        f"# Leaderboard: {page.name}",
        "",
        meta.get("description", "") or "",
        "",
        f"- **Generated:** {now} from `{page.source}` ({len(runs)} runs)",
        f"- **Commit:** {commit_text or 'none'}",
    ]
    lines += commit_mix_lines(runs, commits)
    lines += revision_lines(runs)
    lines += command_lines(page)
    lines += [
        f"- **Versions:** {ver_text}",
        f"- **Machine:** {mach_text}",
        f"- **Seeds:** {seed_text(seeds)} ({len(seeds)} per cell unless a table says otherwise)",
        f"- **Protocol:** {meta.get('protocol', '') or 'see the configuration below'}",
        f"- **Compute:** {wall / 60:.1f} min of lockstep-group wall time, summed over groups",
        f"- **Statistics:** IQM with 95% stratified-bootstrap percentile CIs over seeds ({page.reps} "
        f"replicates), as rliable; mean +- sample std beside it. {units_text(runs)}",
        "",
    ]
    lines += config_block(runs)
    if not runs:
        lines += ["No finished runs yet: `perdpp status` shows progress.", ""]
    return lines


def units_text(runs: list[dict[str, Any]]) -> str:
    """What the page's numbers are: success rates (mazes) in %, returns (Gymnasium tasks) as they are."""
    gym = sum(1 for r in runs if is_gym(r))
    if gym == 0:
        return "Success rates in %."
    if gym == len(runs):
        return "Scores are episode returns, each on its task's own scale."
    return "Success rates (mazes) in %; scores on Gymnasium tasks are episode returns, each on its task's own scale."


def bench_command(meta: dict[str, Any]) -> str:
    """The ``perdpp bench`` command line that runs (or resumes) this experiment's grid."""
    spec = json.loads(meta.get("spec_json") or "{}")
    name = str(meta.get("name") or spec.get("name") or "adhoc")
    source = str(meta.get("source") or spec.get("source") or "flags")
    if source == "preset" or source.startswith("preset "):
        return f"perdpp bench --preset {source.removeprefix('preset ').strip() or name}"
    if source != "flags":
        return f"perdpp bench --config {shlex.quote(source)}"
    parts = ["perdpp bench"]
    for flag, key in (("--runs", "runs"), ("--agents", "agents"), ("--samplers", "samplers"), ("--maps", "maps")):
        if spec.get(key):
            parts.append(f"{flag} {','.join(map(str, spec[key]))}")
    parts.append(f"--seeds {spec.get('seeds', '0')}")
    parts += [f"--set {shlex.quote(f'{k}={v}')}" for k, v in (spec.get("set") or {}).items()]
    if spec.get("group_size"):
        parts.append(f"--group-size {spec['group_size']}")
    page = spec.get("page") or {}
    if page.get("sections"):
        parts.append(f"--page-sections {','.join(page['sections'])}")
    for key in ("primary", "second"):
        if page.get(key):
            parts.append(f"--{key} {page[key]['x']},{page[key]['y']}")
    parts.append(f"--experiment {name}")
    return " ".join(parts)


def cell_command(run: dict[str, Any]) -> str | None:
    """A ``perdpp train`` command that reruns ``run``'s cell alone (lockstep makes that the same run).

    None when the run's agent is not one this code can build (a plugin that is not installed).
    """
    from perdpp.agents.config import build

    cfg = run["config"]
    agent = str(run.get("agent") or cfg.get("agent.name"))
    sampler = str(run.get("sampler") or cfg.get("sampler.name"))
    try:
        base = build(agent, sampler, {}).flat()
    except ValueError:
        return None
    sets = [
        f"--set {shlex.quote(f'{k}={_text(v)}')}"
        for k, v in sorted(cfg.items())
        if k not in ("agent.name", "sampler.name", "env.map") and k in base and base[k] != v
    ]
    where = run.get("map") or cfg.get("env.map")
    return " ".join(
        [f"perdpp train --agent {agent} --sampler {sampler} --map {where} --seeds {run['seed']}", *sets, "--json"]
    )


def _text(v: Any) -> str:
    """A config value as ``--set`` spells it."""
    if isinstance(v, (list, tuple)):
        return ",".join(map(str, v))
    return str(v).lower() if isinstance(v, bool) else str(v)


def command_lines(page: Page) -> list[str]:
    """How to remake the page, and how to rerun one of its cells."""
    lines = [
        f"- **Made by:** `{bench_command(page.meta)}`, then "
        f"`perdpp leaderboard --experiment {page.name} --out leaderboards/`"
    ]
    one = cell_command(page.all_runs[0]) if page.all_runs else None
    if one:
        if all(int(r["revision"]) >= revision.PORTABLE_FROM for r in page.all_runs):
            lines.append(f"- **One cell alone:** `{one}` (the same numbers on any x86-64 CPU)")
        else:
            lines.append(
                f"- **One cell alone:** `{one}` (runs of results revision below "
                f"{revision.PORTABLE_FROM}: the same numbers on the same CPU model only, and not on the "
                "current code, which gives the same numbers on every x86-64 CPU)"
            )
    return lines


def commit_mix_lines(runs: list[dict[str, Any]], commits: dict[tuple[str, bool], int]) -> list[str]:
    """What a page made of several commits means for its numbers.

    Committed code of one results revision gives the same results by the project's rule
    (:mod:`bench.revision`: a change that moves results bumps the revision), so such a mix
    is stated, not warned about; a dirty state or mixed revisions is a warning.
    """
    if len(commits) <= 1:
        return []
    revisions = {int(r["revision"]) for r in runs}
    if len(revisions) == 1 and not any(dirty for _, dirty in commits):
        (rev,) = revisions
        return [
            f"- **Commits:** {len(commits)} commits, all of results revision {rev}: by the project's rule "
            "(`bench/revision.py`) a change that moves results for an unchanged configuration bumps the "
            "revision, so these commits give the same results; `perdpp bench --fresh` reruns every cell "
            "on one commit."
        ]
    return [
        f"- **Warning:** these results mix {len(commits)} commits / dirty states; "
        "rerun with `perdpp bench --fresh` for a single-commit leaderboard."
    ]


def revision_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The results revision(s) of ``runs``, with a warning when they mix revisions or predate this code's."""
    counts: dict[int, int] = {}
    for r in runs:
        counts[int(r["revision"])] = counts.get(int(r["revision"]), 0) + 1
    current = revision.RESULTS_REVISION
    if not counts:
        return ["- **Results revision:** none"]
    if len(counts) == 1:
        (rev,) = counts
        text = f"- **Results revision:** {rev}"
        if rev < current:
            text += f" (this code is at revision {current}: `perdpp bench` runs these cells again)"
        return [text]
    listed = ", ".join(f"{rev} ({n} runs)" for rev, n in sorted(counts.items()))
    return [
        f"- **Results revision:** {listed}",
        f"- **Warning:** these results mix {len(counts)} results revisions (this code is at revision "
        f"{current}; `bench/revision.py` says what each changed); `perdpp bench` runs the older cells again.",
    ]


#: A configuration key's default, for runs stored before the key existed: a key at its default
#: is left out of the config hash, so such a run is the same cell as one that has the key at its default.
_DEFAULTS = {k.key: k.default for k in KEYS}


def config_value(run: dict[str, Any], key: str) -> Any:
    """``key``'s value in the run's configuration; its default when the run has no such key."""
    return run["config"][key] if key in run["config"] else _DEFAULTS.get(key)


def config_block(runs: list[dict[str, Any]]) -> list[str]:
    """Every configuration key: the ones all runs share with their value, the ones that vary by name."""
    if not runs:
        return []
    keys = sorted({k for r in runs for k in r["config"]})
    common, varying = {}, []
    for k in keys:
        vals = {repr(config_value(r, k)) for r in runs}
        if len(vals) == 1:
            common[k] = config_value(runs[0], k)
        else:
            varying.append(k)
    lines = ["<details><summary>Configuration (every key; perdpp config --list explains them)</summary>", ""]
    if varying:
        lines.append("Varies between rows: " + ", ".join(f"`{k}`" for k in varying))
        lines.append("")
    lines += [f"- `{k}` = `{v}`" for k, v in common.items()]
    lines += ["", "</details>", ""]
    return lines
