"""The ``urban-car`` scenario: a street grid around the car's route, and its road users.

Cross-section of every street, from its centre line: driving lanes 0-3.5 m, a bike lane 3.5-5 m,
parking 5-7 m, the kerb at 7 m, a pavement to 11 m, then building facades. Around the route:
roads with markings and crosswalks, pavements, buildings of brick, concrete and glass, street
lights, trees, signs, benches and bins; parked cars and standing people (static targets); a lead
car, oncoming cars, cyclists both ways and pedestrians walking round the blocks (moving targets).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shared.geometry import euler_zyx_to_rot, se3
from sim import shapes
from sim.config import SimConfig
from sim.ego import car_trajectory
from sim.mesh import box, quad
from sim.motion import AlongPath, ConstantSpeed, Following, Still
from sim.path import Path, PathBuilder, turn_displacement
from sim.scene import Body, Scene, select_targets, visibility
from sim.trajectory import SplineTrajectory
from sim.urban_route import BLOCK, LANE, Route, plan_route

KERB, FACADE, PARKING = 7.0, 11.0, 6.0
Cell = tuple[int, int]


def _cells_near(ego_xy: NDArray, margin: float) -> list[Cell]:
    lo = np.floor((ego_xy.min(0) - margin) / BLOCK).astype(int)
    hi = np.floor((ego_xy.max(0) + margin) / BLOCK).astype(int)
    cells = []
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            near = np.clip(ego_xy, [i * BLOCK, j * BLOCK], [(i + 1) * BLOCK, (j + 1) * BLOCK])
            if np.min(np.linalg.norm(near - ego_xy, axis=1)) < margin:
                cells.append((i, j))
    return cells


def _edges(cells: list[Cell]) -> set[tuple[Cell, Cell]]:
    edges = set()
    for i, j in cells:
        edges |= {
            ((i, j), (i + 1, j)),
            ((i, j + 1), (i + 1, j + 1)),
            ((i, j), (i, j + 1)),
            ((i + 1, j), (i + 1, j + 1)),
        }
    return edges


def _roads(edges: set[tuple[Cell, Cell]]) -> list[Body]:
    bodies: list[Body] = []
    nodes = {n for e in edges for n in e}
    for a, b in sorted(edges):
        ax, ay = BLOCK * np.array(a, dtype=float)
        bx, by = BLOCK * np.array(b, dtype=float)
        horizontal = ay == by
        for lo, hi, tex in (
            (
                (ax + 10, bx - 10, "road"),
                (ax + 7, ax + 10, "crosswalk"),
                (bx - 10, bx - 7, "crosswalk"),
            )
            if horizontal
            else (
                (ay + 10, by - 10, "road"),
                (ay + 7, ay + 10, "crosswalk"),
                (by - 10, by - 7, "crosswalk"),
            )
        ):
            if horizontal:
                c = [[lo, ay - KERB, 0], [hi, ay - KERB, 0], [hi, ay + KERB, 0], [lo, ay + KERB, 0]]
                uv = (
                    [[0, lo / 12], [0, hi / 12], [1, hi / 12], [1, lo / 12]]
                    if tex == "road"
                    else [
                        [(ay - KERB) / 4, lo / 3],
                        [(ay - KERB) / 4, hi / 3],
                        [(ay + KERB) / 4, hi / 3],
                        [(ay + KERB) / 4, lo / 3],
                    ]
                )
            else:
                c = [[ax - KERB, lo, 0], [ax + KERB, lo, 0], [ax + KERB, hi, 0], [ax - KERB, hi, 0]]
                uv = (
                    [[0, lo / 12], [1, lo / 12], [1, hi / 12], [0, hi / 12]]
                    if tex == "road"
                    else [
                        [(ax - KERB) / 4, lo / 3],
                        [(ax + KERB) / 4, lo / 3],
                        [(ax + KERB) / 4, hi / 3],
                        [(ax - KERB) / 4, hi / 3],
                    ]
                )
            bodies.append(Body("road", quad(c, uv, tex)))
    for n in sorted(nodes):
        x, y = BLOCK * np.array(n, dtype=float)
        c = [
            [x - KERB, y - KERB, 0],
            [x + KERB, y - KERB, 0],
            [x + KERB, y + KERB, 0],
            [x - KERB, y + KERB, 0],
        ]
        bodies.append(Body("road", quad(c, np.array(c)[:, :2] / 4.0, "asphalt")))
    return bodies


def _building(
    rng: np.random.Generator,
    centre: tuple[float, float],
    size: tuple[float, float],
) -> Body:
    kind = rng.choice(["brick", "concrete_facade", "glass_facade"], p=[0.45, 0.35, 0.2])
    floors = int(rng.integers(4, 13) if kind == "glass_facade" else rng.integers(2, 9))
    h = floors * (4.0 if kind == "glass_facade" else 3.5)
    tint = tuple(float(v) for v in rng.uniform(0.8, 1.05, 3))
    m = box(
        (size[0], size[1], h),
        str(kind),
        top="roof",
        tint=tint,
        uv_offset=(float(rng.integers(0, 4)) * 0.5, 0.0),
    )
    return Body(
        "building",
        m.transformed(np.eye(3), [centre[0], centre[1], 0.0]),
        extent=(size[0], size[1], h),
    )


def _row(rng: np.random.Generator, a: float, b: float) -> list[tuple[float, float]]:
    """Building spans (start, width) filling [a, b] with occasional gaps."""
    out, x = [], a
    while b - x > 6.0:
        w = min(float(rng.uniform(10.0, 24.0)), b - x)
        out.append((x, w))
        x += w + (float(rng.uniform(2.0, 6.0)) if rng.random() < 0.3 else 0.0)
    return out


def _block(rng: np.random.Generator, cell: Cell) -> list[Body]:
    x0, y0 = cell[0] * BLOCK, cell[1] * BLOCK
    x1, y1 = x0 + BLOCK, y0 + BLOCK
    slab = box((BLOCK - 2 * KERB, BLOCK - 2 * KERB, 0.15), "curb", top="sidewalk")
    bodies = [Body("sidewalk", slab.transformed(np.eye(3), [x0 + BLOCK / 2, y0 + BLOCK / 2, 0]))]
    lo, hi = x0 + FACADE, x1 - FACADE
    for start, w in _row(rng, lo, hi):  # south and north rows, full length
        for front, sign in ((y0 + FACADE, 1.0), (y1 - FACADE, -1.0)):
            depth, back = float(rng.uniform(10, 18)), float(rng.uniform(0, 1.5))
            bodies.append(
                _building(rng, (start + w / 2, front + sign * (back + depth / 2)), (w, depth))
            )
    for start, w in _row(rng, y0 + FACADE + 18.0, y1 - FACADE - 18.0):  # west and east rows
        for front, sign in ((x0 + FACADE, 1.0), (x1 - FACADE, -1.0)):
            depth, back = float(rng.uniform(10, 18)), float(rng.uniform(0, 1.5))
            bodies.append(
                _building(rng, (front + sign * (back + depth / 2), start + w / 2), (depth, w))
            )
    bodies += _furniture(rng, cell)
    return bodies


def _furniture(rng: np.random.Generator, cell: Cell) -> list[Body]:
    """Lights, trees, signs, benches and bins along the four kerbs of a block."""
    x0, y0 = cell[0] * BLOCK, cell[1] * BLOCK
    out: list[Body] = []
    inset = KERB + 0.6
    sides = [
        ((x0, y0 + inset), (1, 0)),
        ((x0, y0 + BLOCK - inset), (1, 0)),
        ((x0 + inset, y0), (0, 1)),
        ((x0 + BLOCK - inset, y0), (0, 1)),
    ]
    for (sx, sy), (dx, dy) in sides:
        u = 12.0 + float(rng.uniform(0, 4))
        while u < BLOCK - 12.0:
            x, y = sx + dx * u, sy + dy * u
            r = rng.random()
            if r < 0.45:
                kind, mesh = "tree", shapes.tree(rng)
            elif r < 0.7:
                kind, mesh = "pole", shapes.street_light()
            elif r < 0.8:
                kind, mesh = "sign", shapes.sign_post(rng)
            elif r < 0.9:
                kind, mesh = "bench", shapes.bench()
            else:
                kind, mesh = "bin", shapes.bin_()
            yaw = np.arctan2(dy, dx) + (np.pi / 2 if kind == "pole" else 0.0)
            out.append(Body(kind, mesh.transformed(euler_zyx_to_rot(yaw, 0, 0), [x, y, 0.15])))
            u += float(rng.uniform(8.0, 16.0))
    for cx, cy in ((x0, y0), (x0 + BLOCK, y0), (x0, y0 + BLOCK), (x0 + BLOCK, y0 + BLOCK)):
        x, y = cx + np.sign(x0 + BLOCK / 2 - cx) * inset, cy + np.sign(y0 + BLOCK / 2 - cy) * inset
        out.append(Body("pole", shapes.traffic_light().transformed(np.eye(3), [x, y, 0.15])))
    return out


def _parked(rng: np.random.Generator, edges: set[tuple[Cell, Cell]]) -> list[Body]:
    out = []
    for a, b in sorted(edges):
        ax, ay = BLOCK * np.array(a, dtype=float)
        horizontal = a[1] == b[1]
        for side in (-1.0, 1.0):
            u = 14.0 + float(rng.uniform(0, 3))
            while u < BLOCK - 14.0:
                if rng.random() < 0.8:
                    if horizontal:
                        p, yaw = [ax + u, ay + side * PARKING, 0.0], 0.0 if side < 0 else np.pi
                    else:
                        p, yaw = [ax + side * PARKING, ay + u, 0.0], np.pi / 2 * -side
                    T = se3(euler_zyx_to_rot(yaw + rng.normal(0, 0.02), 0, 0), p)
                    out.append(Body("car", shapes.car(rng), Still(T), shapes.CAR_EXTENT))
                u += float(rng.uniform(5.8, 7.5))
    return out


def _standing(rng: np.random.Generator, edges: set[tuple[Cell, Cell]]) -> list[Body]:
    out = []
    for a, b in sorted(edges):
        ax, ay = BLOCK * np.array(a, dtype=float)
        for _ in range(int(rng.integers(2, 6))):
            u, side = float(rng.uniform(12, BLOCK - 12)), float(rng.choice([-1.0, 1.0]))
            # waiting at the kerb or by a shop window: clear of the walkers' 8.5-10.3 m band
            d = side * float(
                rng.uniform(7.95, 8.3) if rng.random() < 0.5 else rng.uniform(10.45, 10.85)
            )
            p = [ax + u, ay + d, 0.15] if a[1] == b[1] else [ax + d, ay + u, 0.15]
            T = se3(euler_zyx_to_rot(rng.uniform(-np.pi, np.pi), 0, 0), p)
            out.append(Body("pedestrian", shapes.person(rng), Still(T), shapes.PERSON_EXTENT))
    return out


def _ring(cell: Cell, d: float) -> Path:
    """A closed walk round a block's pavement, ``d`` metres from the street centre lines."""
    radius, clothoid = 1.5, 0.5
    ex, _ = turn_displacement(np.pi / 2, radius, clothoid)
    side = BLOCK - 2 * d - 2 * ex
    pb = PathBuilder(x=cell[0] * BLOCK + d + ex, y=cell[1] * BLOCK + d, theta=0.0)
    for _ in range(4):
        pb.straight(side).turn(np.pi / 2, radius, clothoid)
    return pb.build(closed=True)


