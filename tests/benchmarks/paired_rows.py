"""Before/after speed of two checkouts, paired: every `perdpp microbench train` row run by both, back to back.

usage: .venv/bin/python tests/benchmarks/paired_rows.py BEFORE_CHECKOUT AFTER_CHECKOUT [ROUNDS [ROW ...]]

ROW as AGENT:SEEDS (e.g. pded:10) runs only those rows (SB3 as sb3:1); default: all of them.

Each row (dqn, elastic and pded at S = 1 and 10, 4000 env steps, the microbench's settings) runs
in a fresh process per checkout, the two one after the other, the order alternating between
rounds (default 3), so that a machine whose speed drifts over minutes slows both alike. SB3 DQN
runs once per round with the after checkout. Prints each run's wall time and, per row, the median
over rounds of after/before. A checkout is a git work tree of this repository (its packages are
imported through a temporary folder of links laid out as the installed `perdpp` package), with
the same environment's packages. Not collected by pytest.
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROWS = [("sb3", 1), ("dqn", 1), ("dqn", 10), ("elastic", 1), ("elastic", 10), ("pded", 1), ("pded", 10)]
SUBPACKAGES = ("envs", "samplers", "agents", "bench", "integrations")


def run_row(agent: str, seeds: int) -> None:
    """Child: one warm-up, one measured 4000-step run; prints its wall time and env steps per second as JSON."""
    from perdpp.bench.microbench.train import _ours, _sb3

    if agent == "sb3":
        _sb3(500)
        m = _sb3(4000)
    else:
        _ours(agent, min(seeds, 2), 500)
        m = _ours(agent, seeds, 4000)
    print(json.dumps({"wall": m["wall_s"], "sps": m["steps_per_s"]}))


def importable(checkout: Path, into: Path) -> Path:
    """A folder that makes ``checkout`` importable as ``perdpp`` (links to its top-level package folders)."""
    pkg = into / "perdpp"
    pkg.mkdir(parents=True)
    for item in (checkout / "perdpp").iterdir():
        (pkg / item.name).symlink_to(item)
    for sub in SUBPACKAGES:
        if not (pkg / sub).exists():
            (pkg / sub).symlink_to(checkout / sub)
    return into


def main(before: Path, after: Path, rounds: int, rows: list[tuple[str, int]] | None = None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        paths = {"before": importable(before, Path(tmp) / "before"), "after": importable(after, Path(tmp) / "after")}
        res: dict[str, dict[str, list[float]]] = {}
        for rnd in range(rounds):
            order = ("before", "after") if rnd % 2 == 0 else ("after", "before")
            for agent, seeds in rows or ROWS:
                for ver in order:
                    if agent == "sb3" and ver == "before":
                        continue
                    out = subprocess.run(
                        [sys.executable, __file__, "--row", agent, str(seeds)],
                        capture_output=True,
                        text=True,
                        check=True,
                        env={**os.environ, "PYTHONPATH": str(paths[ver])},
                    )
                    wall = json.loads(out.stdout.strip().splitlines()[-1])["wall"]
                    res.setdefault(f"{agent} S={seeds}", {}).setdefault(ver, []).append(wall)
                    print(f"round {rnd}: {agent} S={seeds} {ver} {wall:.2f} s", flush=True)
        for row, v in res.items():
            if "before" not in v:
                print(f"{row:14s} after {statistics.median(v['after']):6.2f} s")
                continue
            ratio = statistics.median(a / b for a, b in zip(v["after"], v["before"]))
            print(
                f"{row:14s} before {statistics.median(v['before']):6.2f} s  "
                f"after {statistics.median(v['after']):6.2f} s"
                f"  after/before {ratio:.3f}"
            )


if __name__ == "__main__":
    if sys.argv[1] == "--row":
        run_row(sys.argv[2], int(sys.argv[3]))
    else:
        picked = [(r.split(":")[0], int(r.split(":")[1])) for r in sys.argv[4:]]
        main(
            Path(sys.argv[1]).resolve(),
            Path(sys.argv[2]).resolve(),
            int(sys.argv[3]) if len(sys.argv) > 3 else 3,
            picked or None,
        )
