"""Radar Doppler against the IMU on a real radar-inertial bag:
``python bench/bench_radar_inertial.py BAG --calib YAML [--json]``.

Made for christopherdoer/rio's ``demo_datasets/ekf_rio/ti_mmwave_rospkg_demo.bag`` (TI
IWR6843AOP point clouds with Doppler, ADIS16448 IMU, 40 s hand-held, no ground truth) and its
``calib_ti_mmwave_rospkg_dataset.yaml`` (topics, body->radar extrinsics, trigger topic). BAG may
also be a log already imported with ``visc log import``.

1. ``visc log import``'s library converts the bag (radar scans stamped by their trigger).
2. Each scan's radar ego-velocity comes from ``ego_velocity.estimate_ego_velocity`` (its
   defaults), turned into the body (IMU) frame with the extrinsics and the gyro's lever-arm term:
   ``v_body = R_br v_radar - w x t_br``.
3. The IMU is integrated once over the log (gtsam preintegration, ``odometry.vio.imu``) from the
   standstill that opens it: attitude from the standstill's mean specific force, gravity its
   magnitude, gyro bias its mean rate, velocity zero. That fixes the integration constant; the
   accelerometer bias is what is left, and it is handled two ways:

   (a1) velocity *changes* over windows of W s, world frame: ``dv_radar = R_j v_j - R_i v_i``
        against the IMU's ``dv``; a bias b costs only ``b W``. No fit.
   (a2) velocities in the radar frame after fitting, per window of W s, an initial velocity and
        a constant world-frame acceleration error (accelerometer bias plus the gravity that a
        slowly drifting tilt leaks): 6 parameters per window, 20-80 scans each.

   Both are given over all scans and over the moving ones (radar speed >= 0.2 m/s; the TI
   radar reads exactly zero Doppler at standstill, a third of this log). The radar's time
   offset is searched (a1's RMS at W = 1 s over shifts of the radar stamps, +-100 ms), and the
   body->radar rotation that best explains the IMU's velocity changes is fitted, to check the
   published extrinsics. Every figure is given for the published extrinsics and for the cloud's
   frame turned ``--radar-yaw-deg`` about its z axis first.
4. (b) Radar-inertial dead reckoning: gyro attitude x radar body velocity, integrated. With no
   ground truth the figures are the end-to-start distance against the path length, beside the
   IMU-only dead reckoning from the same start. (The README does not say the loop closes.)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ego_velocity import estimate_ego_velocity  # noqa: E402
from odometry.vio.imu import ImuStream, gravity_aligned_rotation, preintegration_params  # noqa: E402
from odometry.vio.params import ImuNoise  # noqa: E402
from shared.geometry import so3_log  # noqa: E402
from shared.logs import read_log  # noqa: E402
from shared.logs.importers import ImportOptions, import_log, read_calibration  # noqa: E402
from shared.logs.importers.calibration import load_yaml  # noqa: E402


def load(
    source: Path, calib: Path, trigger: str | None, approaching: bool, latency_s: float
) -> tuple[Any, float]:
    """The log (imported first when ``source`` is a bag) and the import's wall seconds."""
    if source.suffix == ".mcap":
        return read_log(source), 0.0
    trigger = trigger or load_yaml(calib, 1 << 20).get("topic_radar_trigger")
    out = Path(tempfile.mkdtemp(prefix="bench-rio-")) / "rio.mcap"
    t0 = time.perf_counter()
    options = ImportOptions(
        calibration=calib,
        radar_trigger=trigger,
        radar_min_latency_s=latency_s,
        doppler_sign=-1.0 if approaching else 1.0,
    )
    report = import_log(source, out, options)
    wall = time.perf_counter() - t0
    print(json.dumps(report.to_json()), file=sys.stderr)
    return read_log(out), wall