def _movers(
    rng: np.random.Generator, route: Route, ego: SplineTrajectory, seconds: float, cells: list[Cell]
) -> list[Body]:
    path, prof = route.path, route.profile
    s_at = lambda t: float(prof.evaluate(np.array([t]))[0][0])  # noqa: E731
    out = [
        Body(
            "car",
            shapes.car(rng),
            AlongPath(
                path, Following(prof, float(rng.uniform(1.2, 1.8)), float(rng.uniform(8.0, 10.0)))
            ),
            shapes.CAR_EXTENT,
        )
    ]
    t = float(rng.uniform(-2.0, 2.0))
    while t < seconds + 5.0:  # oncoming cars, meeting the ego at time t
        v = float(rng.uniform(7.0, 12.0))
        motion = AlongPath(path, ConstantSpeed(s_at(t) + v * t, -v), offset=2 * LANE, reverse=True)
        out.append(Body("car", shapes.car(rng), motion, shapes.CAR_EXTENT))
        t += float(rng.uniform(3.0, 7.0))
    for direction, offset in ((1.0, -2.5), (-1.0, 2 * LANE + 4.25)):  # cyclists both ways
        t = float(rng.uniform(0.0, 8.0))
        while t < seconds + 10.0:
            v = float(rng.uniform(3.5, 6.0))
            motion = AlongPath(
                path,
                ConstantSpeed(s_at(t) - direction * v * t, direction * v),
                offset=offset,
                reverse=direction < 0,
            )
            out.append(Body("cyclist", shapes.cyclist(rng), motion, shapes.CYCLIST_EXTENT))
            t += float(rng.uniform(6.0, 14.0))
    ego_xy = ego.poses(np.arange(0.0, seconds + 1.0, 1.0))[:, :2, 3]
    for cell in _cells_near(ego_xy, 25.0):
        if cell not in cells:
            continue
        for _ in range(int(rng.integers(5, 10))):
            ring = _ring(cell, float(rng.uniform(8.5, 10.3)))
            v = float(rng.uniform(1.0, 1.6)) * float(rng.choice([-1.0, 1.0]))
            motion = AlongPath(
                ring,
                ConstantSpeed(float(rng.uniform(0, ring.total_length)), v),
                height=0.15,
                reverse=v < 0,
            )
            out.append(Body("pedestrian", shapes.person(rng), motion, shapes.PERSON_EXTENT))
    return out


