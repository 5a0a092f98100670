"""Shared helpers for the bench tests: a tiny training budget and CLI runners."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

#: A training budget small enough for a cell to take well under a second.
TINY = [
    "--set",
    "train.epochs=2",
    "--set",
    "train.epoch_steps=100",
    "--set",
    "train.final_window=1",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "env.max_episode_steps=50",
]


def file_digest(path: Path) -> str | None:
    """sha256 of a file and its WAL, or None when it does not exist."""
    if not path.exists():
        return None
    h = hashlib.sha256(path.read_bytes())
    wal = Path(str(path) + "-wal")
    if wal.exists():
        h.update(wal.read_bytes())
    return h.hexdigest()


def perdpp(*args: str, env: dict[str, str] | None = None, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run the CLI in a fresh process (as a user would), capturing output."""
    full_env = dict(os.environ, PYTHONHASHSEED="0", **(env or {}))
    return subprocess.run(
        [sys.executable, "-m", "perdpp.bench", *args],
        cwd=REPO,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def tiny() -> list[str]:
    """``--set`` flags for a tiny training budget."""
    return list(TINY)


@pytest.fixture
def digest():
    """:func:`file_digest` as a fixture."""
    return file_digest


@pytest.fixture
def sub_cli():
    """The CLI in a subprocess: :func:`perdpp`."""
    return perdpp


@pytest.fixture
def repo() -> Path:
    return REPO


@pytest.fixture
def cli():
    """In-process CLI: returns (exit code, stdout, stderr)."""
    from perdpp.bench.cli import main

    def run(*args: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
        code = main(list(args))
        out = capsys.readouterr()
        return code, out.out, out.err

    return run
