"""Top-down trajectory plots (ground truth, VIO, fused) as PNG, drawn with OpenCV.

Every estimate is put in the truth's frame by its first pose (start aligned: the plot shows the
drift as it grows, not an alignment that spreads it), and both axes share one scale.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.geometry import se3_inv

_COLOURS = {
    "ground truth": (0, 0, 0),
    "vio": (200, 80, 0),
    "vio (no Doppler)": (200, 170, 0),
    "fused": (0, 0, 220),
    "odometer": (0, 150, 0),
    "imu": (150, 150, 150),
}
_SIZE, _MARGIN = 900, 70


def align_start(gt_T: np.ndarray, est_T: np.ndarray) -> np.ndarray:
    """``est_T`` (N, 4, 4) moved rigidly so that its first pose is ``gt_T[0]``."""
    return np.einsum("ij,njk->nik", gt_T[0] @ se3_inv(est_T[0]), est_T)


def plot_trajectories(
    path: Path, title: str, gt_T: np.ndarray, tracks: dict[str, np.ndarray]
) -> Path:
    """Write a top-down (x, y) PNG of ``gt_T`` and each estimate in ``tracks`` (name → (N, 4, 4)
    poses at the same times), estimates start-aligned to the truth; equal axes, a scale bar."""
    import cv2

    lines = {"ground truth": gt_T[:, :3, 3]}
    lines.update({name: align_start(gt_T, T)[:, :3, 3] for name, T in tracks.items()})
    pts = np.concatenate([p[:, :2] for p in lines.values()])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = max(float((hi - lo).max()), 1e-6)
    scale = (_SIZE - 2 * _MARGIN) / span
    centre = (lo + hi) / 2
    img = np.full((_SIZE, _SIZE, 3), 255, np.uint8)

    def px(xy: np.ndarray) -> np.ndarray:
        u = _SIZE / 2 + (xy[:, 0] - centre[0]) * scale
        v = _SIZE / 2 - (xy[:, 1] - centre[1]) * scale
        return np.round(np.stack([u, v], -1)).astype(np.int32)

    for name, xyz in lines.items():
        colour = _COLOURS.get(name, (120, 0, 120))
        cv2.polylines(img, [px(xyz[:, :2])], False, colour, 3 if name == "ground truth" else 2)
    start = px(lines["ground truth"][:1, :2])[0]
    cv2.circle(img, (int(start[0]), int(start[1])), 7, (0, 0, 0), 2)
    for i, name in enumerate(lines):
        y = 30 + 25 * i
        cv2.line(img, (20, y), (60, y), _COLOURS.get(name, (120, 0, 120)), 3)
        cv2.putText(img, name, (70, y + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1)
    cv2.putText(img, title, (20, _SIZE - 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1)
    decade = float(10 ** np.floor(np.log10(0.25 * span)))
    metre = max(m * decade for m in (1, 2, 5) if m * decade <= 0.25 * span)
    bar = round(metre * scale)
    x0, y0 = _SIZE - 60 - bar, _SIZE - 30
    cv2.line(img, (x0, y0), (x0 + bar, y0), (0, 0, 0), 2)
    label = f"{metre:g} m (start o, axes equal, start-aligned)"
    cv2.putText(img, label, (x0 - 230, y0 - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return path
