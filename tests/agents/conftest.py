"""Shared fixtures for the agents tests: a small maze every agent should learn quickly."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

# A 6x6 maze: the straight diagonal is blocked, so the agent must learn to go around.
SMALL_MAP = """\
; 6x6 test maze for agents
S.....
.##...
..#.#.
.#....
...##.
.....G
"""


@pytest.fixture(scope="session")
def small_map(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = Path(tmp_path_factory.mktemp("maps")) / "small6.txt"
    path.write_text(SMALL_MAP)
    return str(path)


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)
