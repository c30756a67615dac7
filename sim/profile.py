"""Speed along a path over time: holds and smooth speed changes with bounded acceleration and jerk.

A change from ``v0`` to ``v1`` over ``T`` seconds follows the quintic "smootherstep"
``v = v0 + (v1 - v0) S(u)``, ``S(u) = 10u³ - 15u⁴ + 6u⁵``, ``u = t/T``: acceleration and jerk are
zero at both ends, peak acceleration is ``1.875 |Δv|/T`` and peak jerk ``5.77 |Δv|/T²``, and the
distance covered is exactly ``(v0 + v1) T / 2``. Arc length, speed, acceleration and jerk are all
closed-form.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from sim.errors import SimConfigError

FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
PEAK_ACCEL = 1.875  # max S'(u)
PEAK_JERK = 10.0 / np.sqrt(3.0)  # max |S''(u)|


@dataclass(frozen=True)
class SpeedProfile:
    """Pieces ``i``: start time ``t0``, duration, arc length at start, speeds at both ends."""

    t0: FloatArray
    duration: FloatArray
    s0: FloatArray
    v0: FloatArray
    v1: FloatArray

    @property
    def end_time(self) -> float:
        """When the last piece ends (afterwards the last speed is held)."""
        return float(self.t0[-1] + self.duration[-1])

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Arc length, speed, acceleration and jerk at times ``t`` (s).

        Before the first piece the first speed is held, after the last the last one.
        """
        t = np.asarray(t, dtype=np.float64)
        i = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, len(self.t0) - 1)
        T, v0, dv = self.duration[i], self.v0[i], self.v1[i] - self.v0[i]
        tau = t - self.t0[i]
        u = np.clip(tau / T, 0.0, 1.0)
        S = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
        dS = 30.0 * u**2 * (1.0 - u) ** 2
        ddS = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
        intS = u**4 * (2.5 + u * (-3.0 + u))  # ∫_0^u S
        inside = (tau >= 0.0) & (tau <= T)
        s = self.s0[i] + v0 * np.clip(tau, 0.0, T) + dv * T * intS
        s = s + np.where(tau > T, (tau - T) * self.v1[i], 0.0) + np.where(tau < 0.0, tau * v0, 0.0)
        v = v0 + dv * S
        a = np.where(inside, dv * dS / T, 0.0)
        j = np.where(inside, dv * ddS / T**2, 0.0)
        return s, v, a, j


def change_duration(v0: float, v1: float, accel: float, jerk: float) -> float:
    """Shortest smootherstep duration for ``v0 -> v1`` within the acceleration and jerk bounds."""
    dv = abs(v1 - v0)
    return max(PEAK_ACCEL * dv / accel, float(np.sqrt(PEAK_JERK * dv / jerk)), 1e-3)


@dataclass
class ProfileBuilder:
    """Appends holds and changes; keeps the running time, arc length and speed."""

    accel: float = 2.0
    decel: float = 3.0
    jerk: float = 2.5
    t: float = 0.0
    s: float = 0.0
    v: float = 0.0
    _pieces: list[tuple[float, float, float, float, float]] = field(default_factory=list)

    def _append(self, duration: float, v1: float) -> None:
        self._pieces.append((self.t, duration, self.s, self.v, v1))
        self.t += duration
        self.s += 0.5 * (self.v + v1) * duration
        self.v = v1

    def hold(self, duration: float) -> ProfileBuilder:
        """Keep the current speed for ``duration`` seconds."""
        if duration > 0:
            self._append(duration, self.v)
        return self

    def change(self, v1: float) -> ProfileBuilder:
        """Go to speed ``v1`` as fast as the bounds allow."""
        if abs(v1 - self.v) > 1e-9:
            limit = self.accel if v1 > self.v else self.decel
            self._append(change_duration(self.v, v1, limit, self.jerk), v1)
        return self

    def distance_of_change(self, v1: float) -> float:
        """Arc length a :meth:`change` to ``v1`` would cover from the current speed."""
        if abs(v1 - self.v) <= 1e-9:
            return 0.0
        limit = self.accel if v1 > self.v else self.decel
        return 0.5 * (self.v + v1) * change_duration(self.v, v1, limit, self.jerk)

    def cover(self, distance: float, v_end: float, v_cruise: float) -> ProfileBuilder:
        """Cover exactly ``distance`` metres, ending at ``v_end``, no faster than ``v_cruise``.

        The peak speed is the highest one that fits; if even a direct change does not fit, the
        change is stretched or squeezed to the distance (harder braking than the bound).
        """
        if distance <= 0:
            raise SimConfigError(f"profile distance must be positive, got {distance}")
        v_in = self.v

        def need(v_peak: float) -> float:
            up = _distance(v_in, v_peak, self.accel if v_peak > v_in else self.decel, self.jerk)
            down = _distance(v_peak, v_end, self.decel if v_peak > v_end else self.accel, self.jerk)
            return up + down

        lo = max(v_in, v_end)
        if need(lo) > distance:
            avg = 0.5 * (v_in + v_end)
            if avg <= 0:
                raise SimConfigError("cannot cover a distance while standing still")
            self._append(distance / avg, v_end)
            return self
        hi = max(v_cruise, lo)
        if need(hi) > distance:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if need(mid) <= distance else (lo, mid)
            hi = lo
        self.change(hi)
        rest = distance - need(hi)
        if hi > 0 and rest > 0:
            self.hold(rest / hi)
        return self.change(v_end)

    def build(self) -> SpeedProfile:
        """The profile of the pieces appended so far."""
        if not self._pieces:
            self._append(1.0, self.v)
        cols = [np.array(c, dtype=np.float64) for c in zip(*self._pieces, strict=True)]
        return SpeedProfile(*cols)


def _distance(v0: float, v1: float, limit: float, jerk: float) -> float:
    if abs(v1 - v0) <= 1e-9:
        return 0.0
    return 0.5 * (v0 + v1) * change_duration(v0, v1, limit, jerk)
