"""The libraries' own test suites against our adapters, through tests/external/ (slow: they run hundreds of tests).

SB3's come from the installed version's source release on PyPI; TorchRL's from the checkout that
``PERDPP_TORCHRL_SRC`` names (its PyPI wheels hold no tests). Their sorting is tested quickly in
``test_sb3_own_tests_sorting.py`` and ``test_torchrl_own_tests_sorting.py``.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

EXTERNAL = Path(__file__).resolve().parents[1] / "external"


def _load(name: str):  # noqa: ANN202
    spec = importlib.util.spec_from_file_location(name, EXTERNAL / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_sb3_own_buffer_tests_pass_on_the_per_buffer(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("stable_baselines3")
    args = ["--suite", "buffers", "--buffers", "PERReplayBuffer", "--out", str(tmp_path)]
    assert _load("sb3_own_tests").main(args) == 0


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("PERDPP_TORCHRL_SRC"), reason="needs PERDPP_TORCHRL_SRC, a pytorch/rl checkout")
def test_torchrl_own_prioritized_tests_pass_on_the_per_sampler(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("torchrl")
    assert _load("torchrl_own_tests").main(["--samplers", "PERSampler", "--out", str(tmp_path)]) == 0
