"""Every code block of the README and the documentation runs as written.

A block is a fenced block whose language is ``python``, ``bash``, ``sh``, ``shell``,
``console`` or none; ``text`` blocks (diagrams, output) are not code. The line before a
block may say how it is run: ``<!-- long run -->`` makes its test a slow one (``make
test-all``), ``<!-- not run: REASON -->`` leaves it out, for what a test must not do
(install packages, start a server, run the suite's own set-up). Each block runs in a
fresh folder holding the repository's ``archive/`` files (as links: reading them reads
the committed files, writing one writes a new file there), ``tests/`` and ``.venv``,
with the environment's ``bin`` first on ``PATH``: shell blocks under ``bash -e -o
pipefail``, Python blocks in a new interpreter.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHELL = {"bash", "sh", "shell", "console", ""}
_FENCE = re.compile(r"^```([\w+-]*)\s*$")
_MARK = re.compile(r"^<!--\s*(long run|not run:[^>]*)\s*-->\s*$")


@dataclass(frozen=True)
class Block:
    """One fenced code block: where it is, its language, its text, and its mark (``""``, long run, not run)."""

    path: Path
    line: int
    lang: str
    code: str
    mark: str

    @property
    def id(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def blocks(path: Path) -> list[Block]:
    """The code blocks of one Markdown file, in order."""
    lines = path.read_text(encoding="utf-8").splitlines()
    out, i = [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1).lower()
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        mark = _MARK.match(lines[start - 1]) if start > 0 else None
        if lang in SHELL or lang == "python":
            out.append(
                Block(path, start + 1, lang, "\n".join(lines[start + 1 : j]) + "\n", mark.group(1) if mark else "")
            )
        i = j + 1
    return out


def documents() -> list[Path]:
    """The README and every page of the documentation site (the leaderboards are generated, not written)."""
    docs = [p for p in sorted((ROOT / "docs").rglob("*.md")) if "leaderboards" not in p.relative_to(ROOT).parts]
    return [ROOT / "README.md", *docs]


def _params() -> list[object]:
    params = []
    for path in documents():
        for b in blocks(path):
            if b.mark.startswith("not run"):
                continue
            marks = [pytest.mark.slow] if b.mark == "long run" else []
            params.append(pytest.param(b, id=b.id, marks=marks))
    return params


def _workdir(tmp: Path) -> Path:
    (tmp / "archive").mkdir()
    for f in sorted((ROOT / "archive").iterdir()):
        (tmp / "archive" / f.name).symlink_to(f)
    (tmp / "tests").symlink_to(ROOT / "tests")
    (tmp / ".venv").symlink_to(Path(sys.prefix))
    return tmp


@pytest.mark.parametrize("block", _params())
def test_code_block_runs(block: Block, tmp_path: Path) -> None:
    cwd = _workdir(tmp_path)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    if block.lang == "python":
        cmd = [sys.executable, "-c", block.code]
    else:
        cmd = ["bash", "-e", "-o", "pipefail", "-c", block.code]
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900, check=False)
    assert out.returncode == 0, f"{block.id} failed:\n{block.code}\n--- stderr ---\n{out.stderr[-3000:]}"


def test_the_blocks_are_found() -> None:
    found = [b for p in documents() for b in blocks(p)]
    assert any(b.lang == "python" for b in found) and any(b.mark == "long run" for b in found)
    assert all(b.code.strip() for b in found)
    readme = {b.line for b in blocks(ROOT / "README.md")}
    assert len(readme) >= 4  # the README's commands and its Python example