def strapdown(stream: ImuStream, t0: int, still_s: float) -> dict[str, np.ndarray]:
    """IMU-only attitude, velocity and position at every IMU cut from ``t0`` (standstill)."""
    acc, gyr = stream.window(t0, t0 + int(still_s * 1e9))
    g = float(np.linalg.norm(acc.mean(axis=0)))
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), gyr.mean(axis=0))
    R0 = gravity_aligned_rotation(acc.mean(axis=0))
    params = preintegration_params(ImuNoise(gravity=g))
    dt, a, w = stream.pieces(t0, stream.end_ns)
    pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
    n = len(dt)
    R, v, p = np.empty((n + 1, 3, 3)), np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
    J = np.zeros((n + 1, 3, 3))  # d v_world / d accel bias (body): -sum R dt
    R[0] = R0
    gw = np.array([0.0, 0.0, -g])
    T = 0.0
    for k in range(n):
        pim.integrateMeasurement(a[k], w[k], dt[k])
        T += dt[k]
        R[k + 1] = R0 @ pim.deltaRij().matrix()
        v[k + 1] = R0 @ pim.deltaVij() + gw * T
        p[k + 1] = R0 @ pim.deltaPij() + 0.5 * gw * T * T
        J[k + 1] = J[k] - R[k] * dt[k]
    t = t0 + np.concatenate([[0], np.cumsum(dt * 1e9)]).astype(np.int64)
    omega = np.stack([np.interp(t, stream.t_ns, stream.gyro[:, i]) for i in range(3)], -1)
    return {"t": t, "R": R, "v": v, "p": p, "J": J, "omega": omega - gyr.mean(axis=0), "g": g}


def at(sd: dict[str, np.ndarray], key: str, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of a strapdown quantity (nearest sample for rotations)."""
    x = sd[key]
    if key == "R":
        return x[np.clip(np.searchsorted(sd["t"], t), 0, len(x) - 1)]
    flat = x.reshape(len(x), -1)
    cols = [np.interp(t, sd["t"], flat[:, i]) for i in range(flat.shape[1])]
    return np.stack(cols, -1).reshape((len(t), *x.shape[1:]))


def radar_velocities(log: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scan times, radar-frame ego velocities (NaN where no estimate) and inlier counts."""
    t = np.array([f.t_ns for f in log.radar], np.int64)
    v = np.full((len(t), 3), np.nan)
    inliers = np.zeros(len(t), int)
    for i, frame in enumerate(log.radar):
        est = estimate_ego_velocity(frame.points)
        if est is not None:
            v[i], inliers[i] = est.v_radar, int(est.inliers.sum())
    return t, v, inliers


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(x * x, axis=-1)))) if len(x) else float("nan")


