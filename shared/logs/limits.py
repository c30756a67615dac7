"""Bounds on what reading a log may decompress: per chunk, per log, and per byte of the file.

An MCAP chunk's header says how many bytes its records decompress to, and a few KB of zstd can
decode to a GiB of zeros. Readers therefore refuse a chunk that claims more than
:attr:`DecompressionLimits.chunk_bytes` *before* decompressing it, decompress by streaming into a
buffer of the claimed size (never past it), and stop a pass over a file once its chunks together
claim more than :meth:`DecompressionLimits.log_budget`.

The defaults come from what real logs need: the recorder closes a chunk past 1 MiB (real
simulator drives: chunks of at most 1.05 MiB, 1.05 bytes decompressed per byte of file), MCAP
tools write 4 MiB chunks, and one raw 4K RGB image (24 MiB) fits in a chunk of 32 MiB.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

MiB: Final = 1 << 20
GiB: Final = 1 << 30
ZSTD_WINDOW: Final = 1 << 27  # zstd's default window bound (ZSTD_WINDOWLOG_LIMIT_DEFAULT)


class ChunkLimitError(Exception):
    """A chunk past a bound (raised inside the package; readers raise DecompressionLimitError)."""


@dataclass(frozen=True)
class DecompressionLimits:
    """How much one read of a log may decompress.

    Attributes:
        chunk_bytes: largest decompressed size of one chunk (the claim in its header, and what
            its stream may decode to); also bounds any one record read into memory.
        log_bytes: most bytes all chunks of one pass over a log may decompress to.
        ratio: most bytes decompressed per byte of the file, past the first ``chunk_bytes``
            (so a small file may always hold one full chunk).
    """

    chunk_bytes: int = 32 * MiB
    log_bytes: int = 16 * GiB
    ratio: float = 100.0

    def __post_init__(self) -> None:
        if self.chunk_bytes < 1 or self.log_bytes < 1 or not self.ratio > 0:
            raise ValueError(f"decompression limits must be positive: {self}")

    def log_budget(self, file_size: int) -> int:
        """Bytes a pass over a file of ``file_size`` bytes may decompress in all."""
        by_ratio = int(min(self.ratio * file_size, float(self.log_bytes)))
        return min(self.log_bytes, max(self.chunk_bytes, by_ratio))

    @property
    def record_bytes(self) -> int:
        """Largest record body read into memory: a full chunk compressed at worst (zstd and lz4
        grow incompressible data by well under 1 %), plus its header."""
        return self.chunk_bytes + self.chunk_bytes // 64 + 64 * 1024

    @property
    def zstd_window_bytes(self) -> int:
        """Largest zstd window a frame may ask for: zstd's own default bound (128 MiB), or the
        power of two at or above a chunk if larger. The decoder touches no more of its window
        than it writes out, so this bounds address space; the claim bounds what is resident."""
        return max(ZSTD_WINDOW, 1 << (self.chunk_bytes - 1).bit_length())


DEFAULT_LIMITS: Final = DecompressionLimits()


class DecompressionBudget:
    """What one pass over a file has left to decompress."""

    def __init__(self, limits: DecompressionLimits, file_size: int) -> None:
        self.limits = limits
        self.total = limits.log_budget(file_size)
        self.claimed = 0

    def claim(self, size: int) -> None:
        """Take ``size`` bytes for one chunk; ChunkLimitError if a bound would be passed."""
        if size > self.limits.chunk_bytes:
            raise ChunkLimitError(
                f"claims {size} bytes decompressed, over the {self.limits.chunk_bytes}-byte "
                "bound of one chunk (a decompression bomb, or chunks larger than this reader "
                "accepts)"
            )
        if self.claimed + size > self.total:
            raise ChunkLimitError(
                f"would take the log past {self.total} bytes decompressed in all (after "
                f"{self.claimed}; bound: min({self.limits.log_bytes} bytes, "
                f"{self.limits.ratio:g} x the file's size, at least one chunk))"
            )
        self.claimed += size
