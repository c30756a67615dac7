"""``arterial-car``'s radar and its mount (constants only: :mod:`sim.config` reads them).

Chosen by comparing simulated frames with raflow-demo ``train``'s in ``visc sim realism``
(docs/simulator.md, Realism); ``val`` was never used. Fields given to ``make_config`` still win.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Its fields where they differ from ``suburban-car``'s radar (``sim.config.SUBURBAN_RADAR``),
#: chosen on ``train``. Finer range cells (0.15 m, against 0.25) gave frames of real radar's
#: size. With the walls and parked cars of :data:`sim.arterial.ARTERIAL_LAYOUT` the frames grew
#: again: a 5 dB threshold and at most 255 detections (before twins and false alarms) bring
#: them back. Real close pairs (spacing under 0.25 m, a quarter of ``train``'s points) lie one
#: range cell apart at the same angles and Doppler: 15 % of the detections get such a twin, and
#: an object's points share most of their elevation error (0.9 of about 1 degree). 40 false
#: alarms a frame give real frames' tail of lone points. A quarter of the strong detections
#: (6 dB over the threshold) also return by the road (its mirror image below the ground, 8 dB
#: weaker, kept where detected): ``train``'s far points reach 4 m below the road (z p5 -7.6 m
#: at 60-80 m, the road at -3.4), the simulated ones did not (-6.1); against 3 % (eight drives
#: of 30 s, seeds 11-18) z went 3.5x to 3.8x closer than ``urban-car``'s and points 3.8x to 4.7x
#: (geometric mean of the nine ratios 3.89 to 4.03; no point budget tried beat 5 dB and 255).
ARTERIAL_RADAR_CHANGES: dict[str, Any] = {
    "range_resolution_m": 0.15,
    "detection_threshold_db": 5.0,
    "max_points": 255,
    "clutter_per_frame": 40.0,
    "elevation_noise_deg": 0.45,
    "elevation_shared_noise_deg": 0.9,
    "range_twin_share": 0.15,
    "ghost_probability": 0.25,
}
#: Its mount: translation (m) and yaw/pitch/roll (rad) on the body (origin 0.6 m above the road).
ARTERIAL_RADAR_MOUNT = ((2.0, 0.0, 0.7), (0.0, float(np.deg2rad(-2.0)), 0.0))
