"""Histograms of every realism quantity, real against simulated, side by side (a PNG via OpenCV).

One panel per quantity on a 3x3 grid: the real frames' histogram as grey bars, each simulated
set's as a coloured outline, all normalised to unit area over the same bins (the 1st-99th
percentile span of all sets together).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from shared.files import write_atomic
from sim.realism.errors import RealismInputError
from sim.realism.quantities import QUANTITIES, FloatArray

W, H, MARGIN, BINS = 340, 210, 26, 40
COLOURS = ((40, 40, 220), (40, 160, 40), (200, 110, 20), (150, 40, 150))  # BGR
GREY = (185, 185, 185)


def _panel(title: str, real: FloatArray, sims: Sequence[FloatArray]) -> NDArray[np.uint8]:
    img = np.full((H, W, 3), 255, np.uint8)
    every = [x for x in (real, *sims) if len(x)]
    cv2.putText(img, title, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    if not every:
        return img
    lo, hi = np.percentile(np.concatenate(every), [1.0, 99.0])
    hi = hi if hi > lo else lo + 1.0
    edges = np.linspace(lo, hi, BINS + 1)
    hists = [np.histogram(x, edges)[0] / max(len(x), 1) for x in (real, *sims)]  # outside: dropped
    top = max(float(h.max()) for h in hists) or 1.0
    x0, x1, y0, y1 = MARGIN, W - 8, H - MARGIN, 24
    px = x0 + (x1 - x0) * np.arange(BINS + 1) / BINS
    height = lambda h: (y0 - (y0 - y1) * h / top).astype(int)  # noqa: E731
    if len(real):
        for k, y in enumerate(height(hists[0])):
            cv2.rectangle(img, (int(px[k]), int(y)), (int(px[k + 1]) - 1, y0), GREY, -1)
    for s, h in enumerate(hists[1:]):
        if not len(sims[s]):
            continue
        ys = height(h)
        pts = [(int(px[k + j]), int(ys[k])) for k in range(BINS) for j in (0, 1)]
        cv2.polylines(img, [np.array(pts, np.int32)], False, COLOURS[s % len(COLOURS)], 2)
    cv2.line(img, (x0, y0), (x1, y0), (0, 0, 0), 1)
    for v, x in ((lo, x0), (hi, x1 - 40)):
        cv2.putText(
            img,
            f"{v:.3g}",
            (int(x), H - 8),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    return img


def realism_figure(
    out: Path | str,
    real: dict[str, FloatArray],
    sims: Sequence[dict[str, FloatArray]],
    labels: Sequence[str],
) -> Path:
    """Write the 3x3 histogram grid of ``real`` against ``sims`` (quantity samples) to ``out``."""
    panels = [
        _panel(f"{q.key} ({q.unit})", real[q.key], [s[q.key] for s in sims]) for q in QUANTITIES
    ]
    grid = np.vstack([np.hstack(panels[i : i + 3]) for i in range(0, 9, 3)])
    legend = np.full((26, grid.shape[1], 3), 255, np.uint8)
    x = 8
    for name, colour in [("real", GREY), *zip(labels, COLOURS, strict=False)]:
        cv2.rectangle(legend, (x, 8), (x + 14, 20), colour, -1)
        cv2.putText(
            legend, name, (x + 20, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
        x += 30 + 9 * len(name)
    ok, png = cv2.imencode(".png", np.vstack([legend, grid]))
    if not ok:  # pragma: no cover - OpenCV failed to encode a plain image
        raise RealismInputError(f"{out}: could not encode the figure")
    path = Path(out)
    write_atomic(path, png.tobytes())
    return path
