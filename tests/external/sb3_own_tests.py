"""Stable-Baselines3's own tests run against perdpp's SB3 adapter, from SB3's source release on PyPI.

    python tests/external/sb3_own_tests.py [--suite buffers|dqn|all] [--buffers PERReplayBuffer,...] [--out DIR]

Nothing of SB3's is kept in this repository: the script downloads the source
distribution of the *installed* stable-baselines3 version (``pip download
--no-binary``), unpacks its ``tests/`` folder under ``--out`` (default
``results/external/sb3``), and writes a ``conftest.py`` there that swaps one of our
classes in for SB3's before the tests import it:

- ``buffers``: SB3's ``tests/test_buffers.py`` and ``tests/test_n_step_replay.py`` with
  ``stable_baselines3.common.buffers.ReplayBuffer`` replaced by each of our buffers (a TD
  function attached, so the buffers that score candidates can sample);
- ``dqn``: every SB3 test whose id names DQN, with ``stable_baselines3.DQN`` replaced by
  ``PERDQN`` training from each of our buffers (``tests/test_utils.py`` is left out: it
  imports ``ale_py``).

Each suite also runs once with SB3's own classes (the baseline). A failure is then
sorted: a test that fails with SB3's own classes too is listed apart; a refusal this
adapter makes on purpose (Dict observations, ``HerReplayBuffer``,
``optimize_memory_usage=True``, and SB3's ``DictReplayBuffer`` which cannot run with
``ReplayBuffer`` swapped out under it), found by its message, is *by design*; anything
else is a *failure*. The script prints one line per buffer and suite and exits 1 when
any failure is neither.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
from importlib.metadata import version
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from own_suite import outcomes, split_and_print  # noqa: E402

BUFFERS = ("PERReplayBuffer", "PERRankReplayBuffer", "PERDPPReplayBuffer", "LaBERReplayBuffer", "PERLaBERReplayBuffer")

#: Substrings of a failure's message that mark a refusal this adapter makes on purpose, with the reason.
BY_DESIGN = (
    ("not Dict; flatten it first", "Dict observations are refused (docs/guide/integrations.md)"),
    ("got HerReplayBuffer", "PERDQN trains from its prioritized buffers only; HER needs Dict observations"),
    ("does not support optimize_memory_usage=True", "obs and next_obs share slots, so a priority would be shared"),
    (
        "super(type, obj): obj must be an instance or subtype of type",
        "SB3's DictReplayBuffer calls super(ReplayBuffer, self), which breaks once ReplayBuffer is swapped",
    ),
)

CONFTEST = """# Written by perdpp's tests/external/sb3_own_tests.py: swaps perdpp's SB3 adapter in for SB3's classes.
import os

import numpy as np
import stable_baselines3
import stable_baselines3.common.buffers as buffers
import stable_baselines3.dqn

import perdpp.integrations.sb3 as ours

ours_buffer = getattr(ours, os.environ["PERDPP_SB3_BUFFER"], None)  # unset: SB3's own classes (the baseline)
suite = os.environ["PERDPP_SB3_SUITE"]

if ours_buffer is None:
    pass
elif suite == "buffers":

    class ReplayBuffer(ours_buffer):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.set_td_fn(lambda s: np.abs(s.rewards.cpu().numpy().reshape(-1)) + 0.1)

    buffers.ReplayBuffer = ReplayBuffer
else:

    class DQN(ours.PERDQN):
        def __init__(self, policy, env, *args, replay_buffer_class=None, **kwargs):
            super().__init__(policy, env, *args, replay_buffer_class=replay_buffer_class or ours_buffer, **kwargs)

    stable_baselines3.DQN = DQN
    stable_baselines3.dqn.DQN = DQN
"""


def fetch_tests(out: Path) -> Path:
    """SB3's ``tests/`` of the installed version under ``out`` (downloaded and unpacked once); returns its folder."""
    v = version("stable-baselines3")
    root = out / f"stable_baselines3-{v}"
    if not (root / "tests").is_dir():
        out.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--no-binary", ":all:"]
        subprocess.run([*cmd, f"stable-baselines3=={v}", "-d", str(out)], check=True)
        with tarfile.open(out / f"stable_baselines3-{v}.tar.gz") as tar:
            members = [m for m in tar.getmembers() if m.name.startswith(f"stable_baselines3-{v}/tests/")]
            tar.extractall(out, members=members, filter="data")
    (root / "tests" / "conftest.py").write_text(CONFTEST)
    return root


def _outcomes(report: Path) -> dict[str, list]:
    """The report's outcomes, a failure by design when ``BY_DESIGN`` names its message."""
    return outcomes(report, lambda name, text: next((r for needle, r in BY_DESIGN if needle in text), None))


def run_suite(root: Path, suite: str, buffer: str) -> dict[str, list]:
    """One suite with one of our buffers swapped in (``buffer`` "sb3": none, SB3's own classes); the outcomes."""
    tests = root / "tests"
    if suite == "buffers":
        args = [str(tests / "test_buffers.py"), str(tests / "test_n_step_replay.py")]
    else:
        args = [str(tests), "-k", "DQN or dqn", "--ignore", str(tests / "test_utils.py")]
        args += ["--ignore", str(tests / "test_buffers.py")]
    report = root / f"report-{suite}-{buffer}.xml"
    env = {**os.environ, "PERDPP_SB3_BUFFER": buffer, "PERDPP_SB3_SUITE": suite}
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--junitxml", str(report), *args]
    subprocess.run(cmd, cwd=root, env=env, capture_output=True, check=False)
    return _outcomes(report)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", choices=("buffers", "dqn", "all"), default="all")
    p.add_argument("--buffers", default=",".join(BUFFERS), help=f"comma-separated, from {', '.join(BUFFERS)}")
    p.add_argument("--out", default="results/external/sb3", help="where SB3's tests and the reports go")
    args = p.parse_args(argv)
    chosen = [b for b in args.buffers.split(",") if b]
    unknown = sorted(set(chosen) - set(BUFFERS))
    if unknown:
        print(f"sb3_own_tests: unknown buffer {unknown[0]!r}; valid: {', '.join(BUFFERS)}", file=sys.stderr)
        return 2
    root = fetch_tests(Path(args.out).resolve())
    summary, clean = {}, True
    for suite in ("buffers", "dqn") if args.suite == "all" else (args.suite,):
        # The baseline: the same tests with SB3's own classes. A test that fails there too is not ours to fix.
        base = run_suite(root, suite, "sb3")
        summary[f"{suite}/sb3"] = base
        failing_anyway = {f["test"] for f in base["failed"] + base["by_design"]}
        print(
            f"{suite:7s} {'(SB3 own classes)':21s} passed {len(base['passed']):3d}  skipped {len(base['skipped']):2d}  "
            f"failed {len(base['failed']) + len(base['by_design']):2d}"
        )
        for buffer in chosen:
            got = run_suite(root, suite, buffer)
            summary[f"{suite}/{buffer}"] = got
            clean &= split_and_print(f"{suite:7s} {buffer:21s}", got, failing_anyway, "SB3")
    (root / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"stable-baselines3 {version('stable-baselines3')}; reports and summary.json in {root}")
    return 0 if clean else 1


if __name__ == "__main__":
    raise SystemExit(main())
