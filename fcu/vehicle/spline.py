"""NAV_SPLINE_WAYPOINT, as ArduCopter flies it: a smooth curve from the previous waypoint to
this one instead of a straight leg, followed by a target point moving along it. Plain Python
on simulated time; the navigator asks :meth:`Spline.target` every update.

The curve is a cubic Hermite segment from the origin ``P0`` to the destination ``P1``
(world NWU, m) with the end tangents ArduCopter's waypoint navigator picks from the
neighbours:

* at the origin, the end tangent of the previous segment when that was a spline flown
  through (so consecutive splines join without a kink), else the chord ``P1 - P0``;
* at the destination, towards the next waypoint: ``P2 - P0`` when the next one is a spline
  too (a Catmull-Rom tangent), ``P2 - P1`` when it is a straight leg; the chord when the
  vehicle stops at ``P1`` (no next waypoint, a hold time, or no autocontinue).

Each tangent is scaled to the chord's length ``|P1 - P0|`` (a choice of ours: the curve then
bulges at most about a quarter of the chord, whatever the neighbours' distances).

The target moves along the curve by arc length at the cruise speed, capped by the
horizontal acceleration across the tightest bend (``v <= sqrt(a / kappa_max)``) and, ahead
of a following spline, slowing to that one's top speed by the end; speeding
up and slowing down under ``MPC_ACC_HOR`` and ``MPC_JERK_AUTO`` by the shaper's own 1-D law
(so the reference can follow it exactly), from the vehicle's own speed along the curve
where it joins it, and down to rest at ``P1`` where the vehicle stops there. Its velocity
and acceleration are the shaper's feed-forward, as for an orbit.
"""

from __future__ import annotations

import dataclasses
import math

from ..control import shaping

Vec = tuple[float, float, float]

#: the curve is tabulated at this many parameter steps (arc length, curvature)
SAMPLES = 64


def _add(*terms: tuple[float, Vec]) -> Vec:
    return (sum(k * v[0] for k, v in terms), sum(k * v[1] for k, v in terms), sum(k * v[2] for k, v in terms))


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _norm(a: Vec) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _scaled(direction: Vec, length: float) -> Vec:
    n = _norm(direction)
    if n < 1e-9:
        return (0.0, 0.0, 0.0)
    return (direction[0] * length / n, direction[1] * length / n, direction[2] * length / n)


def end_tangents(origin: Vec, destination: Vec, previous_tangent: Vec | None, next_point: Vec | None,
                 next_is_spline: bool) -> tuple[Vec, Vec]:
    """The tangents (m per unit parameter) at the origin and the destination, as the module
    says; ``next_point`` None: the vehicle stops at the destination."""
    chord = _sub(destination, origin)
    length = _norm(chord)
    start = _scaled(previous_tangent if previous_tangent is not None else chord, length)
    if next_point is None:
        end = chord
    elif next_is_spline:
        end = _scaled(_sub(next_point, origin), length)
    else:
        end = _scaled(_sub(next_point, destination), length)
    if _norm(start) < 1e-9:
        start = chord
    if _norm(end) < 1e-9:
        end = chord
    return start, end


