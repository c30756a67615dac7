"""The qualitative figure: one frame pair from above, frame 1 warped by a prediction and by truth.

Two bird's-eye panels side by side (x forward is up, y left is left): frame 2's points in grey,
frame 1 warped by the model's flow (left panel) or by the true flow (right panel), moving points
(truth) ringed. Where the warped frame 1 lands on frame 2 the flow is right.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from trainer.evaluation.errors import FigureError
from trainer.evaluation.harness import EvalPair, Prediction

PANEL = 560  # pixels per panel side
GREY, RED, GREEN, WHITE, BLACK = (150, 150, 150), (40, 40, 220), (40, 170, 40), (255,) * 3, (0,) * 3


def busiest(pairs: Sequence[EvalPair]) -> int:
    """Index of the pair with the most moving points (ties: the first)."""
    if not pairs:
        raise FigureError("figure: no frame pairs")
    return int(np.argmax([int(p.dynamic.sum()) for p in pairs]))


def _panel(
    pair: EvalPair, flow: NDArray[np.floating], title: str, colour: tuple[int, ...], span: float
) -> NDArray[np.uint8]:
    img = np.full((PANEL, PANEL, 3), 255, np.uint8)
    scale = PANEL / (2 * span)

    def px(xy: NDArray[np.floating]) -> NDArray[np.int32]:
        # x forward up the image from its bottom edge, y left to the image's left
        u = PANEL / 2 - xy[:, 1] * scale
        v = PANEL - 10 - xy[:, 0] * scale
        return np.stack([u, v], axis=1).round().astype(np.int32)

    for metres in range(10, int(2 * span), 10):  # range rings every 10 m
        cv2.circle(img, (PANEL // 2, PANEL - 10), int(metres * scale), (230, 230, 230), 1)
    for u, v in px(pair.pc2[:, :2]):
        cv2.circle(img, (int(u), int(v)), 3, GREY, -1)
    warped = pair.pc1[:, :3] + np.asarray(flow, np.float64)
    for (u, v), moving in zip(px(warped[:, :2]), pair.dynamic, strict=True):
        cv2.circle(img, (int(u), int(v)), 2, colour, -1)
        if moving:
            cv2.circle(img, (int(u), int(v)), 6, BLACK, 1)
    cv2.putText(img, title, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, BLACK, 1, cv2.LINE_AA)
    return img


def flow_figure(
    pair: EvalPair, prediction: Prediction, path: Path | str, name: str = "model"
) -> Path:
    """Write the two-panel PNG of ``pair`` and return its path."""
    ranges = np.linalg.norm(np.concatenate([pair.pc1[:, :2], pair.pc2[:, :2]]), axis=1)
    reach = 1.1 * float(np.quantile(ranges, 0.8)) if len(ranges) else 10.0
    span = min(max(reach, 10.0), 60.0)  # the nearest 80 % of the points fill the panel
    epe = float(np.linalg.norm(prediction.flow - pair.flow, axis=1).mean()) if len(pair.pc1) else 0
    left = _panel(pair, prediction.flow, f"{name}: frame 1 + predicted flow (EPE {epe:.3f} m)",
                  RED, span)  # fmt: skip
    right = _panel(pair, pair.flow, "frame 1 + true flow", GREEN, span)
    picture = np.concatenate([left, np.full((PANEL, 6, 3), 255, np.uint8), right], axis=1)
    caption = np.full((30, picture.shape[1], 3), 255, np.uint8)
    text = (f"{pair.log} pair {pair.index}: grey = frame 2, dots = frame 1 warped, "
            f"rings = moving (truth); {2 * span:.0f} m across")  # fmt: skip
    cv2.putText(caption, text, (10, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, BLACK, 1, cv2.LINE_AA)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), np.concatenate([picture, caption], axis=0)):
        raise FigureError(f"{out}: cannot write the figure")
    return out
