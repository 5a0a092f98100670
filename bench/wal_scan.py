"""Committed transactions that SQLite's write-ahead log recovery will silently drop.

SQLite rebuilds its view of a ``-wal`` file from the frames at its start: it uses every
frame up to the last commit frame before the first frame that fails the salt or
checksum test, and ignores the rest without an error. A damaged frame at the end of the
log (a crash mid-append) loses only the transaction being written; a damaged frame
earlier on loses every transaction committed after it. :func:`scan` reads the log
format (https://www.sqlite.org/fileformat2.html#walformat) and reports both counts.

Format, as read here:

- A 32-byte header of big-endian 32-bit integers: magic (``0x377f0682``: checksums over
  little-endian words, ``0x377f0683``: over big-endian words), format version
  (3007000), page size, checkpoint sequence, salt-1, salt-2, checksum-1, checksum-2
  (the checksum of the first 24 bytes, seeded with zeros).
- Frames of a 24-byte header (page number, database size in pages for a commit frame
  and 0 for any other, salt-1, salt-2, checksum-1, checksum-2; big-endian) followed by
  one page. A frame's checksum continues the previous frame's (the header's for the
  first frame) over the frame header's first 8 bytes and the page.
- The checksum runs over 32-bit word pairs ``(x0, x1)`` read in the magic's byte order:
  ``s0 += x0 + s1; s1 += x1 + s0`` modulo 2**32.

The checksum of a frame is linear in its words, so it is computed as one integer matrix
product per block of frames (``_Coefficients``) rather than word by word.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

#: Magic number of a log whose checksums read the words little-endian; ``| 1`` for big-endian.
MAGIC_LE = 0x377F0682
MAGIC_BE = 0x377F0683
#: The only format version SQLite writes and reads.
VERSION = 3007000
HEADER_SIZE = 32
FRAME_HEADER_SIZE = 24
#: Bytes read per block (rounded down to whole frames, at least one frame).
_BLOCK_BYTES = 4 << 20
_MASK = 0xFFFFFFFF


@dataclass(frozen=True)
class WalReport:
    """What SQLite's recovery will make of one ``-wal`` file.

    - ``frames``: whole frames in the file; a trailing partial frame is not counted. When
      the header's page size is not a power of two from 512 to 65536 the file has no
      frame layout and ``frames`` is 0.
    - ``valid``: frames SQLite will use: those up to and including the last commit
      frame before the first invalid frame (all frames when none is invalid). A frame is
      valid when its salts equal the header's, its page number is not 0 and its checksum
      matches the chain from the header through every earlier frame.
    - ``lost_commits``: commit frames after the first invalid frame that carry the
      header's salts, have a nonzero page number and whose checksum is right when seeded
      with the stored checksum of the frame before them: intact transactions of this log
      that SQLite will drop. Frames left over from before a log restart carry older
      salts and do not count.
    - ``header_ok``: magic, version, page size and header checksum are valid. When they
      are not, ``valid`` and ``lost_commits`` are 0: SQLite ignores a log with a bad
      magic, page size or header checksum, and refuses to open the database (``unable to
      open database file``) beside a log of another version.
    """

    frames: int
    valid: int
    lost_commits: int
    header_ok: bool


def _mat_mul(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """Product of two 2x2 matrices ``(m00, m01, m10, m11)`` modulo 2**32."""
    a00, a01, a10, a11 = a
    b00, b01, b10, b11 = b
    return (
        (a00 * b00 + a01 * b10) & _MASK,
        (a00 * b01 + a01 * b11) & _MASK,
        (a10 * b00 + a11 * b10) & _MASK,
        (a10 * b01 + a11 * b11) & _MASK,
    )


@dataclass(frozen=True)
class _Coefficients:
    """The checksum over ``n`` word pairs as a linear map of the words and the seed.

    One pair maps the state ``s = (s0, s1)`` to ``M s + (x0, x0 + x1)`` with
    ``M = [[1, 1], [1, 2]]``, so after ``n`` pairs ``s = M**n seed + sum_j M**(n-1-j)
    (x0_j, x0_j + x1_j)``, all modulo 2**32. ``words`` is that sum as a ``(2n, 2)``
    matrix: the words (``x0_0, x1_0, x0_1, ...``) times ``words`` give ``(s0, s1)``
    for a zero seed; ``seed`` is ``M**n``.
    """

    words: np.ndarray
    seed: tuple[int, int, int, int]


@lru_cache(maxsize=16)
def _coefficients(pairs: int) -> _Coefficients:
    words = np.empty((2 * pairs, 2), dtype=np.uint32)
    power = (1, 0, 0, 1)  # M**0
    step = (1, 1, 1, 2)
    for j in range(pairs - 1, -1, -1):  # pair j is multiplied by M**(pairs-1-j)
        p00, p01, p10, p11 = power
        # M**p (x0, x0 + x1) = ((p00 + p01) x0 + p01 x1, (p10 + p11) x0 + p11 x1)
        words[2 * j] = ((p00 + p01) & _MASK, (p10 + p11) & _MASK)
        words[2 * j + 1] = (p01, p11)
        power = _mat_mul(step, power)
    return _Coefficients(words=words, seed=power)


def _apply_seed(seed_map: tuple[int, int, int, int], s0: np.ndarray, s1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M**n (s0, s1)`` element-wise, modulo 2**32 (uint32 arithmetic wraps)."""
    m00, m01, m10, m11 = (np.uint32(v) for v in seed_map)
    return m00 * s0 + m01 * s1, m10 * s0 + m11 * s1


