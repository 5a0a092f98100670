"""What tests/external's runners of a library's own test suite share: sorting a junit report, one line per run."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

#: (test id, failure text) -> the reason a failure is a difference made on purpose, or None.
Reason = Callable[[str, str], "str | None"]


def outcomes(report: Path, reason: Reason) -> dict[str, list]:
    """passed / skipped / by_design / failed test ids from a junit report (failed and by-design with messages)."""
    got: dict[str, list] = {"passed": [], "skipped": [], "by_design": [], "failed": []}
    for case in ET.parse(report).getroot().iter("testcase"):
        name = f"{case.get('classname')}::{case.get('name')}"
        bad = case.find("failure")
        if bad is None:
            bad = case.find("error")
        if case.find("skipped") is not None:
            got["skipped"].append(name)
        elif bad is None:
            got["passed"].append(name)
        else:
            why = reason(name, f"{bad.get('message', '')}\n{bad.text or ''}")
            line = (bad.get("message") or "").splitlines()[0][:200] if bad.get("message") else ""
            got["by_design" if why else "failed"].append({"test": name, "message": line, "why": why})
    return got


def split_and_print(label: str, got: dict[str, list], failing_anyway: set[str], library: str) -> bool:
    """Moves the failures that fail with ``library``'s own classes too apart, prints the run; True when clean."""
    key = f"fails_with_{library.lower()}_too"
    got[key] = [f for f in got["failed"] if f["test"] in failing_anyway]
    got["failed"] = [f for f in got["failed"] if f["test"] not in failing_anyway]
    print(
        f"{label} passed {len(got['passed']):3d}  skipped {len(got['skipped']):2d}  "
        f"refused by design {len(got['by_design']):2d}  fails with {library}'s own too "
        f"{len(got[key]):2d}  failed {len(got['failed']):2d}"
    )
    for f in got["failed"] + got[key]:
        tag = "FAILED" if f in got["failed"] else f"FAILS WITH {library.upper()}'S OWN TOO"
        print(f"    {tag} {f['test']}: {f['message']}")
    return not got["failed"]
