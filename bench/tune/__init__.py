"""Hyperparameter search with Optuna (``perdpp tune``, ``perdpp tune-report``).

- ``bench.tune.space``: the search space (defaults, extras, ``--space`` TOML files);
- ``bench.tune.objective``: mean over maps and seeds of the normalised area under the
  success-rate curve, reported per epoch for pruning;
- ``bench.tune.study`` / ``worker``: create or resume a study, run worker processes;
- ``bench.tune.storage`` / ``recovery`` / ``owner``: journal file or RDB storage, and
  retrying trials whose worker died;
- ``bench.tune.report``: ``tuning.md`` with figures.

``best_params(study, storage)`` returns a study's best parameters as dotted keys.
"""

import importlib
from typing import Any

# Optuna loads only when something of the search is used (``perdpp tune --help`` stays light).
_LAZY = {
    "DEFAULT": "space",
    "EXTRAS": "space",
    "ParamSpec": "space",
    "Space": "space",
    "build_space": "space",
    "parse_extras": "space",
    "read_space_file": "space",
    "TuneSpec": "spec",
    "DEFAULT_STORAGE": "defaults",
    "TuneResult": "study",
    "best_params": "study",
    "run_tune": "study",
}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)


__all__ = sorted(_LAZY)
