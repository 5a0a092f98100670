"""Golden cells (``cells.py``): every agent and task reruns to its committed fingerprint, here and under
settings that imitate other CPUs, and a seed's run does not depend on its lockstep group.

The fingerprints were made on one machine (``golden_cells.json`` names its CPU); a run on
any x86-64 CPU must give them bit for bit. The child processes change what would pick
another code path on another machine: ATen's vector capability, numba's target CPU (with
an empty cache, so every kernel is compiled for it), numpy's SIMD dispatch, MKL's code
branch, thread counts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cells import CELLS, committed, fingerprints

_SCRIPT = Path(__file__).with_name("cells.py")


@pytest.mark.parametrize("name", list(CELLS))
def test_cell_reruns_to_its_committed_fingerprint(name: str) -> None:
    assert fingerprints(name) == committed()[name]


@pytest.mark.parametrize("name", ["dqn-per", "pded"])
def test_a_seed_in_a_lockstep_group_of_four_is_the_seed_alone(name: str) -> None:
    seed = CELLS[name][2]
    group = [seed + 7, seed, seed + 3, seed + 11]
    assert fingerprints(name, group) == committed()[name]


def _check_in_child(env: dict[str, str]) -> None:
    out = subprocess.run(
        [sys.executable, str(_SCRIPT), "check"],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert out.returncode in (0, 1), out.stderr[-2000:]
    got, want = json.loads(out.stdout), committed()
    differ = [name for name in CELLS if got[name] != want[name]]
    assert not differ, f"cells that differ under {env}: {differ}"


@pytest.mark.parametrize(
    "env",
    [
        {"ATEN_CPU_CAPABILITY": "default"},
        {"MKL_CBWR": "AVX2"},
        {"OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2", "NUMBA_NUM_THREADS": "2"},
    ],
    ids=["aten-scalar", "mkl-avx2", "two-threads"],
)
def test_cells_equal_under_other_library_code_paths(env: dict[str, str]) -> None:
    _check_in_child(env)


def test_cells_equal_with_numpy_held_to_its_baseline_simd() -> None:
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    targets = [t for t in __cpu_dispatch__ if __cpu_features__.get(t)]  # what this CPU would dispatch to
    if not targets:
        pytest.skip("numpy dispatches to nothing above its baseline on this CPU")
    _check_in_child({"NPY_DISABLE_CPU_FEATURES": " ".join(targets)})


def test_cells_equal_with_numba_compiled_for_a_generic_x86_64(tmp_path: Path) -> None:
    # An empty cache: every kernel is compiled for the generic target (SSE2, no FMA, no AVX).
    _check_in_child({"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path / "numba")})
