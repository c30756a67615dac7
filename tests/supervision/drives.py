"""Short simulated drives shared by the supervision and worker tests.

Built once per test session even under xdist (a lock file in the session's shared temp folder):
2.5 s of the indoor drone (moving from the start, people walking) and its truth trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from shared.geometry import quat_to_rot, se3
from shared.logs import DriveLog, ImageFrame
from shared.truth import load_truth
from sim import make_config, simulate_drive
from supervision import Trajectory
from tests.labeler.logs import rewritten_log
from tests.session_cache import built_once

SCENARIO, SECONDS, SEED = "campus-drone", 2.5, 4


@dataclass(frozen=True)
class Drive:
    """A simulated log, its truth file and the truth trajectory."""

    mcap: Path
    truth: Path

    def trajectory(self) -> Trajectory:
        gt = load_truth(self.truth)
        T = se3(quat_to_rot(gt["body_quaternion"]), gt["body_position"])
        return Trajectory(gt["body_t_ns"], T, source="truth")


def shared_drive(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Drive:
    """The drive (simulated on first use; other xdist workers of the session wait for it)."""

    def build(work: Path) -> None:
        config = make_config(
            scenario=SCENARIO, seconds=SECONDS, seed=SEED, depth={"enabled": False}
        )
        result = simulate_drive(config, work / "sim")
        (work / "paths").write_text(f"{result.mcap}\n{result.truth}\n")

    work = built_once(tmp_path_factory, worker_id, "supervision-drive", build)
    mcap, truth = (work / "paths").read_text().split()
    return Drive(Path(mcap), Path(truth))


def with_blinded_images(log: DriveLog, path: Path, first: int, last: int) -> Path:
    """The log with flat grey images (dense smoke) around radar frames ``first``..``last``."""
    assert log.camera_info is not None
    grey = np.full((log.camera_info.height, log.camera_info.width), 190, np.uint8)
    flat = cv2.imencode(".jpg", grey)[1].tobytes()
    t0, t1 = log.radar[first].t_ns - 30_000_000, log.radar[last].t_ns + 30_000_000

    def image(_: int, frame: ImageFrame) -> bytes:
        return flat if t0 <= frame.t_ns <= t1 else frame.data

    return rewritten_log(log, path, image=image)


def without_movers(log: DriveLog, truth: Path, path: Path) -> Path:
    """The log with the radar returns of moving objects removed (images kept)."""
    gt = load_truth(truth)
    return rewritten_log(log, path, points=lambda k, points: points[~gt.radar(k)["dynamic"]])
