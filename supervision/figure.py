"""A Fig. 4-style picture of one frame pair: radar points warped by pseudo-labels and by truth.

Bird's-eye panels in the radar frame of the first scan (x forward up the page, y left): every
panel shows frame 1 (grey) and frame 2 (blue); the left column adds frame 1 warped by the
pseudo-labels (orange), the right column frame 1 warped by the true flow (green). Points the
labeler masked as dynamic are ringed in red where they were, with a line to where the flow puts
them. Top row: the whole scan; bottom row: zoomed on the dynamic points. Drawn with OpenCV (no
plotting library is a dependency).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from shared.labels import LabelShard
from supervision.errors import SupervisionError
from supervision.truth import truth_flows

PANEL_PX = 520
ZOOM_MIN_SPAN_M = 10.0
MARGIN_PX = 40
GREY, BLUE, ORANGE, GREEN, RED = (
    (170, 170, 170),
    (200, 90, 20),
    (0, 140, 255),
    (40, 160, 0),
    (0, 0, 220),
)
BLACK = (0, 0, 0)


def busiest_pair(shard: LabelShard) -> int:
    """The pair with the most points masked as dynamic (the most to see)."""
    counts = [int(shard.pair(i).dynamic.sum()) for i in range(len(shard))]
    if not counts:
        raise SupervisionError(f"shard of {shard.log_id} has no frame pairs to draw")
    return int(np.argmax(counts))


def draw_pair_figure(
    shard: LabelShard, truth_path: Path | str, out: Path | str, pair: int | None = None
) -> Path:
    """Write the picture of ``pair`` (default: :func:`busiest_pair`) to ``out`` (PNG)."""
    k = busiest_pair(shard) if pair is None else pair
    if not 0 <= k < len(shard):
        raise SupervisionError(f"pair {k} is outside the shard's {len(shard)} pairs")
    p = shard.pair(k)
    off = shard.arrays["pc1_offsets"]
    true_flow = truth_flows(shard, truth_path)["flow"][int(off[k]) : int(off[k + 1])]
    xyz1 = p.pc1[:, :3].astype(np.float64)
    xyz2 = p.pc2[:, :3].astype(np.float64)
    label = np.where(
        p.dynamic_flow_valid[:, None], np.nan_to_num(p.dynamic_flow), p.static_flow
    ).astype(np.float64)
    dyn = np.flatnonzero(p.dynamic)
    full = _View(np.concatenate([xyz1, xyz2])[:, :2], 1.0, (1, 99))
    zoom = _View(xyz1[dyn, :2] if len(dyn) else xyz1[:, :2], ZOOM_MIN_SPAN_M, (0, 100))
    rows = []
    for view in (full, zoom):
        panels = []
        for title, flow, colour in (
            ("frame 1 warped by pseudo-labels", label, ORANGE),
            ("frame 1 warped by truth", true_flow, GREEN),
        ):
            panels.append(_panel(view, title, xyz1, xyz2, flow, dyn, colour))
        rows.append(np.hstack(panels))
    legend = _legend(
        f"{shard.log_id} pair {k}: grey frame 1, blue frame 2, red rings dynamic (mask)",
        2 * PANEL_PX,
    )
    picture = np.vstack([*rows, legend])
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), picture):
        raise SupervisionError(f"cannot write the figure {path}")
    return path


def _panel(
    view: _View,
    title: str,
    xyz1: np.ndarray,
    xyz2: np.ndarray,
    flow: np.ndarray,
    dyn: np.ndarray,
    colour: tuple[int, ...],
) -> np.ndarray:
    img = np.full((PANEL_PX, PANEL_PX, 3), 255, np.uint8)
    a, b = view.px(xyz1[dyn]), view.px(xyz1[dyn] + flow[dyn])
    for ua, va in a:  # rings under the dots, so the dots stay visible
        cv2.circle(img, (int(ua), int(va)), 4, RED, 1, cv2.LINE_AA)
    view.dots(img, xyz1, GREY, 2)
    view.dots(img, xyz2, BLUE, 2)
    view.dots(img, xyz1 + flow, colour, 2)
    for (ua, va), (ub, vb) in zip(a, b, strict=True):
        cv2.line(img, (int(ua), int(va)), (int(ub), int(vb)), colour, 1, cv2.LINE_AA)
    cv2.rectangle(img, (0, 0), (PANEL_PX - 1, PANEL_PX - 1), GREY, 1)
    cv2.putText(img, title, (12, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.55, BLACK, 1, cv2.LINE_AA)
    view.scale_bar(img)
    return img


class _View:
    """Metres (radar x forward, y left) → panel pixels, fitted to the points."""

    def __init__(self, xy: np.ndarray, min_span_m: float, percentiles: tuple[int, int]) -> None:
        lo, hi = (
            np.percentile(xy, percentiles[0], axis=0),
            np.percentile(xy, percentiles[1], axis=0),
        )
        self.centre = (lo + hi) / 2
        span = max(float((hi - lo).max()) * 1.15, min_span_m)
        self.scale = (PANEL_PX - 2 * MARGIN_PX) / span

    def px(self, xyz: np.ndarray) -> np.ndarray:
        u = PANEL_PX / 2 - (xyz[:, 1] - self.centre[1]) * self.scale
        v = PANEL_PX / 2 - (xyz[:, 0] - self.centre[0]) * self.scale
        return np.stack([u, v], -1).round().astype(np.int64)

    def dots(self, img: np.ndarray, xyz: np.ndarray, colour: tuple[int, ...], r: int) -> None:
        for u, v in self.px(xyz):
            if 0 <= u < PANEL_PX and 0 <= v < PANEL_PX:
                cv2.circle(img, (int(u), int(v)), r, colour, -1, cv2.LINE_AA)

    def scale_bar(self, img: np.ndarray) -> None:
        metres = next(m for m in (1, 2, 5, 10, 20, 50) if m * self.scale >= PANEL_PX / 10)
        x0, y0 = 16, PANEL_PX - 16
        cv2.line(img, (x0, y0), (x0 + int(metres * self.scale), y0), BLACK, 2)
        cv2.putText(img, f"{metres} m", (x0, y0 - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, BLACK, 1)


def _legend(text: str, width: int) -> np.ndarray:
    strip = np.full((34, width, 3), 255, np.uint8)
    cv2.putText(strip, text, (12, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, BLACK, 1, cv2.LINE_AA)
    return strip
