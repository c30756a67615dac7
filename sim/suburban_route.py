"""The car's route on a suburban arterial: long straights, gentle bends, a few stops.

The path is the centre of the ego's lane (the right-hand one of two each way). Bends have radii
of 150-400 m (clothoid transitions). Speed: 2 s still at the start (as ``urban-car``, for the
odometry's initialisation), then cruises at 5-15 m/s changed every few seconds, with an
occasional stop at a junction (15 % of the legs, 2-5 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.path import Path, PathBuilder
from sim.profile import ProfileBuilder, SpeedProfile

LEAD_IN = 200.0  # path before the ego's start, for oncoming traffic
LEAD_OUT = 250.0  # path beyond the ego's end: road and traffic ahead stay in view
START_STILL_S = 2.0
SPEED_RANGE = (5.0, 15.0)  # m/s, cruise speeds (issue 17: real drives at 5-15 m/s)
STOP_SHARE = 0.15
STOP_HOLD = (2.0, 5.0)  # s


@dataclass(frozen=True)
class RouteSpeeds:
    """How the ego drives a route: cruise speeds, share of legs ending in a stop, acceleration.

    Speeds in m/s, the acceleration bound in m/s², ``stop_hold`` the range of a stop's length
    in seconds (drawn uniformly).
    """

    cruise: tuple[float, float] = SPEED_RANGE
    stop_share: float = STOP_SHARE
    accel: float = 1.8
    stop_hold: tuple[float, float] = STOP_HOLD


#: ``suburban-car``'s drive.
SUBURBAN_SPEEDS = RouteSpeeds()


@dataclass(frozen=True)
class SuburbanRoute:
    """The ego's lane path and speed profile; the ego starts at arc length ``s_start``."""

    path: Path
    profile: SpeedProfile
    s_start: float
    s_end: float  # arc length where the drive (plus its margin) ends


def _profile(rng: np.random.Generator, seconds: float, speeds: RouteSpeeds) -> ProfileBuilder:
    prof = ProfileBuilder(s=LEAD_IN, accel=speeds.accel, decel=2.5)
    prof.hold(START_STILL_S)
    while prof.t < seconds + 3.0:
        if prof.v > 4.0 and rng.random() < speeds.stop_share:
            prof.change(0.0).hold(float(rng.uniform(*speeds.stop_hold)))
        prof.change(float(rng.uniform(*speeds.cruise))).hold(float(rng.uniform(2.0, 7.0)))
    return prof


def plan_suburban(
    rng: np.random.Generator, seconds: float, speeds: RouteSpeeds = SUBURBAN_SPEEDS
) -> SuburbanRoute:
    """A drive of ``seconds`` (+ margins) heading east from the origin's lead-in."""
    prof = _profile(rng, seconds, speeds)
    length = prof.s + LEAD_OUT
    pb = PathBuilder(x=-LEAD_IN, y=0.0, theta=0.0).straight(LEAD_IN)
    s = LEAD_IN
    while s < length:
        straight = float(rng.uniform(60.0, 200.0))
        pb.straight(straight)
        angle = float(rng.uniform(8.0, 25.0)) * float(rng.choice([-1.0, 1.0]))
        radius = float(rng.uniform(150.0, 400.0))
        pb.turn(np.deg2rad(angle), radius, 20.0)
        s += straight + abs(np.deg2rad(angle)) * radius
    return SuburbanRoute(pb.build(), prof.build(), LEAD_IN, length)
