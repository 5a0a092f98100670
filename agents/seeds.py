"""Seed lists as users type them, and the per-seed random streams derived from a seed.

``parse_seeds("0-9")``, ``parse_seeds("0,3,5")`` and mixes such as ``"0-2,7,10-11"``
are accepted everywhere a list of seeds is (``perdpp train --seeds``, grids).
"""

from __future__ import annotations

import numpy as np

# Stream ids: each random consumer of a seed gets its own SeedSequence child, so
# adding a consumer never shifts another's draws.
STREAM_INIT = 0  # network initialisation (torch.Generator)
STREAM_EXPLORE = 1  # epsilon-greedy coin flips and random actions
STREAM_SAMPLER = 2  # the replay sampler's generator
STREAM_ENV = 3  # env reset seeds (random starts)
STREAM_EVAL = 4  # evaluation from random start cells


def parse_seeds(text: str) -> list[int]:
    """Parse ``"0-9"``, ``"0,3,5"`` or a mix (``"0-2,7"``) into a list of distinct ints.

    Order of first appearance is kept; ranges are inclusive. Raises ``ValueError``
    with a one-line message on anything else (empty parts, ``5-3``, negatives, repeats).
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError("seeds: empty seed list (use e.g. 0-9 or 0,3,5)")
    out: list[int] = []
    seen: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            raise ValueError(f"seeds: empty item in {text!r} (use e.g. 0-9 or 0,3,5)")
        lo_s, sep, hi_s = part.partition("-")
        try:
            lo = int(lo_s)
            hi = int(hi_s) if sep else lo
        except ValueError:
            raise ValueError(f"seeds: {part!r} is not an integer or a range a-b (use e.g. 0-9 or 0,3,5)") from None
        if lo < 0 or hi < 0:
            raise ValueError(f"seeds: {part!r}: seeds must be non-negative")
        if hi < lo:
            raise ValueError(f"seeds: {part!r}: range end is below its start")
        for s in range(lo, hi + 1):
            if s in seen:
                raise ValueError(f"seeds: seed {s} appears twice in {text!r}")
            seen.add(s)
            out.append(s)
    return out


def stream_seed(seed: int, stream: int) -> int:
    """A 63-bit integer seed for one random stream of one run seed (depends on both only)."""
    state = np.random.SeedSequence([int(seed), int(stream), 0x5EED]).generate_state(2, dtype=np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1])) & ((1 << 63) - 1)


def stream_rng(seed: int, stream: int) -> np.random.Generator:
    """The numpy Generator of one stream of one run seed."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(stream), 0x5EED]))
