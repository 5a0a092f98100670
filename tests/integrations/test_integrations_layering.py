"""The adapters import only ``perdpp.samplers`` and their own library (never agents, bench or envs)."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_adapters_import_only_samplers_and_their_library() -> None:
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("torchrl")
    code = (
        "import sys, perdpp.integrations.sb3, perdpp.integrations.torchrl; "
        "print(sorted({m.split('.')[1] for m in sys.modules if m.startswith('perdpp.')}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['integrations', 'samplers']"
