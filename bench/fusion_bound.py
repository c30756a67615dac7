"""How far below the VIO can *any* fusion of the VIO with the learned odometer get?

``python bench/fusion_bound.py LOG.mcap... --odometer DIR [--without-doppler] [--json]``

Stage (b) of the labeler fuses the VIO's keyframe increments with the learned odometer's; with
the random-walk error model (the default) every fused increment is a per-axis weighted mean of
the two. This script runs the VIO and the odometer once per log and then measures, against the
ground truth (``LOG.gt.npz`` beside the log), the RTE per radar-frame pair of:

* ``vio``, ``odometer`` (the network's increments summed) and ``fused`` (the labeler's own
  stage (b), exactly as ``visc eval odometry`` runs it);
* ``fused_min_share_X`` (with ``--min-shares``): stage (b) with
  ``labeler.odometry.fusion_min_share`` = X instead of the configured value;
* ``oracle_blend``: the best *constant* weight of the network's increments for this log
  (0–0.5 in steps of 0.02, picked on the ground truth);
* ``oracle_model``: the labeler's own per-step weights ``W / (W + s Γ)`` with the scale ``s``
  of the network's covariance picked on the ground truth (a log-spaced grid);
* ``bound``: the optimum for two independent unbiased errors, ``σ_n / √(σ_v² + σ_n²)`` with
  ``σ`` the RMS per-frame error of each (ratio to the VIO).

The oracles use the ground truth of the very log they score, which no labeler can do: they are
lower bounds on what stage (b) could reach with perfectly tuned noise models, not methods.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

SCALES = np.logspace(-3, 3, 25)
BLENDS = np.linspace(0.0, 0.5, 26)


def _rte(t_ns: np.ndarray, gt: np.ndarray, key_t: np.ndarray, key_T: np.ndarray,
         positions: np.ndarray) -> float:  # fmt: skip
    """Mean RTE (m) at the radar frames of a keyframe track with these positions."""
    from shared.geometry import interpolate_poses
    from shared.metrics import relative_pose_errors

    T = key_T.copy()
    T[:, :3, 3] = positions
    est = interpolate_poses(key_t, T, t_ns)
    return float(np.mean(relative_pose_errors(gt, est).rte_m))


def _track(start: np.ndarray, steps: np.ndarray) -> np.ndarray:
    return start + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def bound_log(
    path: Path, odometer: Any, without_doppler: bool, min_shares: tuple[float, ...] = ()
) -> dict[str, Any]:
    """Every row of the module docstring for one log."""
    from labeler.settings import LabelerSettings
    from odometry.pipeline import run_odometry
    from odometry.pipeline.evaluation import load_ground_truth
    from odometry.pipeline.run import fuse_with_odometer, vio_step_variances
    from shared.config import load_settings
    from shared.geometry import interpolate_poses
    from shared.logs import read_log

    log = read_log(path)
    settings = load_settings(LabelerSettings).labeler.odometry
    if without_doppler:
        settings = settings.model_copy(update={"use_doppler": False})
    result = run_odometry(log, settings)
    vio = result.vio
    gt_t, gt_T = load_ground_truth(path.with_name(path.name.removesuffix(".mcap") + ".gt.npz"))
    inside = (result.t_ns >= gt_t[0]) & (result.t_ns <= gt_t[-1])
    t_ns = result.t_ns[inside]
    gt = interpolate_poses(gt_t, gt_T, t_ns)
    key_gt = interpolate_poses(gt_t, gt_T, vio.t_ns)
    # the truth in the VIO's world frame (its origin and yaw are its first keyframe's), so
    # that per-step increments compare; the RTE rows need no alignment (relative poses)
    align = vio.T_world_body[0] @ np.linalg.inv(key_gt[0])
    key_gt = np.einsum("ij,kjl->kil", align, key_gt)[:, :3, 3]

    def rte(positions: np.ndarray) -> float:
        return _rte(t_ns, gt, vio.t_ns, vio.T_world_body, positions)

    out = odometer.predict(log.imu, vio.t_ns, vio.T_world_body)
    usable = out.usable
    dv = np.diff(vio.positions, axis=0)
    dn = np.where(usable[:, None], out.translation, dv)  # unusable steps: the VIO's
    dg = np.diff(key_gt, axis=0)
    velocities = () if without_doppler else result_velocities(log, settings)
    step_var = vio_step_variances(vio, velocities, settings)
    fused, _ = fuse_with_odometer(log, vio, odometer, step_var, settings, settings.fusion_errors)

    rows: dict[str, float] = {
        "vio": rte(vio.positions),
        "odometer": rte(_track(vio.positions[0], dn)),
        "fused": rte(fused["fused"]),
    }
    for share in min_shares:
        variant = settings.model_copy(update={"fusion_min_share": share})
        other, _ = fuse_with_odometer(log, vio, odometer, step_var, variant, variant.fusion_errors)
        rows[f"fused_min_share_{share:g}"] = rte(other["fused"])
    blends = {float(w): rte(_track(vio.positions[0], (1 - w) * dv + w * dn)) for w in BLENDS}
    w_best = min(blends, key=blends.__getitem__)
    rows["oracle_blend"] = blends[w_best]
    gamma = np.einsum("kii->ki", out.covariance)
    curve = {}
    for s in SCALES:
        weight = np.where(usable[:, None], step_var / (step_var + s * gamma), 0.0)
        curve[float(s)] = rte(_track(vio.positions[0], (1 - weight) * dv + weight * dn))
    s_best = min(curve, key=curve.__getitem__)
    rows["oracle_model"] = curve[s_best]
    ev, en = (dv - dg)[usable], (dn - dg)[usable]
    # RMS per keyframe step of each error, and how alike they are (the odometer learnt from
    # the VIO's own translations, so it inherits part of the VIO's error)
    sv, sn = np.sqrt(np.mean(np.sum(ev**2, 1))), np.sqrt(np.mean(np.sum(en**2, 1)))
    corr = float(np.sum(ev * en) / (np.linalg.norm(ev) * np.linalg.norm(en)))
    return {
        "log": str(path),
        "doppler": not without_doppler,
        "rte_m": {k: round(v, 6) for k, v in rows.items()},
        "ratio_to_vio": {k: round(v / rows["vio"], 4) for k, v in rows.items()},
        "keyframe_rms_m": {"vio": round(float(sv), 6), "odometer": round(float(sn), 6)},
        "error_correlation": round(corr, 3),
        "bound": round(float(sn / np.hypot(sv, sn)), 4),
        "oracle_blend_weight": w_best,
        "oracle_model_scale": round(s_best, 5),
        "model_scale_curve": {f"{k:.4g}": round(v, 6) for k, v in curve.items()},
    }


def result_velocities(log: Any, settings: Any) -> Any:
    """The radar Doppler ego-velocities the VIO used (for stage (b)'s step covariance)."""
    from odometry.pipeline.radar_inputs import radar_evidence

    radar = radar_evidence(log.radar, log.imu, log.calibration, settings.doppler_sigma_floor,
                           settings.doppler_elevation_sigma_floor)  # fmt: skip
    return radar.velocities


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", type=Path, nargs="+", help="drive logs with .gt.npz beside them")
    parser.add_argument("--odometer", type=Path, required=True, help="odometer checkpoint")
    parser.add_argument("--without-doppler", action="store_true", help="visual-inertial VIO only")
    parser.add_argument(
        "--min-shares",
        type=float,
        nargs="*",
        default=(),
        help="also stage (b) with these labeler.odometry.fusion_min_share values",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from odometry.odometer import load_odometer

    odometer = load_odometer(args.odometer)
    for path in args.logs:
        row = bound_log(path, odometer, args.without_doppler, tuple(args.min_shares))
        if args.json:
            print(json.dumps(row))
            continue
        r = row["ratio_to_vio"]
        print(f"{path.name} ({'Doppler' if row['doppler'] else 'no Doppler'}): VIO RTE "
              f"{row['rte_m']['vio']:.5f} m, odometer {row['rte_m']['odometer']:.5f} m; "
              f"ratio to VIO: fused {r['fused']:.3f}, oracle blend {r['oracle_blend']:.3f}, "
              f"oracle model {r['oracle_model']:.3f}, independent-error bound {row['bound']:.3f} "
              f"(error correlation {row['error_correlation']})", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
