"""Planar paths by arc length: straight lines, circular arcs and clothoids.

Curvature is piecewise linear in arc length ``s`` (a clothoid between a straight and an arc), so
heading is piecewise quadratic and exact; positions are the integral of the unit tangent, taken
with 16-point Gauss-Legendre quadrature per piece (machine precision for pieces that turn less
than ~2 rad). Beyond an open path's ends the path continues straight along its end tangents; a
closed path wraps around.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.errors import SimConfigError

FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


@dataclass(frozen=True)
class Path:
    """A chain of pieces; piece ``i`` starts at arc length ``s0[i]``."""

    s0: FloatArray
    length: FloatArray
    kappa0: FloatArray
    kappa1: FloatArray
    theta0: FloatArray
    x0: FloatArray
    y0: FloatArray
    closed: bool = False

    @property
    def total_length(self) -> float:
        """Arc length of the whole path (m)."""
        return float(self.s0[-1] + self.length[-1])

    def _locate(self, s: ArrayLike) -> tuple[NDArray[np.intp], FloatArray]:
        s = np.asarray(s, dtype=np.float64)
        if self.closed:
            s = np.mod(s, self.total_length)
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.s0) - 1)
        return i, s - self.s0[i]

    def _clamped(self, i: NDArray[np.intp], u: FloatArray) -> FloatArray:
        """``u`` limited to the piece, so that outside an open path heading stays constant."""
        return np.clip(u, 0.0, self.length[i])

    def heading(self, s: ArrayLike) -> FloatArray:
        """Tangent direction (rad, continuous, not wrapped)."""
        i, u = self._locate(s)
        uc = self._clamped(i, u)
        k0, dk = self.kappa0[i], (self.kappa1[i] - self.kappa0[i]) / self.length[i]
        return self.theta0[i] + k0 * uc + 0.5 * dk * uc**2

    def curvature(self, s: ArrayLike) -> FloatArray:
        """Signed curvature (1/m, + turns left); zero beyond an open path's ends."""
        i, u = self._locate(s)
        k0, dk = self.kappa0[i], (self.kappa1[i] - self.kappa0[i]) / self.length[i]
        inside = (u >= 0.0) & (u <= self.length[i])
        return np.where(inside, k0 + dk * np.clip(u, 0.0, self.length[i]), 0.0)

    def curvature_rate(self, s: ArrayLike) -> FloatArray:
        """d(curvature)/ds (1/m²)."""
        i, u = self._locate(s)
        dk = (self.kappa1[i] - self.kappa0[i]) / self.length[i]
        return np.where((u >= 0.0) & (u <= self.length[i]), dk, 0.0)

    def position(self, s: ArrayLike) -> FloatArray:
        """Points (..., 2) at arc lengths ``s``."""
        i, u = self._locate(s)
        uc = self._clamped(i, u)
        x, y = _integrate(self.theta0[i], self.kappa0[i], self.kappa1[i], self.length[i], uc)
        th = self.heading(s)
        extra = u - uc  # straight continuation outside an open path
        return np.stack(
            [self.x0[i] + x + extra * np.cos(th), self.y0[i] + y + extra * np.sin(th)], -1
        )

    def frame(self, s: ArrayLike, offset: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """Position (..., 2) of the parallel curve ``offset`` metres to the left, and heading."""
        th = self.heading(s)
        p = self.position(s)
        if offset:
            p = p + offset * np.stack([-np.sin(th), np.cos(th)], -1)
        return p, th


def _integrate(
    theta0: FloatArray, k0: FloatArray, k1: FloatArray, length: FloatArray, u: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Integral of the unit tangent from a piece's start to ``u`` along it."""
    u = np.asarray(u, dtype=np.float64)
    v = 0.5 * u[..., None] * (_GL_X + 1.0)  # (..., 16) quadrature nodes on [0, u]
    dk = ((k1 - k0) / length)[..., None]
    th = theta0[..., None] + k0[..., None] * v + 0.5 * dk * v**2
    w = 0.5 * u[..., None] * _GL_W
    return np.sum(w * np.cos(th), -1), np.sum(w * np.sin(th), -1)


@dataclass
class PathBuilder:
    """Appends pieces from a start pose; :meth:`build` freezes them into a :class:`Path`."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    _pieces: list[tuple[float, float, float]] = field(default_factory=list)

    def piece(self, length: float, kappa0: float, kappa1: float) -> PathBuilder:
        """A piece whose curvature goes linearly from ``kappa0`` to ``kappa1``."""
        if not length > 0:
            raise SimConfigError(f"path piece length must be positive, got {length}")
        self._pieces.append((float(length), float(kappa0), float(kappa1)))
        return self

    def straight(self, length: float) -> PathBuilder:
        """A straight line."""
        return self.piece(length, 0.0, 0.0)

    def turn(self, angle: float, radius: float, clothoid: float) -> PathBuilder:
        """Clothoid in, circular arc, clothoid out: turns by ``angle`` (rad, + left)."""
        kappa = np.sign(angle) / radius
        arc = abs(angle) * radius - clothoid
        if arc <= 0:
            raise SimConfigError(f"turn of {angle} rad too short for clothoids of {clothoid} m")
        self.piece(clothoid, 0.0, kappa).piece(arc, kappa, kappa).piece(clothoid, kappa, 0.0)
        return self

    def build(self, closed: bool = False) -> Path:
        """The path of the pieces appended so far."""
        if not self._pieces:
            raise SimConfigError("a path needs at least one piece")
        n = len(self._pieces)
        length, k0, k1 = (np.array(c, dtype=np.float64) for c in zip(*self._pieces, strict=True))
        s0, th0, x0, y0 = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        s, th, x, y = 0.0, self.theta, self.x, self.y
        for i in range(n):
            s0[i], th0[i], x0[i], y0[i] = s, th, x, y
            dx, dy = _integrate(
                th0[i : i + 1], k0[i : i + 1], k1[i : i + 1], length[i : i + 1], length[i : i + 1]
            )
            s += length[i]
            th += 0.5 * (k0[i] + k1[i]) * length[i]
            x, y = x + float(dx[0]), y + float(dy[0])
        return Path(s0, length, k0, k1, th0, x0, y0, closed)


def turn_displacement(angle: float, radius: float, clothoid: float) -> tuple[float, float]:
    """How far a turn advances along its entry heading, and sideways, from its start."""
    path = PathBuilder().turn(angle, radius, clothoid).build()
    end = path.position(np.array([path.total_length]))[0]
    return float(end[0]), float(end[1])