def _reflectors(edges: set[tuple[Cell, Cell]]) -> NDArray[np.float64]:
    planes = {(0.0, 0.0, 1.0, 0.0)}
    for a, b in edges:
        ax, ay = BLOCK * np.array(a, dtype=float)
        for s in (-1.0, 1.0):
            planes.add(
                (0.0, 1.0, 0.0, ay + s * FACADE)
                if a[1] == b[1]
                else (1.0, 0.0, 0.0, ax + s * FACADE)
            )
    return np.array(sorted(planes), dtype=np.float64)


def build_urban(config: SimConfig, rng: np.random.Generator) -> Scene:
    """The street world of one car drive."""
    route = plan_route(rng, config.seconds)
    ego = car_trajectory(route.path, route.profile, config.seconds)
    ego_xy = ego.poses(np.arange(0.0, config.seconds + 1.0, 0.5))[:, :2, 3]
    cells = _cells_near(ego_xy, 100.0)
    edges = _edges(cells)
    lo, hi = ego_xy.min(0) - 400.0, ego_xy.max(0) + 400.0
    ground = quad(
        [
            [lo[0], lo[1], -0.02],
            [hi[0], lo[1], -0.02],
            [hi[0], hi[1], -0.02],
            [lo[0], hi[1], -0.02],
        ],
        [
            [lo[0] / 5, lo[1] / 5],
            [hi[0] / 5, lo[1] / 5],
            [hi[0] / 5, hi[1] / 5],
            [lo[0] / 5, hi[1] / 5],
        ],
        "grass",
    )
    world = [Body("ground", ground), *_roads(edges)]
    for cell in cells:
        world += _block(rng, cell)
    moving = _movers(rng, route, ego, config.seconds, cells)
    still = _parked(rng, edges) + _standing(rng, edges)
    rig = config.resolved_rig
    times = np.arange(0.0, config.seconds, 0.25)
    size = (config.camera.width, config.camera.height)
    K, T_bc = config.camera.intrinsics(), rig.camera.transform(optical=True)
    w_moving = visibility(moving, ego, T_bc, K, size, times)
    w_still = visibility(still, ego, T_bc, K, size, times)
    keep_moving, keep_still = select_targets(
        moving, still, w_moving, w_still, config.dynamic_share, rng
    )
    return Scene("urban-car", tuple(world + keep_still + keep_moving), ego, _reflectors(edges))
