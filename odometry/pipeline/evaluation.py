"""Accuracy of each method's trajectory against ground truth, with ``shared.metrics`` only.

Per method: mean RTE (m) and RAE (degrees) of the relative motion between consecutive radar
frames, ATE (m, after a rigid alignment) and drift per 100 m (first pose aligned). Ground truth
is a simulator ``.gt.npz`` (body poses at IMU rate) or a TUM file, interpolated at the radar
timestamps.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from odometry.pipeline.errors import OdometryInputError
from odometry.pipeline.run import OdometryResult
from odometry.pipeline.tum import read_tum
from shared.errors import VISCError
from shared.geometry import interpolate_poses, quat_to_rot, se3
from shared.metrics import ate, drift_per_100m, path_length, relative_pose_errors

METHOD_ORDER = ("imu", "vio", "odometer", "fused")


@dataclass(frozen=True)
class MethodMetrics:
    """Errors of one method over one log."""

    rte_m: float
    rae_deg: float
    ate_m: float
    drift_pct: float
    pairs: int
    path_m: float

    def to_dict(self) -> dict[str, float | int]:
        """Plain JSON-ready fields."""
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def load_ground_truth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns, T_world_body)`` from a ``.gt.npz`` (simulator) or a TUM file.

    Raises:
        OdometryInputError: the file is missing or unreadable.
    """
    if not path.is_file():
        raise OdometryInputError(f"{path}: no such ground-truth file")
    if path.name.endswith(".npz"):
        from shared.truth import load_truth  # only evaluation reads simulator truth

        try:
            truth = load_truth(path)
        except VISCError as err:
            raise OdometryInputError(str(err)) from err
        T = se3(quat_to_rot(truth["body_quaternion"]), truth["body_position"])
        return np.asarray(truth["body_t_ns"], np.int64), T
    return read_tum(path)


def evaluate(
    result: OdometryResult,
    gt_t_ns: np.ndarray,
    gt_T: np.ndarray,
    window_ns: tuple[int, int] | None = None,
) -> dict[str, MethodMetrics]:
    """Metrics of every trajectory in ``result`` at the radar frames the truth covers (and,
    with ``window_ns``, only those inside it: ATE and drift are then of that stretch alone)."""
    inside = (result.t_ns >= gt_t_ns[0]) & (result.t_ns <= gt_t_ns[-1])
    if window_ns is not None:
        inside &= (result.t_ns >= window_ns[0]) & (result.t_ns <= window_ns[1])
    if inside.sum() < 3:
        raise OdometryInputError("ground truth covers fewer than 3 of the result's radar frames")
    t = result.t_ns[inside]
    gt = interpolate_poses(gt_t_ns, gt_T, t)
    out = {}
    names = [m for m in METHOD_ORDER if m in result.trajectories]
    names += [m for m in result.trajectories if m not in names]
    for name in names:
        est = result.trajectories[name][inside]
        rel = relative_pose_errors(gt, est)
        out[name] = MethodMetrics(
            rte_m=float(np.mean(rel.rte_m)),
            rae_deg=float(np.mean(rel.rae_deg)),
            ate_m=ate(est[:, :3, 3], gt[:, :3, 3]),
            drift_pct=drift_per_100m(est, gt),
            pairs=len(rel.rte_m),
            path_m=path_length(gt[:, :3, 3]),
        )
    return out
