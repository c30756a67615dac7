"""Radar frames to compare: simulated MCAP logs, real frame pairs, TJ4DRadSet binaries.

A :class:`FrameSet` holds frames of ``(x, y, z, v_r, intensity)`` points in the radar frame
(DESIGN §3: x forward, y left, z up, ``v_r`` + receding) and, per frame, the frame that follows it
where known (for frame-to-frame displacement). Every reader bounds what it reads
(:class:`FrameLimits`) before parsing: file sizes, file count, frames and points per frame.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shared.logs import LogError, read_log
from sim.realism.errors import RealismInputError, RealismNotFoundError

Cloud = NDArray[np.float32]
MiB = 1 << 20
TJ4D_COLUMNS = 8  # x, y, z, v_r, range, power, alpha, beta (float32)


@dataclass(frozen=True)
class FrameLimits:
    """Most a reader takes in: files, bytes per file and in all, frames in all, points per frame."""

    max_files: int = 2000
    max_file_bytes: int = 1024 * MiB
    max_total_bytes: int = 8192 * MiB
    max_frames: int = 20000
    max_points: int = 20000


@dataclass(frozen=True)
class FrameSet:
    """Radar frames of one source.

    Attributes:
        name: what the set is (its folder).
        frames: ``(N_k, 5)`` float32 clouds ``x, y, z, v_r, intensity``.
        successors: per frame, the next frame of the same sequence, or None.
        intensity: what the fifth column is: ``"rcs"`` (dB/dBsm) or ``"power"`` (dB).
    """

    name: str
    frames: tuple[Cloud, ...]
    successors: tuple[Cloud | None, ...]
    intensity: str = "rcs"

    def __post_init__(self) -> None:
        if len(self.frames) != len(self.successors):
            raise ValueError("frames and successors differ in length")


def _finite(cloud: NDArray[np.floating], limits: FrameLimits) -> Cloud:
    c = np.asarray(cloud, np.float32)[: limits.max_points, :5]
    return c[np.all(np.isfinite(c), axis=1)]


def from_sequences(
    name: str,
    sequences: Sequence[Sequence[NDArray[np.floating]]],
    intensity: str = "rcs",
    limits: FrameLimits = FrameLimits(),
) -> FrameSet:
    """A set of consecutive-frame sequences: each frame's successor is the next of its sequence."""
    frames: list[Cloud] = []
    successors: list[Cloud | None] = []
    for seq in sequences:
        clouds = [_finite(c, limits) for c in seq]
        frames += clouds
        successors += [*clouds[1:], None]
    k = limits.max_frames
    return FrameSet(name, tuple(frames[:k]), tuple(successors[:k]), intensity)


def from_pairs(
    name: str,
    pairs: Sequence[tuple[NDArray[np.floating], NDArray[np.floating]]],
    limits: FrameLimits = FrameLimits(),
) -> FrameSet:
    """A set of frame pairs (raflow-demo style): the first frames, each followed by its second."""
    pairs = pairs[: limits.max_frames]
    return FrameSet(
        name,
        tuple(_finite(a, limits) for a, _ in pairs),
        tuple(_finite(b, limits) for _, b in pairs),
    )


def _files(folder: Path, patterns: Sequence[str], limits: FrameLimits) -> list[Path]:
    if not folder.is_dir():
        raise RealismNotFoundError(f"{folder}: no such folder")
    files = sorted({p for pattern in patterns for p in folder.glob(pattern)})
    if not files:
        raise RealismNotFoundError(f"{folder}: no {' or '.join(patterns)} files")
    if len(files) > limits.max_files:
        raise RealismInputError(f"{folder}: {len(files)} files, more than {limits.max_files}")
    total = 0
    for f in files:
        size = f.stat().st_size
        if size > limits.max_file_bytes:
            raise RealismInputError(f"{f}: {size} bytes, more than {limits.max_file_bytes}")
        total += size
    if total > limits.max_total_bytes:
        raise RealismInputError(
            f"{folder}: {total} bytes in all, more than {limits.max_total_bytes}"
        )
    return files


def checked_files(
    folder: Path | str, pattern: str, limits: FrameLimits = FrameLimits()
) -> list[Path]:
    """The ``pattern`` files of ``folder``, sorted, after the count and size bounds."""
    return _files(Path(folder), [pattern], limits)


def read_mcap_frames(folder: Path | str, limits: FrameLimits = FrameLimits()) -> FrameSet:
    """The radar frames of every ``*.mcap`` under ``folder`` (``<vehicle>/`` folders and deeper).

    Each log is one sequence (consecutive frames follow each other). Read through
    :func:`shared.logs.read_log` (images not decoded), whose reader bounds decompression.
    """
    root = Path(folder)
    sequences = []
    for path in _files(root, ["**/*.mcap"], limits):
        try:
            log = read_log(path, load_images=False)
        except LogError as err:
            raise RealismInputError(f"{path}: cannot read the radar frames: {err}") from err
        sequences.append([f.points for f in log.radar])
    return from_sequences(str(root), sequences, "rcs", limits)


def _tj4d_sequences(files: list[Path]) -> list[list[Path]]:
    """Runs of files whose numeric stems follow each other (``070070.bin``, ``070071.bin``)."""
    runs: list[list[Path]] = []
    last: int | None = None
    for f in files:
        digits = re.fullmatch(r"\d+", f.stem)
        number = int(f.stem) if digits else None
        if runs and number is not None and last is not None and number == last + 1:
            runs[-1].append(f)
        else:
            runs.append([f])
        last = number
    return runs


def read_tj4d_frames(folder: Path | str, limits: FrameLimits = FrameLimits()) -> FrameSet:
    """TJ4DRadSet ``velodyne`` frames: float32 N×8 ``x, y, z, v_r, range, power, α, β``.

    The fifth column becomes ``power`` (so the set's intensity is ``"power"``, not RCS).
    """
    root = Path(folder)
    sequences = []
    for run in _tj4d_sequences(_files(root, ["*.bin"], limits)):
        frames = []
        for f in run:
            raw = np.fromfile(f, dtype="<f4")
            if raw.size % TJ4D_COLUMNS:
                raise RealismInputError(
                    f"{f}: {raw.size * 4} bytes is not a whole number of {TJ4D_COLUMNS}-float rows"
                )
            rows = raw.reshape(-1, TJ4D_COLUMNS)
            frames.append(rows[:, [0, 1, 2, 3, 5]])
        sequences.append(frames)
    return from_sequences(str(root), sequences, "power", limits)
