"""Triangle meshes of the world's primitives: boxes, cylinders, low-poly spheres, quads.

A mesh is a flat float32 array of triangle vertices, 12 columns each: position (3), normal (3),
texture coordinates (2), tint (3, multiplies the texture) and texture layer (1). Texture
coordinates are in tiles (world metres divided by the layer's tile size), so textures keep their
real scale on every face.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.textures import TILE_M, layer

F32 = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
COLUMNS = 12
Points = Sequence[Sequence[float]] | NDArray[Any]
WHITE = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Mesh:
    """Triangles as consecutive vertex triples, ``vertices`` (3T, 12) float32."""

    vertices: F32

    @property
    def triangles(self) -> int:
        """Number of triangles."""
        return len(self.vertices) // 3

    def transformed(self, R: ArrayLike, t: ArrayLike) -> Mesh:
        """The mesh moved by rotation ``R`` and translation ``t``."""
        R = np.asarray(R, dtype=np.float64)
        v = self.vertices.copy()
        v[:, 0:3] = (self.vertices[:, 0:3] @ R.T + np.asarray(t)).astype(np.float32)
        v[:, 3:6] = (self.vertices[:, 3:6] @ R.T).astype(np.float32)
        return Mesh(v)

    @staticmethod
    def concat(meshes: list[Mesh]) -> Mesh:
        """All triangles of ``meshes`` in one mesh."""
        if not meshes:
            return Mesh(np.zeros((0, COLUMNS), dtype=np.float32))
        return Mesh(np.concatenate([m.vertices for m in meshes], 0))


def quad(corners: Points, uv: Points, texture: str, tint: tuple[float, ...] = WHITE) -> Mesh:
    """Two triangles over four corners (counter-clockwise seen from the normal's side)."""
    c = np.asarray(corners, dtype=np.float64)
    tex = np.asarray(uv, dtype=np.float64)
    n = _normal(c[0], c[1], c[2])
    idx = [0, 1, 2, 0, 2, 3]
    out = np.empty((6, COLUMNS), dtype=np.float32)
    out[:, 0:3] = c[idx]
    out[:, 3:6] = n
    out[:, 6:8] = tex[idx]
    out[:, 8:11] = tint
    out[:, 11] = layer(texture)
    return Mesh(out)


def _tiles(texture: str, du: float, dv: float, u0: float = 0.0, v0: float = 0.0) -> NDArray:
    tu, tv = TILE_M[texture]
    return np.array(
        [[u0, v0], [u0 + du / tu, v0], [u0 + du / tu, v0 + dv / tv], [u0, v0 + dv / tv]]
    )


def box(
    size: ArrayLike,
    side: str,
    top: str | None = None,
    bottom: str | None = None,
    tint: tuple[float, ...] = WHITE,
    uv_offset: tuple[float, float] = (0.0, 0.0),
    ends: str | None = None,
) -> Mesh:
    """An axis-aligned box standing on z = 0, centred on the origin in x and y.

    ``side`` textures the four walls (``ends``, if given, the two facing +-x), ``top`` and
    ``bottom`` the horizontal faces (left open when None).
    """
    end = ends or side
    lx, ly, lz = (float(v) for v in np.asarray(size))
    x, y = lx / 2, ly / 2
    u0, v0 = uv_offset
    faces = [
        quad([[x, -y, 0], [x, y, 0], [x, y, lz], [x, -y, lz]], _tiles(end, ly, lz, u0), end, tint),
        quad(
            [[-x, y, 0], [-x, -y, 0], [-x, -y, lz], [-x, y, lz]],
            _tiles(end, ly, lz, u0 + 0.37 * (ends is None)),
            end,
            tint,
        ),
        quad(
            [[x, y, 0], [-x, y, 0], [-x, y, lz], [x, y, lz]],
            _tiles(side, lx, lz, u0 + 0.61),
            side,
            tint,
        ),
        quad(
            [[-x, -y, 0], [x, -y, 0], [x, -y, lz], [-x, -y, lz]],
            _tiles(side, lx, lz, u0 + 0.13),
            side,
            tint,
        ),
    ]
    if top:
        faces.append(
            quad(
                [[-x, -y, lz], [x, -y, lz], [x, y, lz], [-x, y, lz]],
                _tiles(top, lx, ly, u0, v0),
                top,
                tint,
            )
        )
    if bottom:
        faces.append(
            quad(
                [[-x, y, 0], [x, y, 0], [x, -y, 0], [-x, -y, 0]],
                _tiles(bottom, lx, ly, u0, v0),
                bottom,
                tint,
            )
        )
    return Mesh.concat(faces)


def cylinder(
    radius: float,
    height: float,
    texture: str,
    sides: int = 8,
    top: str | None = None,
    tint: tuple[float, ...] = WHITE,
) -> Mesh:
    """A vertical prism of ``sides`` faces standing on z = 0."""
    a = np.linspace(0.0, 2 * np.pi, sides + 1)
    tu, tv = TILE_M[texture]
    arc = 2 * np.pi * radius / sides
    faces = []
    for k in range(sides):
        p0 = [radius * np.cos(a[k]), radius * np.sin(a[k])]
        p1 = [radius * np.cos(a[k + 1]), radius * np.sin(a[k + 1])]
        corners = [[*p0, 0], [*p1, 0], [*p1, height], [*p0, height]]
        uv = [
            [k * arc / tu, 0],
            [(k + 1) * arc / tu, 0],
            [(k + 1) * arc / tu, height / tv],
            [k * arc / tu, height / tv],
        ]
        faces.append(quad(corners, uv, texture, tint))
    m = Mesh.concat(faces)
    if top:
        ring = np.stack([radius * np.cos(a[:-1]), radius * np.sin(a[:-1])], -1)
        tris = []
        for k in range(sides):
            q = ring[[k, (k + 1) % sides]]
            tri = np.array([[0, 0, height], [*q[0], height], [*q[1], height]])
            tris.append(_triangle(tri, tri[:, :2] / TILE_M[top][0], top, tint))
        m = Mesh.concat([m, *tris])
    return m


def _normal(a: NDArray, b: NDArray, c: NDArray) -> NDArray:
    """Unit normal of triangle a, b, c (counter-clockwise), without numpy's slow cross()."""
    u, v = b - a, c - a
    n = np.array([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])
    return n / np.sqrt(n @ n)


def _triangle(corners: NDArray, uv: NDArray, texture: str, tint: tuple[float, ...]) -> Mesh:
    n = _normal(corners[0], corners[1], corners[2])
    out = np.empty((3, COLUMNS), dtype=np.float32)
    out[:, 0:3] = corners
    out[:, 3:6] = n
    out[:, 6:8] = uv
    out[:, 8:11] = tint
    out[:, 11] = layer(texture)
    return Mesh(out)


_ICO_V = np.array(
    [
        [-1, 1.618, 0],
        [1, 1.618, 0],
        [-1, -1.618, 0],
        [1, -1.618, 0],
        [0, -1, 1.618],
        [0, 1, 1.618],
        [0, -1, -1.618],
        [0, 1, -1.618],
        [1.618, 0, -1],
        [1.618, 0, 1],
        [-1.618, 0, -1],
        [-1.618, 0, 1],
    ]
) / np.sqrt(1 + 1.618**2)
_ICO_F = [
    [0, 11, 5],
    [0, 5, 1],
    [0, 1, 7],
    [0, 7, 10],
    [0, 10, 11],
    [1, 5, 9],
    [5, 11, 4],
    [11, 10, 2],
    [10, 7, 6],
    [7, 1, 8],
    [3, 9, 4],
    [3, 4, 2],
    [3, 2, 6],
    [3, 6, 8],
    [3, 8, 9],
    [4, 9, 5],
    [2, 4, 11],
    [6, 2, 10],
    [8, 6, 7],
    [9, 8, 1],
]


def blob(radii: ArrayLike, texture: str, tint: tuple[float, ...] = WHITE, seed: int = 0) -> Mesh:
    """A lumpy icosahedron (tree crowns, bushes), centred on the origin."""
    rng = np.random.default_rng(seed)
    verts = _ICO_V * np.asarray(radii) * rng.uniform(0.85, 1.15, (12, 1))
    tri = verts[np.array(_ICO_F)]  # (20, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", n, tri.mean(1)) < 0
    tri[flip] = tri[flip, ::-1]
    n = np.where(flip[:, None], -n, n)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    out = np.empty((20, 3, COLUMNS), dtype=np.float32)
    out[..., 0:3] = tri
    out[..., 3:6] = n[:, None, :]
    out[..., 6] = (tri[..., 0] + tri[..., 1]) / TILE_M[texture][0]
    out[..., 7] = tri[..., 2] / TILE_M[texture][0]
    out[..., 8:11] = tint
    out[..., 11] = layer(texture)
    return Mesh(out.reshape(60, COLUMNS))
