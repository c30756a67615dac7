"""The ``campus-drone`` scenario: a drone flying loops in a large indoor hall.

A 60 x 36 x 7 m hall: tiled floor, panelled ceiling, walls with doors, posters and notice boards,
two rows of concrete pillars (y = 12 and 24 m, every 10 m), shelves, tables, sofas, planters and
display boards. People walk and carts are pushed round rectangles inside the corridors between the
pillar rows; some people stand and some carts are parked. The drone flies a rounded rectangle
along the outer corridors at 2.2-3.4 m, hovering at some corners, swaying its yaw.
"""

from __future__ import annotations

import numpy as np

from shared.geometry import euler_zyx_to_rot, se3
from sim import shapes
from sim.config import SimConfig
from sim.ego import drone_trajectory
from sim.mesh import Mesh, blob, box, cylinder, quad
from sim.motion import AlongPath, ConstantSpeed, Still
from sim.path import Path, PathBuilder, turn_displacement
from sim.profile import ProfileBuilder, SpeedProfile
from sim.scene import Body, Lighting, Scene, select_targets, visibility

FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
HALL = (60.0, 36.0, 7.0)
PILLAR_ROWS, PILLAR_COLS = (12.0, 24.0), (10.0, 20.0, 30.0, 40.0, 50.0)
CORRIDORS = ((2.0, 10.5), (13.5, 22.5), (25.5, 34.0))  # y-bands free of pillars
Box = tuple[float, float, float, float]  # x0, y0, x1, y1 of a rectangle on the floor
INDOOR = Lighting(sun=(0.2, 0.1, 1.0), ambient=0.62, sky=False)


def _loop(
    x0: float, y0: float, x1: float, y1: float, radius: float, clothoid: float
) -> tuple[Path, list[float], float]:
    """A counter-clockwise rounded rectangle; returns the path, its side lengths, turn length."""
    ex, _ = turn_displacement(np.pi / 2, radius, clothoid)
    sides = [x1 - x0 - 2 * ex, y1 - y0 - 2 * ex] * 2
    pb = PathBuilder(x=x0 + ex, y=y0, theta=0.0)
    for side in sides:
        pb.straight(side).turn(np.pi / 2, radius, clothoid)
    turn_len = PathBuilder().turn(np.pi / 2, radius, clothoid).build().total_length
    return pb.build(closed=True), sides, turn_len


def _flight(rng: np.random.Generator, seconds: float) -> tuple[Path, SpeedProfile]:
    inset_x, inset_y = float(rng.uniform(5.0, 7.0)), float(rng.uniform(5.0, 7.0))
    path, sides, turn_len = _loop(inset_x, inset_y, HALL[0] - inset_x, HALL[1] - inset_y, 3.0, 1.0)
    prof = ProfileBuilder(accel=1.0, decel=1.5, jerk=1.5)
    prof.hold(2.0)
    v_turn = 1.2
    k = 0
    while prof.t < seconds + 5.0:
        cruise = float(rng.uniform(1.5, 3.0))
        hover = rng.random() < 0.3
        prof.cover(sides[k % 4], 0.0 if hover else v_turn, cruise)
        if hover:
            prof.hold(float(rng.uniform(1.0, 3.0)))
            pull = prof.distance_of_change(v_turn)
            prof.change(v_turn)
            prof.hold((turn_len - pull) / v_turn)
        else:
            prof.hold(turn_len / v_turn)
        k += 1
    return path, prof.build()


