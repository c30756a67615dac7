"""The ``arterial-car`` scenario: ``suburban-car``'s open road, laid out, driven and sensed as
raflow-demo's.

The world is :mod:`sim.suburban`'s (far structure to 70 m and more, traffic at distance) with
the cross-section :data:`ARTERIAL_LAYOUT` (mirrored, low garden walls, a sparse overtaking
lane); the drive and the sensor differ too, all chosen by comparing frames with raflow-demo
``train`` in ``visc sim realism`` (never ``val``): the ego cruises at 5-16.5 m/s
(``train``'s frames imply 5.3-16.3 m/s, 3 of 60 pairs standing) and its radar is
:data:`sim.arterial_radar.ARTERIAL_RADAR_CHANGES` on ``suburban-car``'s, on
:data:`~sim.arterial_radar.ARTERIAL_RADAR_MOUNT`. How often and how long it stops is not
calibrated on radar frames at all but taken from a published driving cycle
(:data:`ARTERIAL_SPEEDS`)."""

from __future__ import annotations

import numpy as np

from sim.config import SimConfig
from sim.scene import Scene
from sim.suburban import Layout, build_suburban
from sim.suburban_route import RouteSpeeds

#: The arterial drive: 5-16.5 m/s and a car's brisker 3 m/s² from rest (at 1.8 a drive was
#: still below 6 m/s 8 s after its start), stopping as the WLTC's medium phase does (UN GTR 15,
#: class 3b, 589-1022 s: the phase whose mean moving speed, 44.5 km/h, is nearest this drive's
#: 38; the low phase's is 25.3): standing 11.3 % of the time (49 of 434 s) in stops that last
#: 3-67 s (the lengths of the low and medium phases' stops after the start: 3, 6, 34, 37, 39,
#: 67 s). 2.9 % of the legs (a new cruise speed every 2-7 s) begin with a stop: that gives
#: 11.3 % standing over long drives (after the 2 s start still; 1,000 profiles of 600 s).
ARTERIAL_SPEEDS = RouteSpeeds(
    cruise=(5.0, 16.5), stop_share=0.029, accel=3.0, stop_hold=(3.0, 67.0)
)
#: The arterial cross-section, chosen on raflow-demo ``train``: mirrored, the ego's kerb on its
#: left (``train``'s near points lean left, as where cars drive on the left), and low garden
#: walls behind the pavement of 60 % of the lots (``train``'s far points sit low, near the road),
#: and a car in the overtaking lane (beside the ego, on its right) every 12-30 s instead of 2-6 s:
#: ``train`` has 4 % of its points within 10 m, leaning left; the denser lane gave 10 %, leaning
#: right (calibration drives of seeds 11-14, 30 s).
ARTERIAL_LAYOUT = Layout(side=-1.0, walls=0.6, overtaking_gap=(12.0, 30.0))


def build_arterial(config: SimConfig, rng: np.random.Generator) -> Scene:
    """The arterial world of one car drive."""
    return build_suburban(config, rng, ARTERIAL_SPEEDS, ARTERIAL_LAYOUT)
