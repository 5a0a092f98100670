"""Fixtures for the tuning tests (helpers live in tune_helpers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def storage(tmp_path: Path) -> Path:
    """A fresh journal file path."""
    return tmp_path / "tune.log"
