"""Pictures of a simulated log for the documentation: a camera frame with the radar points
projected into it, the same frame in smoke, and a radar bird's-eye view.

Made by ``visc sim --pictures DIR`` (see docs/simulator.md); reads only the log and its side file.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from shared.geometry import se3_inv, transform_points
from shared.logs import read_log
from shared.truth import DriveTruth, load_truth

U8 = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy


def _colour(v: NDArray[np.float64], limit: float) -> list[tuple[int, int, int]]:
    """BGR colours for radial velocities: blue approaching, grey still, red receding."""
    x = np.clip(v / limit, -1.0, 1.0)
    out = []
    for t in x:
        if t < 0:
            out.append((255, int(200 * (1 + t)), int(200 * (1 + t))))
        else:
            out.append((int(200 * (1 - t)), int(200 * (1 - t)), 255))
    return out


def overlay(image_bgr: U8, truth: DriveTruth, frame: int, camera_index: int) -> U8:
    """The camera image (BGR) with radar frame ``frame`` projected, coloured by v_r."""
    img = image_bgr.copy()
    pts = truth.radar(frame)["points"].astype(np.float64)
    T_cam_radar = se3_inv(truth["camera_pose"][camera_index]) @ truth["radar_pose"][frame]
    pc = transform_points(T_cam_radar, pts[:, :3])
    K = truth["camera_K"]
    front = pc[:, 2] > 0.5
    uv = (pc[front] @ K.T)[:, :2] / pc[front, 2:3]
    for (u, v), col, z in zip(uv, _colour(pts[front, 3], 8.0), pc[front, 2], strict=True):
        cv2.circle(img, (int(u), int(v)), max(2, int(8 - z / 8)), col, -1, cv2.LINE_AA)
    return img


def birds_eye(truth: DriveTruth, frame: int, size: int = 640, extent: float = 60.0) -> U8:
    """Top view of radar frame ``frame`` (radar frame, x forward = up), with ground-truth flow."""
    img = np.full((size, size, 3), 255, np.uint8)
    scale = size / extent
    origin = (size // 2, size - 20)

    def to_px(x: float, y: float) -> tuple[int, int]:
        return int(origin[0] - y * scale), int(origin[1] - x * scale)

    for r in range(10, int(extent) + 1, 10):
        cv2.circle(img, origin, int(r * scale), (225, 225, 225), 1, cv2.LINE_AA)
        cv2.putText(
            img,
            f"{r} m",
            (origin[0] + 4, origin[1] - int(r * scale) - 3),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (150, 150, 150),
            1,
            cv2.LINE_AA,
        )
    for sgn in (-1, 1):
        a = np.deg2rad(60)
        cv2.line(img, origin, to_px(extent * np.cos(a), sgn * extent * np.sin(a)), (200, 200, 200))
    data = truth.radar(frame)
    pts, flow, kind, dyn = data["points"], data["flow"], data["kind"], data["dynamic"]
    for k in range(len(pts)):
        p = to_px(float(pts[k, 0]), float(pts[k, 1]))
        if kind[k] == 0 and dyn[k]:
            q = to_px(float(pts[k, 0] + 5 * flow[k, 0]), float(pts[k, 1] + 5 * flow[k, 1]))
            cv2.arrowedLine(img, p, q, (40, 160, 40), 1, cv2.LINE_AA, tipLength=0.3)
    for k, col in enumerate(_colour(pts[:, 3].astype(np.float64), 8.0)):
        p = to_px(float(pts[k, 0]), float(pts[k, 1]))
        if kind[k] == 1:
            cv2.drawMarker(img, p, (0, 140, 255), cv2.MARKER_TILTED_CROSS, 8, 2)
        elif kind[k] == 2:
            cv2.drawMarker(img, p, (120, 120, 120), cv2.MARKER_SQUARE, 6, 1)
        else:
            cv2.circle(img, p, 3, col, -1, cv2.LINE_AA)
    cv2.drawMarker(img, origin, (0, 0, 0), cv2.MARKER_TRIANGLE_UP, 14, 2)
    legend = [
        "dot: v_r (blue approaching, red receding)",
        "green: true flow x5 (dynamic)",
        "orange x: multipath ghost",
        "grey square: clutter",
    ]
    cv2.rectangle(img, (4, 4), (300, 12 + 16 * len(legend)), (255, 255, 255), -1)
    for i, text in enumerate(legend):
        cv2.putText(
            img,
            text,
            (10, 20 + 16 * i),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (60, 60, 60),
            1,
            cv2.LINE_AA,
        )
    return img


def busiest_frame(truth: DriveTruth, after_s: float) -> int:
    """The radar frame after ``after_s`` seconds with the most dynamic points."""
    late = truth["radar_t_ns"] >= int(truth["start_ns"]) + after_s * 1e9
    dyn = np.add.reduceat(truth["radar_dynamic"].astype(int), truth["radar_offsets"][:-1])
    return int(np.argmax(np.where(late, dyn, -1)))


def write_pictures(
    mcap: Path, truth_path: Path, out_dir: Path, stem: str, frame: int | None = None
) -> list[Path]:
    """Overlay and bird's-eye PNGs of radar frame ``frame`` (default: the busiest after 3 s)."""
    truth = load_truth(truth_path)
    log = read_log(mcap)
    if frame is None:
        frame = busiest_frame(truth, 3.0)
    cam = int(np.argmin(np.abs(truth["camera_t_ns"] - truth["radar_t_ns"][frame])))
    image = log.images[cam].decode()
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{stem}_camera.png", out_dir / f"{stem}_radar_bev.png"]
    cv2.imwrite(str(paths[0]), overlay(image, truth, frame, cam))
    cv2.imwrite(str(paths[1]), birds_eye(truth, frame))
    return paths