def rot_z(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Comparison:
    """Radar ego-velocities beside the strapdown IMU, for one body->radar rotation."""

    def __init__(
        self,
        sd: dict[str, np.ndarray],
        t: np.ndarray,
        v_radar: np.ndarray,
        R_br: np.ndarray,
        l_br: np.ndarray,
    ) -> None:
        self.sd, self.t, self.v_radar, self.R_br, self.l_br = sd, t, v_radar, R_br, l_br

    def world(self, shift_ns: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(attitudes, radar velocity, IMU velocity) in the world frame at the scans."""
        t = self.t + shift_ns
        v_b = self.v_radar @ self.R_br.T - np.cross(at(self.sd, "omega", t), self.l_br)
        R = at(self.sd, "R", t)
        return R, np.einsum("nij,nj->ni", R, v_b), at(self.sd, "v", t)

    def moving(self, min_speed: float = 0.2) -> np.ndarray:
        """(N,) True for scans whose radar speed is at least ``min_speed`` m/s."""
        return np.linalg.norm(self.v_radar, axis=1) >= min_speed

    def dv(
        self, W: float, shift_ns: int = 0, moving_only: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """(a1) velocity changes over W s: (radar, IMU), world frame; ``moving_only`` keeps the
        pairs moving at both ends."""
        _, v_r, v_i = self.world(shift_ns)
        j = np.searchsorted(self.t, self.t + int(W * 1e9))
        i, j = np.flatnonzero(j < len(self.t)), j[j < len(self.t)]
        if moving_only:
            keep = self.moving()[i] & self.moving()[j]
            i, j = i[keep], j[keep]
        return v_r[j] - v_r[i], v_i[j] - v_i[i]

    def windowed(self, W: float, moving_only: bool = False) -> np.ndarray:
        """(a2) radar-frame residuals after fitting, per W-s window, an initial velocity and a
        constant world-frame acceleration error (accelerometer bias and the gravity that a
        slowly drifting tilt leaks), 6 parameters per window."""
        R, v_r, v_i = self.world()
        tt = (self.t - self.t[0]) * 1e-9
        out = []
        for a in np.arange(0.0, tt[-1], W):
            m = (tt >= a) & (tt < a + W)
            if m.sum() < 10:
                continue
            d = v_r[m] - v_i[m]
            X = np.stack([np.ones(m.sum()), tt[m] - a], 1)
            coef, *_ = np.linalg.lstsq(X, d, rcond=None)
            e_world = d - X @ coef
            e = np.einsum("nji,nj->ni", R[m], e_world) @ self.R_br
            out.append(e[self.moving()[m]] if moving_only else e)
        return np.concatenate(out)

    def fitted_rotation(self, W: float) -> np.ndarray:
        """The body->radar rotation that best explains the IMU's velocity changes (least
        squares on the 9 entries of R_br, projected onto SO(3); lever arm neglected)."""
        t = self.t
        R, v_i = at(self.sd, "R", t), at(self.sd, "v", t)
        j = np.searchsorted(t, t + int(W * 1e9))
        i, j = np.flatnonzero(j < len(t)), j[j < len(t)]
        A = np.concatenate(
            [
                np.kron(self.v_radar[b][None], R[b]) - np.kron(self.v_radar[a][None], R[a])
                for a, b in zip(i, j, strict=True)
            ]
        )
        m, *_ = np.linalg.lstsq(A, (v_i[j] - v_i[i]).reshape(-1), rcond=None)
        U, _, Vt = np.linalg.svd(m.reshape(3, 3, order="F"))
        return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt

    def dead_reckoning(self) -> dict[str, Any]:
        """(b) gyro attitude x radar body velocity, integrated on the IMU grid."""
        t, sd = self.t, self.sd
        v_b = self.v_radar @ self.R_br.T - np.cross(at(sd, "omega", t), self.l_br)
        grid = sd["t"][(sd["t"] >= t[0]) & (sd["t"] <= t[-1])]
        vb_grid = np.stack([np.interp(grid, t, v_b[:, i]) for i in range(3)], -1)
        vw = np.einsum("nij,nj->ni", at(sd, "R", grid), vb_grid)
        steps = 0.5 * (vw[1:] + vw[:-1]) * (np.diff(grid) * 1e-9)[:, None]
        pos = np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
        path = float(np.linalg.norm(steps, axis=1).sum())
        end = float(np.linalg.norm(pos[-1]))
        p_imu = at(sd, "p", grid)
        return {
            "duration_s": round(float((grid[-1] - grid[0]) * 1e-9), 2),
            "path_m": round(path, 3),
            "end_to_start_m": round(end, 3),
            "end_to_start_pct_of_path": round(100 * end / max(path, 1e-9), 2),
            "end_xyz_m": pos[-1].round(3).tolist(),
            "end_horizontal_m": round(float(np.linalg.norm(pos[-1][:2])), 3),
            "max_distance_from_start_m": round(float(np.linalg.norm(pos, axis=1).max()), 3),
            "imu_only_end_to_start_m": round(float(np.linalg.norm(p_imu[-1] - p_imu[0])), 3),
        }


def figures(c: Comparison, windows: list[float], fit_windows: list[float]) -> dict[str, Any]:
    """(a1), (a2), the time-offset search and (b) for one extrinsic."""
    a1 = {}
    for W, moving in [(W, m) for m in (False, True) for W in windows]:
        d_r, d_i = c.dv(W, moving_only=moving)
        err = d_r - d_i
        a1[f"{W:g}s" + (" moving" if moving else "")] = {
            "pairs": len(err),
            "rms_m_s": round(rms(err), 4),
            "median_m_s": round(float(np.median(np.linalg.norm(err, axis=1))), 4),
            "rms_dv_radar_m_s": round(rms(d_r), 4),
            "rms_dv_imu_m_s": round(rms(d_i), 4),
        }
    a2 = {}
    for W, moving in [(W, m) for m in (False, True) for W in fit_windows]:
        e = c.windowed(W, moving)
        a2[f"{W:g}s" + (" moving" if moving else "")] = {
            "scans": len(e),
            "rms_m_s": round(rms(e), 4),
            "per_axis_rms_radar_frame_m_s": np.sqrt((e**2).mean(axis=0)).round(4).tolist(),
            "median_m_s": round(float(np.median(np.linalg.norm(e, axis=1))), 4),
        }
    shifts = np.arange(-100, 101, 5) * 1_000_000
    scores = [rms(np.subtract(*c.dv(1.0, int(s)))) for s in shifts]
    return {
        "a1_dv_residual": a1,
        "a2_windowed_residual": a2,
        "time_shift_search_ms": {
            "best_ms": float(shifts[int(np.argmin(scores))] / 1e6),
            "rms_1s_at_best_m_s": round(float(min(scores)), 4),
            "rms_1s_at_0_m_s": round(float(scores[len(shifts) // 2]), 4),
        },
        "b_dead_reckoning": c.dead_reckoning(),
    }


def evaluate(
    log: Any, still_s: float, windows: list[float], fit_windows: list[float], yaw_deg: float
) -> dict[str, Any]:
    T_br = next(tf.T for tf in log.static_transforms if tf.child == "radar")
    R_br, l_br = T_br[:3, :3], T_br[:3, 3]
    stream = ImuStream(log.imu)
    t_scan, v_radar, inliers = radar_velocities(log)
    sd = strapdown(stream, stream.start_ns, still_s)
    ok = np.isfinite(v_radar).all(axis=1) & (t_scan > sd["t"][0]) & (t_scan < sd["t"][-1])
    speed = np.linalg.norm(v_radar[ok], axis=1)
    doppler = np.concatenate([np.abs(f.v_r) for f in log.radar])
    out: dict[str, Any] = {
        "scans": len(t_scan),
        "scans_with_estimate": int(ok.sum()),
        "median_inliers": float(np.median(inliers[ok])),
        "imu_hz": round(1e9 / stream.period_ns, 1),
        "gravity_m_s2": round(float(sd["g"]), 4),
        "radar_speed_p50_p90_max_m_s": np.percentile(speed, [50, 90, 100]).round(3).tolist(),
        "scans_moving_0.2m_s": int((speed >= 0.2).sum()),
        "doppler_max_abs_m_s": round(float(doppler.max()), 4),
        "doppler_share_at_max": round(float(np.mean(doppler > doppler.max() - 1e-3)), 4),
    }
    published = Comparison(sd, t_scan[ok], v_radar[ok], R_br, l_br)
    R_fit = published.fitted_rotation(0.5)
    angle = np.degrees(np.linalg.norm(so3_log(R_br.T @ R_fit)))
    axis = so3_log(R_br.T @ R_fit) / max(np.radians(angle), 1e-12)
    out["fitted_rotation_vs_published"] = {
        "angle_deg": round(float(angle), 2),
        "axis_radar_frame": axis.round(3).tolist(),
    }
    out["published_extrinsics"] = figures(published, windows, fit_windows)
    corrected = Comparison(sd, t_scan[ok], v_radar[ok], R_br @ rot_z(yaw_deg), l_br)
    out[f"radar_frame_rotated_{yaw_deg:g}deg_about_z"] = figures(corrected, windows, fit_windows)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="the .bag (or an imported .mcap)")
    parser.add_argument("--calib", type=Path, required=True, help="rio calibration YAML")
    parser.add_argument("--trigger", help="radar trigger topic (default: the YAML's)")
    parser.add_argument("--still-s", type=float, default=3.0, help="opening standstill, s")
    parser.add_argument("--windows", type=float, nargs="+", default=[0.5, 1.0, 2.0])
    parser.add_argument("--fit-windows", type=float, nargs="+", default=[2.0, 4.0, 8.0])
    parser.add_argument(
        "--radar-yaw-deg",
        type=float,
        default=90.0,
        help="second figure set: the cloud's frame rotated about its z before the extrinsics "
        "(90: TI's native axes, y boresight, against the driver's x-forward cloud)",
    )
    parser.add_argument(
        "--doppler-approaching", action="store_true", help="negate the source's Doppler"
    )
    parser.add_argument(
        "--radar-min-latency",
        type=float,
        default=0.0,
        metavar="S",
        help="least trigger-to-arrival time of a scan (visc log import --radar-min-latency)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    read_calibration(args.calib, 1 << 20)  # refuse a file with no calibration before the work
    log, import_s = load(
        args.source, args.calib, args.trigger, args.doppler_approaching, args.radar_min_latency
    )
    t0 = time.perf_counter()
    result: dict[str, Any] = {"radar_min_latency_s": args.radar_min_latency}
    result |= evaluate(log, args.still_s, args.windows, args.fit_windows, args.radar_yaw_deg)
    result["import_wall_s"] = round(import_s, 2)
    result["evaluate_wall_s"] = round(time.perf_counter() - t0, 2)
    result["source"] = str(args.source)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
