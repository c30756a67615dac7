"""Self-supervised targets: the VIO's keyframe trajectory of each training log (no ground truth).

Running the VIO costs about a minute per minute of log, so each log's keyframes are cached
beside the checkpoint (``targets/<sha256 of the log>.npz``) and reused on the next run.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from odometry.odometer.inputs import Segments, build_segments
from odometry.odometer.model import OdometerConfig
from shared.files import atomic_writer
from shared.logs import DriveLog, read_log


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def vio_targets(
    log: DriveLog, cache_dir: Path | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t_ns (K,), T_world_body (K, 4, 4), trainable (K - 1,))`` from the log's own VIO.

    Segments that touch a degraded interval (blind camera, IMU gap) are not trainable.
    """
    from odometry.pipeline import run_odometry  # the pipeline imports this package too

    cache = None
    if cache_dir is not None:
        cache = cache_dir / f"{_digest(Path(log.path))}.npz"
        if cache.is_file():
            with np.load(cache) as data:
                return data["t_ns"], data["T"], data["valid"]
    vio = run_odometry(log).vio
    bad = vio.degraded_mask(vio.t_ns) | vio.degraded_mask(vio.t_ns, "imu_gap")
    valid = ~(bad[:-1] | bad[1:])
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        with atomic_writer(cache) as f:  # a torn cache file would fail every later run
            np.savez(f, t_ns=vio.t_ns, T=vio.T_world_body, valid=valid)
    return vio.t_ns, vio.T_world_body, valid


def log_segments(path: Path, config: OdometerConfig, cache_dir: Path | None = None) -> Segments:
    """Training windows of one log with VIO targets."""
    log = read_log(path)
    t_ns, T, valid = vio_targets(log, cache_dir)
    return build_segments(log.imu, t_ns, T, config, valid, str(path))
