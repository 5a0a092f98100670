"""MinAtar's own DQN (``examples/dqn.py`` of its repository), run unmodified at a given budget, seed by seed.

    python tests/external/minatar_own_dqn.py --source PATH [--game breakout] [--seeds 0-9]
        [--frames 500000] [--out leaderboards/data/minatar-own-dqn.csv]

The reference for the ``minatar-dqn`` preset: the page compares our DQN with a value read
from the MinAtar paper's figure; this runs the paper's own code at our budget on the same
machine, so the two implementations can be compared seed against seed. Nothing of
MinAtar's is kept in this repository: ``--source`` (or ``PERDPP_MINATAR``) is a checkout
of https://github.com/kenjyoung/MinAtar; the script loads its ``examples/dqn.py`` as a
module, sets only ``NUM_FRAMES``, seeds Python's ``random``, NumPy's global generator,
torch and the environment with the seed, runs ``dqn()`` on one torch thread and reads the
returns it saves. It needs the ``minatar`` package (the project's ``minatar`` extra).

Each finished seed appends one row to ``--out`` (a CSV): the game, seed, frames, the mean
return of the last 100 episodes at the end (the score the ``minatar-dqn`` page uses) and at
100k and 250k frames, the episode count, the wall time, the versions and the source's
commit. A seed already in the file for the same game and frames is skipped, so a killed
run resumes; two processes may share a file (each appends whole rows).
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import os
import random
import subprocess
import sys
import tempfile
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

COLUMNS = [
    "game",
    "seed",
    "frames",
    "last100_return",
    "last100_at_100k",
    "last100_at_250k",
    "episodes",
    "wall_s",
    "minatar",
    "torch",
    "source_commit",
]


def parse_seeds(text: str) -> list[int]:
    """``0-9``, ``3,5`` or a mix, as ``perdpp train --seeds``."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            lo, hi = part.split("-", 1)
            seeds.extend(range(int(lo), int(hi) + 1))
        elif part:
            seeds.append(int(part))
    return seeds


def last100_at(returns: list[float], stamps: list[int], frame: int) -> float:
    """Mean return of the last 100 episodes that ended by ``frame`` (NaN if none)."""
    done = [g for g, t in zip(returns, stamps) if t <= frame]
    tail = done[-100:]
    return sum(tail) / len(tail) if tail else float("nan")


def done_seeds(out: Path, game: str, frames: int) -> set[int]:
    if not out.exists():
        return set()
    with out.open(newline="") as f:
        return {int(r["seed"]) for r in csv.DictReader(f) if r["game"] == game and int(r["frames"]) == frames}


def run_seed(source: Path, game: str, seed: int, frames: int) -> dict[str, object]:
    import numpy
    import torch
    from minatar import Environment

    torch.set_num_threads(1)
    spec = importlib.util.spec_from_file_location(f"minatar_examples_dqn_{seed}", source / "examples" / "dqn.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.NUM_FRAMES = frames
    random.seed(seed)
    numpy.random.seed(seed)
    torch.manual_seed(seed)
    env = Environment(game)
    env.seed(seed)
    with tempfile.TemporaryDirectory() as tmp:
        prefix = os.path.join(tmp, game)
        start = time.perf_counter()
        module.dqn(env, False, False, prefix)
        wall = time.perf_counter() - start
        saved = torch.load(prefix + "_data_and_weights", weights_only=False)
    returns = [float(g) for g in saved["returns"]]
    stamps = [int(t) for t in saved["frame_stamps"]]
    return {
        "game": game,
        "seed": seed,
        "frames": frames,
        "last100_return": round(last100_at(returns, stamps, frames), 4),
        "last100_at_100k": round(last100_at(returns, stamps, 100_000), 4),
        "last100_at_250k": round(last100_at(returns, stamps, 250_000), 4),
        "episodes": len(returns),
        "wall_s": round(wall, 1),
        "minatar": installed_version("minatar"),
        "torch": torch.__version__,
        "source_commit": source_commit(source),
    }


def installed_version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"


def source_commit(source: Path) -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(source), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        )
        return out.stdout.strip()[:12]
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", default=os.environ.get("PERDPP_MINATAR"), help="a MinAtar checkout")
    parser.add_argument("--game", default="breakout", help="a MinAtar game name (default breakout)")
    parser.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 3,5 (default 0-9)")
    parser.add_argument("--frames", type=int, default=500_000, help="frames per seed (default 500000)")
    parser.add_argument("--out", default="leaderboards/data/minatar-own-dqn.csv", help="the CSV rows are appended to")
    args = parser.parse_args(argv)
    if not args.source or not (Path(args.source) / "examples" / "dqn.py").is_file():
        print(
            "minatar_own_dqn: --source (or PERDPP_MINATAR) must be a MinAtar checkout with examples/dqn.py",
            file=sys.stderr,
        )
        return 2
    if args.frames < 1:
        print(f"minatar_own_dqn: --frames must be a positive integer, got {args.frames}", file=sys.stderr)
        return 2
    source = Path(args.source)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for seed in parse_seeds(args.seeds):
        if seed in done_seeds(out, args.game, args.frames):
            print(f"{args.game} seed {seed}: already in {out}")
            continue
        row = run_seed(source, args.game, seed, args.frames)
        new = not out.exists() or out.stat().st_size == 0
        with out.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            if new:
                writer.writeheader()
            writer.writerow(row)
        print(f"{args.game} seed {seed}: last-100 return {row['last100_return']} ({row['wall_s']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
