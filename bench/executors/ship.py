"""Ship the suite to Ray workers that lack it: the wheel through Ray's ``runtime_env``.

``py_modules`` on the ``perdpp`` folder alone would ship an almost empty
package (the subpackages live in the repository's root folders and are mapped
under ``perdpp`` only by the install), so the driver builds the wheel, the one
artifact that holds them all, and Ray installs it on every worker. The wheel
carries no dependencies: the workers need numpy, torch and the rest already.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import perdpp


def source_root() -> Path | None:
    """The checkout this process imports the suite from, or None for an installed wheel."""
    import perdpp.envs

    root = Path(perdpp.envs.__file__).resolve().parents[1]
    return root if (root / "pyproject.toml").is_file() and (root / "envs").is_dir() else None


def build_wheel(out_dir: str | Path) -> Path:
    """Build the suite's wheel from the checkout into ``out_dir`` (offline: no build isolation)."""
    root = source_root()
    if root is None:
        raise ValueError(
            "--ship-wheel: the suite is not running from a source checkout; build a wheel there "
            "(pip wheel --no-deps .) and pass --ship-wheel PATH"
        )
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        # setuptools writes build/ beside the sources: build a copy, leaving the checkout as it is.
        src = Path(tmp) / "src"
        shutil.copytree(
            root,
            src,
            ignore=shutil.ignore_patterns(
                ".venv", ".git", "build", "results", "leaderboards", "__pycache__", "*.egg-info", ".hypothesis"
            ),
        )
        proc = subprocess.run(
            [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(src)],
            capture_output=True,
            text=True,
            timeout=600,
        )
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["pip wheel failed"])[-1]
        raise ValueError(f"--ship-wheel: building the wheel failed: {last}")
    wheels = sorted(out.glob(f"perdpp_bench-{perdpp.__version__}-*.whl"), key=lambda p: p.stat().st_mtime)
    if not wheels:
        raise ValueError(f"--ship-wheel: pip wrote no perdpp_bench {perdpp.__version__} wheel into {out}")
    return wheels[-1]


def runtime_env(wheel: str | Path) -> dict[str, Any]:
    """The ``ray.init(runtime_env=...)`` that installs ``wheel`` on every worker."""
    path = Path(wheel)
    if path.suffix != ".whl" or not path.is_file():
        raise ValueError(f"--ship-wheel: {wheel} is not a wheel file (*.whl)")
    return {"py_modules": [str(path.resolve())]}
