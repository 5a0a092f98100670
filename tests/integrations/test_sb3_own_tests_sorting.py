"""tests/external/sb3_own_tests.py sorts SB3's test outcomes: a refusal made on purpose is not a failure."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "external" / "sb3_own_tests.py"


def _load():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("sb3_own_tests", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_outcomes_sort_by_design_refusals_apart_from_failures(tmp_path) -> None:  # noqa: ANN001
    report = tmp_path / "r.xml"
    report.write_text(
        """<testsuites><testsuite>
<testcase classname="tests.test_buffers" name="test_ok"/>
<testcase classname="tests.test_buffers" name="test_skip"><skipped message="no cuda"/></testcase>
<testcase classname="tests.test_dict_env" name="test_dict[DQN]"><failure message="ValueError: PERReplayBuffer
 takes the observation spaces SB3's ReplayBuffer stores (Box, Discrete, MultiDiscrete, MultiBinary),
 not Dict; flatten it first">trace</failure></testcase>
<testcase classname="tests.test_run" name="test_dqn"><failure message="AssertionError: 3 != 4">t</failure></testcase>
<testcase classname="tests.test_x" name="test_err"><error message="RuntimeError: boom">trace</error></testcase>
</testsuite></testsuites>"""
    )
    got = _load()._outcomes(report)
    assert got["passed"] == ["tests.test_buffers::test_ok"]
    assert got["skipped"] == ["tests.test_buffers::test_skip"]
    assert [d["test"] for d in got["by_design"]] == ["tests.test_dict_env::test_dict[DQN]"]
    assert "Dict observations are refused" in got["by_design"][0]["why"]
    assert [f["test"] for f in got["failed"]] == ["tests.test_run::test_dqn", "tests.test_x::test_err"]
    assert got["failed"][0]["message"] == "AssertionError: 3 != 4"


def test_an_unknown_buffer_is_one_line_and_exit_2(capsys) -> None:  # noqa: ANN001
    assert _load().main(["--buffers", "PERReplayBuffer,Nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown buffer 'Nope'; valid: PERReplayBuffer" in err
