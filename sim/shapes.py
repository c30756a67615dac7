"""Meshes of the actors and street furniture, in their own frame (x forward, z up, on z = 0)."""

from __future__ import annotations

import numpy as np

from sim.mesh import Mesh, blob, box, cylinder

CAR_EXTENT = (4.4, 1.8, 1.55)
PERSON_EXTENT = (0.45, 0.5, 1.75)
CYCLIST_EXTENT = (1.75, 0.5, 1.75)
CART_EXTENT = (1.2, 0.7, 1.05)


def _at(mesh: Mesh, x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Mesh:
    c, s = np.cos(yaw), np.sin(yaw)
    return mesh.transformed([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], [x, y, z])


def _tint(rng: np.random.Generator, low: float = 0.15, high: float = 1.0) -> tuple[float, ...]:
    return tuple(float(v) for v in rng.uniform(low, high, 3))


def car(rng: np.random.Generator) -> Mesh:
    """A saloon: body, cabin with windows, four wheels (~60 triangles)."""
    paint = _tint(rng, 0.1, 0.95)
    parts = [
        _at(box((4.4, 1.8, 0.75), "car_body", top="car_body", tint=paint, ends="car_end"), z=0.25),
        _at(box((2.3, 1.6, 0.55), "car_glass", top="car_body", tint=paint), x=-0.25, z=1.0),
    ]
    for x in (-1.35, 1.35):
        for y in (-0.8, 0.8):
            parts.append(_at(box((0.62, 0.24, 0.62), "metal", tint=(0.15, 0.15, 0.15)), x, y))
    return Mesh.concat(parts)


def person(rng: np.random.Generator) -> Mesh:
    """Legs, torso, head; about 1.55-1.9 m tall."""
    k = float(rng.uniform(0.88, 1.08))
    top = _tint(rng, 0.1, 0.9)
    legs = (0.15, 0.17, 0.3) if rng.random() < 0.6 else _tint(rng, 0.1, 0.6)
    return Mesh.concat(
        [
            box((0.24, 0.34, 0.85 * k), "clothing", tint=legs),
            _at(box((0.28, 0.46, 0.6 * k), "clothing", top="clothing", tint=top), z=0.85 * k),
            _at(box((0.21, 0.19, 0.24 * k), "skin", top="skin"), z=1.47 * k),
        ]
    )


def cyclist(rng: np.random.Generator) -> Mesh:
    """A bicycle with its rider."""
    rider = person(rng).transformed(np.eye(3), [-0.1, 0.0, 0.45])
    frame = _tint(rng, 0.2, 1.0)
    return Mesh.concat(
        [
            _at(box((0.66, 0.06, 0.66), "metal", tint=(0.1, 0.1, 0.1)), x=0.55),
            _at(box((0.66, 0.06, 0.66), "metal", tint=(0.1, 0.1, 0.1)), x=-0.55),
            _at(box((1.1, 0.08, 0.12), "metal", tint=frame), z=0.55),
            rider,
        ]
    )


def cart(rng: np.random.Generator) -> Mesh:
    """A push cart: basket on a frame, handle."""
    tint = _tint(rng, 0.4, 1.0)
    return Mesh.concat(
        [
            _at(box((1.0, 0.65, 0.55), "metal", tint=tint), z=0.35),
            _at(box((1.0, 0.6, 0.05), "metal", top="wood"), z=0.3),
            _at(box((0.06, 0.6, 0.25), "metal", tint=(0.2, 0.2, 0.2)), x=-0.55, z=0.8),
            _at(box((0.9, 0.5, 0.3), "shelf", top="fabric", tint=_tint(rng, 0.3, 1.0)), z=0.9),
        ]
    )


def street_light() -> Mesh:
    """A 7 m lamp post with its head."""
    return Mesh.concat(
        [
            cylinder(0.11, 7.0, "metal", sides=6, tint=(0.5, 0.52, 0.55)),
            _at(box((1.2, 0.3, 0.2), "metal", top="metal", tint=(0.3, 0.3, 0.32)), x=0.5, z=6.9),
        ]
    )


def tree(rng: np.random.Generator) -> Mesh:
    """A trunk and a lumpy crown, 5-8 m tall."""
    h = float(rng.uniform(2.2, 3.2))
    r = float(rng.uniform(1.6, 2.6))
    crown = blob(
        (r, r, r * 0.9), "foliage", tint=_tint(rng, 0.75, 1.0), seed=int(rng.integers(1 << 30))
    )
    return Mesh.concat(
        [
            cylinder(0.2, h + 0.5, "bark", sides=6),
            crown.transformed(np.eye(3), [0.0, 0.0, h + r * 0.8]),
        ]
    )


def sign_post(rng: np.random.Generator) -> Mesh:
    """A post with a square sign plate."""
    return Mesh.concat(
        [
            cylinder(0.05, 2.6, "metal", sides=4),
            _at(
                box((0.05, 0.7, 0.7), "sign", top="metal"),
                z=2.2,
                yaw=float(rng.choice([0.0, np.pi])),
            ),
        ]
    )


def traffic_light() -> Mesh:
    """A pole with a signal head."""
    return Mesh.concat(
        [
            cylinder(0.1, 3.2, "metal", sides=6, tint=(0.25, 0.25, 0.25)),
            _at(box((0.3, 0.35, 0.95), "metal", top="metal", tint=(0.08, 0.08, 0.08)), z=3.2),
        ]
    )


def bench() -> Mesh:
    """A park bench."""
    return Mesh.concat(
        [
            _at(box((0.45, 1.6, 0.45), "wood", top="wood")),
            _at(box((0.08, 1.6, 0.45), "wood", top="wood"), x=-0.2, z=0.45),
        ]
    )


def bin_() -> Mesh:
    """A litter bin."""
    return cylinder(0.3, 0.9, "metal", sides=8, top="metal", tint=(0.2, 0.35, 0.25))
