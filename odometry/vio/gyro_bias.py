"""The gyro bias from visual rotations (the second step of a VINS-style start).

Between consecutive frames the camera gives the body rotation ``R_bk_bk+1`` (through the
camera–IMU rotation) and the gyro gives ``ΔR(b_g) = Π Exp((ω − b_g) dt)``. The bias that makes
them agree minimises ``Σ |Log(ΔR(b_g)ᵀ R_bk_bk+1)|²``, solved by Gauss–Newton from zero (the
residual is nearly linear in ``b_g``; two or three steps converge).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import gtsam
import numpy as np

from odometry.vio.imu import ImuStream
from odometry.vio.records import FeatureFrame

_STEP = 1e-4  # rad/s, numeric-derivative step
_ITERATIONS = 3


def gyro_bias_from_rotations(
    stream: ImuStream,
    frames: Sequence[FeatureFrame],
    R_c0_ck: np.ndarray,
    R_body_camera: np.ndarray,
) -> tuple[np.ndarray, float]:
    """(bias (3,) rad/s, RMS rotation residual rad per interval after the fit)."""
    pieces = [stream.pieces(a.t_ns, b.t_ns) for a, b in itertools.pairwise(frames)]
    rel = [
        R_body_camera @ R_c0_ck[k].T @ R_c0_ck[k + 1] @ R_body_camera.T
        for k in range(len(frames) - 1)
    ]

    def residual(bias: np.ndarray) -> np.ndarray:
        out = []
        for (dt, _, gyr), R_vis in zip(pieces, rel, strict=True):
            R = gtsam.Rot3()
            for k in range(len(dt)):
                R = R.compose(gtsam.Rot3.Expmap((gyr[k] - bias) * dt[k]))
            out.append(gtsam.Rot3.Logmap(R.between(gtsam.Rot3(R_vis))))
        return np.concatenate(out)

    bias = np.zeros(3)
    r = residual(bias)
    for _ in range(_ITERATIONS):
        J = np.column_stack([(residual(bias + _STEP * e) - r) / _STEP for e in np.eye(3)])
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        bias = bias + step
        r = residual(bias)
    rms = float(np.sqrt(np.mean(np.sum(r.reshape(-1, 3) ** 2, axis=1))))
    return bias, rms
