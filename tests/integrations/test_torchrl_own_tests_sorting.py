"""tests/external/torchrl_own_tests.py sorts TorchRL's test outcomes: a difference made on purpose is not a failure,
and a baseline that failed only because TorchRL's C++ trees do not load excuses nothing."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "external" / "torchrl_own_tests.py"


def _load():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("torchrl_own_tests", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


REPORT = """<testsuites><testsuite>
<testcase classname="rb.test_prioritized" name="test_ok"/>
<testcase classname="rb.test_prioritized" name="test_cuda"><skipped message="no cuda"/></testcase>
<testcase classname="rb.test_prioritized" name="test_prb_new_item_gets_max_priority[True-0.4]"><failure
 message="ValueError: PrioritizedSampler: max_priority_within_buffer=True is not supported: new data gets">t</failure>
</testcase>
<testcase classname="rb.test_prioritized" name="test_prb[device0-True-pk]"><failure
 message="RuntimeError: shape '[1]' is invalid for input of size 4">t</failure></testcase>
<testcase classname="rb.test_samplers" name="test_sum"><failure message="AssertionError: 3 != 4">t</failure></testcase>
</testsuite></testsuites>"""


def test_outcomes_sort_refusals_and_rules_apart_from_failures(tmp_path) -> None:  # noqa: ANN001
    report = tmp_path / "r.xml"
    report.write_text(REPORT)
    module = _load()
    got = module._outcomes(report, "PERRankSampler")
    assert got["passed"] == ["rb.test_prioritized::test_ok"]
    assert got["skipped"] == ["rb.test_prioritized::test_cuda"]
    design = {d["test"]: d["why"] for d in got["by_design"]}
    assert "max tree" in design["rb.test_prioritized::test_prb_new_item_gets_max_priority[True-0.4]"]
    assert "sets a rank" in design["rb.test_prioritized::test_prb[device0-True-pk]"]  # a rule of rank PER only
    assert [f["test"] for f in got["failed"]] == ["rb.test_samplers::test_sum"]
    # The same strong-update test is a failure for proportional PER, which must pass it.
    per = module._outcomes(report, "PERSampler")
    assert "rb.test_prioritized::test_prb[device0-True-pk]" in [f["test"] for f in per["failed"]]


def test_no_source_or_an_unknown_sampler_is_one_line_and_exit_2(capsys, monkeypatch, tmp_path) -> None:  # noqa: ANN001
    monkeypatch.delenv("PERDPP_TORCHRL_SRC", raising=False)
    module = _load()
    assert module.main([]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "give --source PATH" in err
    assert module.main(["--source", str(tmp_path), "--samplers", "PERSampler,Nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown sampler 'Nope'; valid: PERSampler" in err
    assert module.main(["--source", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "has no test/rb/test_prioritized.py" in err