@dataclasses.dataclass
class Spline:
    """One spline segment in progress (world NWU, SI units)."""

    origin_m: Vec
    destination_m: Vec
    start_tangent: Vec
    end_tangent: Vec
    cruise_m_s: float
    accel_m_s2: float
    jerk_m_s3: float
    #: the speed to pass the destination at: 0 stops there; the next spline's top speed
    end_speed_m_s: float
    t_s: float = math.nan  # when the target was last advanced
    s_m: float = 0.0  # the target's arc length along the curve
    speed_m_s: float = 0.0
    accel_along_m_s2: float = 0.0
    _u: list[float] = dataclasses.field(default_factory=list)  # the table: parameter ...
    _s: list[float] = dataclasses.field(default_factory=list)  # ... and arc length there

    def __post_init__(self) -> None:
        self._u = [i / SAMPLES for i in range(SAMPLES + 1)]
        self._s = [0.0]
        for a, b in zip(self._u, self._u[1:]):
            self._s.append(self._s[-1] + _norm(_sub(self.point(b), self.point(a))))
        kappa = max(self.curvature(u) for u in self._u)
        self.top_speed_m_s = min(self.cruise_m_s, math.sqrt(self.accel_m_s2 / kappa)) if kappa > 1e-9 \
            else self.cruise_m_s

    @property
    def length_m(self) -> float:
        return self._s[-1]

    @property
    def stop_at_end(self) -> bool:
        return self.end_speed_m_s <= 0.0

    @property
    def done(self) -> bool:
        return self.s_m >= self.length_m - 1e-6

    # -- the curve -----------------------------------------------------------------------
    def point(self, u: float) -> Vec:
        u2, u3 = u * u, u * u * u
        return _add((2 * u3 - 3 * u2 + 1, self.origin_m), (u3 - 2 * u2 + u, self.start_tangent),
                    (-2 * u3 + 3 * u2, self.destination_m), (u3 - u2, self.end_tangent))

    def derivative(self, u: float) -> Vec:
        u2 = u * u
        return _add((6 * u2 - 6 * u, self.origin_m), (3 * u2 - 4 * u + 1, self.start_tangent),
                    (-6 * u2 + 6 * u, self.destination_m), (3 * u2 - 2 * u, self.end_tangent))

    def second_derivative(self, u: float) -> Vec:
        return _add((12 * u - 6, self.origin_m), (6 * u - 4, self.start_tangent),
                    (-12 * u + 6, self.destination_m), (6 * u - 2, self.end_tangent))

    def curvature(self, u: float) -> float:
        d, dd = self.derivative(u), self.second_derivative(u)
        speed = _norm(d)
        if speed < 1e-9:
            return 0.0
        cross = (d[1] * dd[2] - d[2] * dd[1], d[2] * dd[0] - d[0] * dd[2], d[0] * dd[1] - d[1] * dd[0])
        return _norm(cross) / speed ** 3

    def parameter(self, s_m: float) -> float:
        """The curve parameter at arc length ``s_m`` (linear in the table)."""
        s_m = min(max(s_m, 0.0), self.length_m)
        lo, hi = 0, SAMPLES
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self._s[mid] <= s_m:
                lo = mid
            else:
                hi = mid
        span = self._s[hi] - self._s[lo]
        k = (s_m - self._s[lo]) / span if span > 0 else 0.0
        return self._u[lo] + k * (self._u[hi] - self._u[lo])

    def unit_tangent(self, u: float) -> Vec:
        d = self.derivative(u)
        return _scaled(d, 1.0) if _norm(d) > 1e-9 else _scaled(_sub(self.destination_m, self.origin_m), 1.0)

    # -- the moving target ---------------------------------------------------------------
    def join(self, now_s: float, position_m: Vec, velocity_m_s: Vec) -> None:
        """Start the target where the vehicle is nearest the curve, at its speed along it
        (the speed law brings a faster one down)."""
        best = (math.inf, 0.0)
        for i in range(SAMPLES):  # the nearest point of the tabulated curve's chords
            a, b = self.point(self._u[i]), self.point(self._u[i + 1])
            ab = _sub(b, a)
            span = sum(x * x for x in ab)
            k = min(max(sum(x * y for x, y in zip(_sub(position_m, a), ab)) / span, 0.0), 1.0) if span > 0 else 0.0
            d = _norm(_sub(position_m, _add((1.0, a), (k, ab))))
            if d < best[0]:
                best = (d, self._s[i] + k * (self._s[i + 1] - self._s[i]))
        self.s_m = best[1]
        along = self.unit_tangent(self.parameter(self.s_m))
        self.continue_from(now_s, max(0.0, sum(a * b for a, b in zip(along, velocity_m_s))), 0.0)

    def continue_from(self, now_s: float, speed_m_s: float, accel_m_s2: float) -> None:
        """Start the target's speed law from this state (a spline flown through hands on its own)."""
        self.speed_m_s = speed_m_s
        self.accel_along_m_s2 = accel_m_s2
        self.t_s = now_s

    def target(self, now_s: float) -> tuple[Vec, Vec, Vec]:
        """The moving point at ``now_s``: position, velocity and acceleration (NWU)."""
        dt = max(0.0, now_s - self.t_s) if math.isfinite(self.t_s) else 0.0
        self.t_s = now_s
        if dt > 0.0:
            # the speed along the curve: the shaper's own 1-D channel law (jerk-limited), so
            # that the reference can follow the point exactly
            v_max, a_max, jerk = self.top_speed_m_s, self.accel_m_s2, self.jerk_m_s3
            left = self.length_m - self.s_m
            if self.stop_at_end:
                j = shaping.position_jerk(left, self.speed_m_s, self.accel_along_m_s2,
                                          v_max, v_max, a_max, a_max, jerk, dt)
            else:  # down to the end speed in time (at half the deceleration: room for the jerk)
                goal = min(v_max, math.sqrt(min(self.end_speed_m_s, v_max) ** 2 + a_max * left))
                j = shaping.velocity_jerk(goal, self.speed_m_s, self.accel_along_m_s2, a_max, a_max, jerk, dt)
            v, a = self.speed_m_s, self.accel_along_m_s2
            self.s_m = min(self.length_m, self.s_m + v * dt + a * dt * dt / 2.0 + j * dt ** 3 / 6.0)
            self.speed_m_s = max(0.0, v + a * dt + j * dt * dt / 2.0)
            self.accel_along_m_s2 = a + j * dt
            if self.done and self.stop_at_end:
                self.speed_m_s = self.accel_along_m_s2 = 0.0
        u = self.parameter(self.s_m)
        along = self.unit_tangent(u)
        d, dd = self.derivative(u), self.second_derivative(u)
        speed_u = _norm(d)
        # the acceleration across the curve: v^2 times the curvature vector (dd's part normal to d)
        if speed_u > 1e-9:
            normal = _sub(dd, _scaled(along, sum(x * y for x, y in zip(dd, along))))
            normal = (normal[0] / speed_u ** 2, normal[1] / speed_u ** 2, normal[2] / speed_u ** 2)
        else:
            normal = (0.0, 0.0, 0.0)
        v = self.speed_m_s
        velocity = (along[0] * v, along[1] * v, along[2] * v)
        acceleration = _add((self.accel_along_m_s2, along), (v * v, normal))
        return self.point(u), velocity, acceleration

    def end_direction(self) -> Vec:
        """The unit tangent at the destination (the next spline's start tangent)."""
        return self.unit_tangent(1.0)


__all__ = ["Spline", "end_tangents"]