def wal_checksum(data: bytes, *, big_endian: bool, seed: tuple[int, int] = (0, 0)) -> tuple[int, int]:
    """SQLite's WAL checksum of ``data`` continued from ``seed``.

    ``data`` must be a whole number of 8-byte word pairs; its words are read big-endian
    when ``big_endian`` and little-endian otherwise (the magic number's choice).
    """
    if len(data) % 8:
        raise ValueError(f"checksum input must be a multiple of 8 bytes, got {len(data)}")
    coef = _coefficients(len(data) // 8)
    words = np.frombuffer(data, dtype=">u4" if big_endian else "<u4")
    with np.errstate(over="ignore"):
        s0, s1 = _apply_seed(coef.seed, np.uint32(seed[0]), np.uint32(seed[1]))
        add0, add1 = words @ coef.words if len(words) else (np.uint32(0), np.uint32(0))
        return int(s0 + add0), int(s1 + add1)


def _frame_words(pairs: int, page_size: int) -> np.ndarray:
    """``(24 + page_size) / 4`` rows by 2: one frame's words times this give its checksum contribution.

    The frame header's words 2-5 (salts and stored checksum) are not checksummed: their rows are 0.
    """
    coef = _coefficients(pairs)
    out = np.zeros(((FRAME_HEADER_SIZE + page_size) // 4, 2), dtype=np.uint32)
    out[0:2] = coef.words[0:2]
    out[6:] = coef.words[2:]
    return out


def _header_ok(header: bytes) -> tuple[bool, int]:
    """``(valid, page_size)`` for a 32-byte WAL header; page_size is 0 where it is not a legal size."""
    magic, version, page_size = struct.unpack(">3I", header[:12])
    if page_size < 512 or page_size > 65536 or page_size & (page_size - 1):
        page_size = 0
    if magic not in (MAGIC_LE, MAGIC_BE) or version != VERSION or not page_size:
        return False, page_size
    stored = struct.unpack(">2I", header[24:32])
    return wal_checksum(header[:24], big_endian=magic == MAGIC_BE) == stored, page_size


def scan(path: str | os.PathLike[str]) -> WalReport | None:
    """Read the WAL file at ``path`` block by block and report what recovery keeps and drops.

    None when the file does not exist or is shorter than a WAL header. Any other
    error reading it is raised. See :class:`WalReport` for what each count means.
    """
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        return None
    with f:
        header = f.read(HEADER_SIZE)
        if len(header) < HEADER_SIZE:
            return None
        ok, page_size = _header_ok(header)
        if not page_size:
            return WalReport(frames=0, valid=0, lost_commits=0, header_ok=False)
        frame_size = FRAME_HEADER_SIZE + page_size
        if not ok:
            frames = max(0, os.fstat(f.fileno()).st_size - HEADER_SIZE) // frame_size
            return WalReport(frames=frames, valid=0, lost_commits=0, header_ok=False)

        magic, _, _, _, salt1, salt2, ck1, ck2 = struct.unpack(">8I", header)
        order = ">u4" if magic == MAGIC_BE else "<u4"
        pairs = 1 + page_size // 8
        words = _frame_words(pairs, page_size)
        seed_map = _coefficients(pairs).seed
        per_block = max(1, _BLOCK_BYTES // frame_size)

        frames = 0
        first_bad: int | None = None  # index of the first invalid frame
        valid = 0  # frames up to the last commit frame before first_bad
        lost = 0
        prev0, prev1 = np.uint32(ck1), np.uint32(ck2)  # stored checksum of the frame before the block
        while True:
            block = f.read(per_block * frame_size)
            count = len(block) // frame_size
            if not count:
                break
            block = block[: count * frame_size]
            fields = np.frombuffer(block, dtype=">u4").reshape(count, frame_size // 4)
            data = fields if order == ">u4" else np.frombuffer(block, dtype=order).reshape(fields.shape)
            stored0 = fields[:, 4].astype(np.uint32)
            stored1 = fields[:, 5].astype(np.uint32)
            seed0 = np.concatenate(([prev0], stored0[:-1]))
            seed1 = np.concatenate(([prev1], stored1[:-1]))
            with np.errstate(over="ignore"):
                add = data @ words
                exp0, exp1 = _apply_seed(seed_map, seed0, seed1)
                exp0 += add[:, 0]
                exp1 += add[:, 1]
            intact = (exp0 == stored0) & (exp1 == stored1) & (fields[:, 2] == salt1) & (fields[:, 3] == salt2)
            intact &= fields[:, 0] != 0
            commit = fields[:, 1] != 0
            if first_bad is None:
                bad = np.flatnonzero(~intact)
                if len(bad):
                    first_bad = frames + int(bad[0])
                    prefix = commit[: bad[0]]
                    after = slice(int(bad[0]) + 1, None)
                    lost += int(np.count_nonzero(intact[after] & commit[after]))
                else:
                    prefix = commit
                commits = np.flatnonzero(prefix)
                if len(commits):
                    valid = frames + int(commits[-1]) + 1
            else:
                lost += int(np.count_nonzero(intact & commit))
            frames += count
            prev0, prev1 = stored0[-1], stored1[-1]
        return WalReport(frames=frames, valid=valid, lost_commits=lost, header_ok=True)