def _sines(rng: np.random.Generator, base: float, terms: list[tuple[float, float]]):  # type: ignore[no-untyped-def]
    """f(t) = base + sum a sin(2 pi t / T + phi), with exact first and second derivatives."""
    params = [(a, 2 * np.pi / T, float(rng.uniform(0, 2 * np.pi))) for a, T in terms]

    def f(t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        z, dz, ddz = np.full_like(t, base), np.zeros_like(t), np.zeros_like(t)
        for a, w, phi in params:
            z = z + a * np.sin(w * t + phi)
            dz = dz + a * w * np.cos(w * t + phi)
            ddz = ddz - a * w * w * np.sin(w * t + phi)
        return z, dz, ddz

    return f


def _hall() -> list[Body]:
    W, D, H = (float(v) for v in HALL)
    floor = quad(
        [[0, 0, 0], [W, 0, 0], [W, D, 0], [0, D, 0]],
        [[0, 0], [W / 2.4, 0], [W / 2.4, D / 2.4], [0, D / 2.4]],
        "floor_tiles",
    )
    ceiling = quad(
        [[0, 0, H], [0, D, H], [W, D, H], [W, 0, H]],
        [[0, 0], [0, D / 2.4], [W / 2.4, D / 2.4], [W / 2.4, 0]],
        "ceiling",
    )
    bodies = [Body("floor", floor), Body("ceiling", ceiling)]
    corners = [(0.0, 0.0), (W, 0.0), (W, D), (0.0, D)]
    for k in range(4):  # walls: doors and posters below 4 m, bare concrete above
        (ax, ay), (bx, by) = corners[k], corners[(k + 1) % 4]
        length = float(np.hypot(bx - ax, by - ay))
        low = quad(
            [[ax, ay, 0], [bx, by, 0], [bx, by, 4], [ax, ay, 4]],
            [[0, 0], [length / 8, 0], [length / 8, 1], [0, 1]],
            "indoor_wall",
        )
        high = quad(
            [[ax, ay, 4], [bx, by, 4], [bx, by, H], [ax, ay, H]],
            [[0, 0], [length / 2, 0], [length / 2, (H - 4) / 3], [0, (H - 4) / 3]],
            "concrete",
        )
        bodies += [Body("wall", low), Body("wall", high)]
    for y in PILLAR_ROWS:
        for x in PILLAR_COLS:
            m = box((0.8, 0.8, H), "concrete").transformed(np.eye(3), [x, y, 0])
            sign = box((0.05, 0.5, 0.5), "sign").transformed(np.eye(3), [x + 0.43, y, 1.8])
            bodies += [Body("pillar", m), Body("sign", sign)]
    return bodies


def _near_loops(x: float, y: float, loops: list[Box], clearance: float) -> bool:
    for x0, y0, x1, y1 in loops:
        inside = x0 - clearance < x < x1 + clearance and y0 - clearance < y < y1 + clearance
        deep = x0 + clearance < x < x1 - clearance and y0 + clearance < y < y1 - clearance
        if inside and not deep:
            return True
    return False


def _furniture(rng: np.random.Generator, loops: list[Box]) -> list[Body]:
    out: list[Body] = []
    W, D, _ = HALL
    for x in np.arange(3.0, W - 3.0, 2.2):  # shelves along the long walls
        for y, yaw in ((0.35, 0.0), (D - 0.35, np.pi)):
            if rng.random() < 0.55:
                m = box((2.0, 0.5, float(rng.uniform(1.6, 2.2))), "shelf", top="wood")
                out.append(Body("shelf", m.transformed(euler_zyx_to_rot(yaw, 0, 0), [x, y, 0])))
    makers = [
        ("furniture", lambda: box((1.6, 0.8, 0.75), "wood", top="wood")),
        (
            "furniture",
            lambda: box(
                (1.8, 0.8, 0.8), "fabric", top="fabric", tint=tuple(rng.uniform(0.3, 1.0, 3))
            ),
        ),
        (
            "furniture",
            lambda: Mesh.concat(
                [
                    cylinder(0.3, 0.5, "metal", tint=(0.6, 0.4, 0.3)),
                    blob((0.6, 0.6, 0.7), "foliage").transformed(np.eye(3), [0, 0, 1.0]),
                ]
            ),
        ),
        ("sign", lambda: box((0.1, 1.8, 1.9), "sign", top="metal")),
        ("furniture", lambda: box((0.9, 0.9, 0.9), "wood", top="wood", tint=(0.8, 0.65, 0.45))),
    ]
    tries = 0
    while len(out) < 80 and tries < 2000:
        tries += 1
        x, y = float(rng.uniform(1.5, W - 1.5)), float(rng.uniform(1.5, D - 1.5))
        if _near_loops(x, y, loops, 1.6) or (
            min(abs(y - r) for r in PILLAR_ROWS) < 1.0
            and min(abs(x - c) for c in PILLAR_COLS) < 1.5
        ):
            continue
        kind, make = makers[int(rng.integers(len(makers)))]
        T_R = euler_zyx_to_rot(float(rng.choice([0.0, np.pi / 2])) + rng.normal(0, 0.1), 0, 0)
        out.append(Body(kind, make().transformed(T_R, [x, y, 0])))
    return out


def _walkers(
    rng: np.random.Generator,
    kind: str,
    count: int,
    speed: tuple[float, float],
    loops: list[Box],
) -> list[Body]:
    out = []
    for _ in range(count):
        lo, hi = CORRIDORS[int(rng.integers(len(CORRIDORS)))]
        y0 = float(rng.uniform(lo, lo + 0.35 * (hi - lo)))
        y1 = float(rng.uniform(lo + 0.65 * (hi - lo), hi))
        x0 = float(rng.uniform(2.0, 30.0))
        x1 = float(rng.uniform(x0 + 8.0, HALL[0] - 2.0))
        path, _, _ = _loop(x0, y0, x1, y1, 1.0, 0.3)
        loops.append((x0, y0, x1, y1))
        v = float(rng.uniform(*speed)) * float(rng.choice([-1.0, 1.0]))
        motion = AlongPath(
            path, ConstantSpeed(float(rng.uniform(0, path.total_length)), v), reverse=v < 0
        )
        mesh = shapes.person(rng) if kind == "pedestrian" else shapes.cart(rng)
        extent = shapes.PERSON_EXTENT if kind == "pedestrian" else shapes.CART_EXTENT
        out.append(Body(kind, mesh, motion, extent))
    return out


def _still(rng: np.random.Generator, loops: list[Box], count: int) -> list[Body]:
    out: list[Body] = []
    while len(out) < count:
        x, y = float(rng.uniform(2.0, HALL[0] - 2.0)), float(rng.uniform(2.0, HALL[1] - 2.0))
        if _near_loops(x, y, loops, 1.0):
            continue
        T = se3(euler_zyx_to_rot(rng.uniform(-np.pi, np.pi), 0, 0), np.array([x, y, 0.0]))
        if rng.random() < 0.7:
            out.append(Body("pedestrian", shapes.person(rng), Still(T), shapes.PERSON_EXTENT))
        else:
            out.append(Body("cart", shapes.cart(rng), Still(T), shapes.CART_EXTENT))
    return out


def build_campus(config: SimConfig, rng: np.random.Generator) -> Scene:
    """The hall world of one drone flight."""
    path, profile = _flight(rng, config.seconds)
    altitude = _sines(rng, 2.8, [(0.4, 13.0), (0.2, 5.1)])
    yaw_sway = _sines(rng, 0.0, [(0.4, 17.0), (0.15, 6.3)])
    ego = drone_trajectory(
        path, profile, config.seconds, altitude, lambda t: yaw_sway(t)[0], config.imu.gravity
    )
    xy = ego.poses(np.arange(0.0, config.seconds, 0.5))[:, :2, 3]
    loops = [
        (float(xy[:, 0].min()), float(xy[:, 1].min()), float(xy[:, 0].max()), float(xy[:, 1].max()))
    ]
    moving = _walkers(rng, "pedestrian", 16, (0.8, 1.5), loops) + _walkers(
        rng, "cart", 4, (0.7, 1.2), loops
    )
    still = _still(rng, loops, 30)
    world = _hall() + _furniture(rng, loops)
    rig = config.resolved_rig
    times = np.arange(0.0, config.seconds, 0.25)
    size = (config.camera.width, config.camera.height)
    K, T_bc = config.camera.intrinsics(), rig.camera.transform(optical=True)
    keep_moving, keep_still = select_targets(
        moving,
        still,
        visibility(moving, ego, T_bc, K, size, times, 30.0),
        visibility(still, ego, T_bc, K, size, times, 30.0),
        config.dynamic_share,
        rng,
    )
    W, D, H = HALL
    planes = np.array(
        [[0, 0, 1, 0], [0, 0, 1, H], [1, 0, 0, 0], [1, 0, 0, W], [0, 1, 0, 0], [0, 1, 0, D]],
        dtype=np.float64,
    )
    return Scene("campus-drone", tuple(world + keep_still + keep_moving), ego, planes, INDOOR)
