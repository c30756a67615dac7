"""The car's route through a Manhattan street grid: lanes, turns, stops and speeds.

Streets run along ``x = i B`` and ``y = j B``. The car keeps to the right lane (1.75 m right of a
street's centre line), never visits an intersection twice, turns left (R 10 m) or right (R 7.5
m) with clothoid transitions, stops at some stop lines, and cruises at 8-14 m/s between them.
The same :class:`~sim.path.Path` carries the other road users at lateral offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.path import Path, PathBuilder, turn_displacement
from sim.profile import ProfileBuilder, SpeedProfile

BLOCK = 80.0  # street pitch (m)
LANE = 1.75  # ego lane centre, right of the street centre line
STOP_BACK = 11.0  # a straight-through stop line, before the intersection centre
LEAD_IN = 120.0  # path before the ego's start, for oncoming traffic
TURNS = {1: (10.0, 6.0, 4.5), -1: (7.5, 5.0, 4.0)}  # left / right: radius, clothoid, speed
START_STILL_S = 2.0


@dataclass(frozen=True)
class Route:
    """The ego's path and speed profile; the ego starts at arc length ``s_start``."""

    path: Path
    profile: SpeedProfile
    nodes: tuple[tuple[int, int], ...]  # intersections passed, in order
    s_start: float


_DIRS = [(1, 0), (0, 1), (-1, 0), (0, -1)]  # heading index k: angle k pi/2


def plan_route(rng: np.random.Generator, seconds: float) -> Route:
    """A self-avoiding drive of at least ``seconds`` + 5 s starting still, heading east."""
    x0 = float(rng.uniform(15.0, 35.0))
    pb = PathBuilder(x=x0 - LEAD_IN, y=-LANE, theta=0.0).straight(LEAD_IN)
    prof = ProfileBuilder(s=LEAD_IN)
    prof.hold(START_STILL_S)
    k = 0  # heading index
    pos = np.array([x0, -LANE])
    node = (1, 0)
    visited = {(0, 0)}
    nodes = []
    turn_len = {
        sgn: PathBuilder().turn(sgn * np.pi / 2, r, c).build().total_length
        for sgn, (r, c, _) in TURNS.items()
    }
    while prof.t < seconds + 5.0:
        d = np.array(_DIRS[k], dtype=float)
        right = np.array([d[1], -d[0]])
        centre = BLOCK * np.array(node, dtype=float)
        cruise = float(rng.uniform(8.0, 14.0))
        options = []
        for sgn in (0, 1, -1):
            nk = (k + sgn) % 4
            nxt = (node[0] + _DIRS[nk][0], node[1] + _DIRS[nk][1])
            if nxt not in visited:
                options.append(sgn)
        weights = np.array([0.5 if o == 0 else 0.25 for o in options])
        sgn = int(rng.choice(options, p=weights / weights.sum())) if options else 0
        stop = rng.random() < 0.35
        if sgn == 0:
            target = centre + LANE * right - (STOP_BACK if stop else 0.0) * d
            dist = float(np.dot(target - pos, d))
            prof.cover(dist, 0.0 if stop else cruise, cruise)
            if stop:
                prof.hold(float(rng.uniform(2.0, 5.0)))
            pb.straight(dist)
            pos = target
            if stop:  # continue to the intersection centre line
                rest = STOP_BACK
                prof.cover(rest, min(cruise, 6.0), cruise)
                pb.straight(rest)
                pos = pos + rest * d
        else:
            radius, clothoid, v_turn = TURNS[sgn]
            ex, ey = turn_displacement(sgn * np.pi / 2, radius, clothoid)
            nd = np.array(_DIRS[(k + sgn) % 4], dtype=float)
            nright = np.array([nd[1], -nd[0]])
            corner = centre + LANE * right + LANE * nright  # where the two lanes cross
            start = corner - ex * d
            dist = float(np.dot(start - pos, d))
            prof.cover(dist, 0.0 if stop else v_turn, cruise)
            pb.straight(dist)
            if stop:  # pull away from the stop line into the turn
                prof.hold(float(rng.uniform(2.0, 5.0)))
                pull_away = prof.distance_of_change(v_turn)  # < turn length for both turns
                prof.change(v_turn)
                prof.hold((turn_len[sgn] - pull_away) / v_turn)
            else:
                prof.hold(turn_len[sgn] / v_turn)
            pb.turn(sgn * np.pi / 2, radius, clothoid)
            pos = corner + abs(ey) * nd
            k = (k + sgn) % 4
        visited.add(node)
        nodes.append(node)
        node = (node[0] + _DIRS[k][0], node[1] + _DIRS[k][1])
    return Route(pb.build(), prof.build(), tuple(nodes), LEAD_IN)
