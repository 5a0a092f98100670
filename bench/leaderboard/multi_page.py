"""The stand-alone multi-agent page: ``multi.md`` from the JSON lines of ``perdpp train --env multi --json``.

For multi-agent runs outside a store: one JSON object per seed
(:class:`agents.multi.result.MultiRunResult`), the same tables as the store
page's multi-agent sections (:mod:`.multi_tables`), and the ``perdpp train``
command that reproduces each row.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from perdpp.bench import revision, stats
from perdpp.bench.executors.provenance import git_info, package_versions
from perdpp.bench.leaderboard.multi_tables import ABOUT, Groups, group_rows, map_tables, seed_table


def read_results(files: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Every JSON object of the given JSON-lines files; ``ValueError`` naming a bad file and line."""
    rows: list[dict[str, Any]] = []
    for f in files:
        path = Path(f)
        try:
            lines = path.read_text().splitlines()
        except OSError as exc:
            raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n}: not a JSON object ({exc.msg})") from None
            if not isinstance(row, dict) or "final_joint_success" not in row:
                raise ValueError(f"{path}:{n}: not a multi-agent result (perdpp train --env multi --json)")
            rows.append(row)
    if not rows:
        raise ValueError("no multi-agent results in the given files")
    return rows


def train_commands(groups: Groups) -> list[str]:
    """The ``perdpp train --env multi`` command that reproduces each group (keys that differ from defaults as --set)."""
    from perdpp.agents import config as agent_config

    out = []
    for (mp, _), g in groups.items():
        r = g[0]
        agent = str(r["agent"])
        flat = r.get("config", {})
        defaults = agent_config.build(agent, str(r["sampler"])).flat()
        own = ("env.map", "env.kind", "env.agents", "env.placement_seed")  # spelled as flags below
        sets = [
            f"--set {k}={_cli_value(v)}"
            for k, v in sorted(flat.items())
            if k in defaults and defaults[k] != v and k not in own
        ]
        sampler = (
            "" if agent_config.build(agent).flat()["sampler.name"] == r["sampler"] else f" --sampler {r['sampler']}"
        )
        seeds = ",".join(str(x["seed"]) for x in g)
        task = f" --map {flat.get('env.map', mp)}"
        if flat.get("env.agents"):
            task += f" --num-agents {flat['env.agents']}"
        if flat.get("env.placement_seed"):
            task += f" --placement-seed {flat['env.placement_seed']}"
        out.append(
            " ".join(
                filter(
                    None, [f"perdpp train --env multi --agent {agent}{sampler}{task} --seeds {seeds}", *sets, "--json"]
                )
            )
        )
    return out


def _cli_value(v: object) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, list | tuple):
        return ",".join(str(x) for x in v)
    return str(v)


def render(rows: list[dict[str, Any]], *, command: str = "", reps: int = stats.DEFAULT_REPS) -> str:
    """The page for ``rows``. Its provenance (commit, results revision, versions) is this code's:
    the JSON lines are taken to come from the checkout that writes the page."""
    groups = group_rows(rows)
    commit, dirty = git_info()
    versions = package_versions()
    cfg = rows[0].get("config", {})
    lines = [
        "# Leaderboard: multi-agent maze",
        "",
        ABOUT,
        "",
        f"- **Generated:** {datetime.now(UTC):%Y-%m-%d %H:%M} UTC by `perdpp leaderboard --multi`",
        f"- **Commit:** `{commit[:10]}`{' (dirty)' if dirty else ''}",
        f"- **Results revision:** {revision.RESULTS_REVISION}",
        "- **Versions:** " + ", ".join(f"{k} {v}" for k, v in sorted(versions.items())),
        f"- **Machine:** {platform.machine()}, {platform.system()} {platform.release()}",
        f"- **Protocol:** {cfg.get('train.epochs')} epochs of {cfg.get('train.epoch_steps')} joint env steps per "
        f"seed, episodes truncated at {cfg.get('env.max_episode_steps')} steps; final joint success = mean joint "
        f"success rate of the last {cfg.get('train.final_window')} epochs (exploration included)",
        "- **Statistics:** IQM with 95% stratified-bootstrap CIs over seeds, as rliable; mean +- std beside it. "
        "Rates in %.",
    ]
    lines.append("- **Runs:** " + "; ".join(f"`{c}`" for c in train_commands(groups)))
    if command:
        lines.append(f"- **Page:** `{command}`")
    lines.append("")
    lines += map_tables(groups, reps)
    lines += seed_table(groups)
    return "\n".join(lines)


def write(
    files: Sequence[str | Path], out_dir: str | Path, *, command: str = "", reps: int = stats.DEFAULT_REPS
) -> Path:
    """Read ``files`` and write ``<out_dir>/multi.md``; returns its path."""
    page = render(read_results(files), command=command, reps=reps)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = out / "multi.md"
    target.write_text(page)
    return target
