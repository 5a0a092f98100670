"""Test-session guard: the suite is imported only as ``perdpp.*``.

The repository keeps envs/, samplers/, agents/ and bench/ at its root, so from
here they would also import under their bare names, as a second copy of every
module (two registries, two numba caches) that an installed wheel does not
have. This finder refuses those names for the whole session.
"""

from __future__ import annotations

import importlib.abc
import sys

LEGACY = ("envs", "samplers", "agents", "bench", "integrations")


class _RefuseLegacyNames(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):  # noqa: ANN001, ANN201 - importlib protocol
        if fullname.split(".", 1)[0] in LEGACY:
            raise ImportError(
                f"{fullname!r}: import the suite as perdpp.{fullname} (the bare name is the "
                f"repository folder, not the installed package)"
            )
        return None


sys.meta_path.insert(0, _RefuseLegacyNames())
