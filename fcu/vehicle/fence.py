"""The geofence: the parameter fence around home (``GF_MAX_HOR_DIST``, ``GF_MAX_VER_DIST``;
0 = off) and the fence plan a ground station uploads (inclusion and exclusion polygons and
circles, in latitude and longitude, turned into the local frame here). Plain geometry in
the world north-west-up frame, metres.

Which of the three count is ``GF_TYPE`` (ArduPilot's ``FENCE_TYPE``): 1 the ceiling, 2 the
distance from home, 4 the fence plan; all of them by default.

A point is inside when it is within the parameter limits, inside at least one inclusion
shape (if the plan has any) and outside every exclusion shape, as PX4 decides it. Polygon
and circle fences are two-dimensional, as in PX4; the altitude limit is
``GF_MAX_VER_DIST``.

What the commander does with it (``fcu.vehicle.commander``): targets outside are refused,
a mission whose legs leave it does not start, and a breach, predicted from the braking
distance of the reference when ``GF_PREDICT`` is on (so a vehicle flying at the fence
stops before it), triggers ``GF_ACTION``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from .. import frames
from ..control.params import ParamSet
from .plans import Cmd, PlanItem

#: how far (m) a point may lie beyond a geofence limit and still count as inside (rounding)
FENCE_TOLERANCE_M = 1e-6
#: a point put back inside lies this far (m) within the boundary
INSIDE_MARGIN_M = 0.05
#: legs are checked at points this far apart (m), and at their ends
LEG_STEP_M = 0.5


@dataclasses.dataclass(frozen=True)
class Polygon:
    inclusion: bool
    vertices_m: tuple[tuple[float, float], ...]  # world NWU (x north, y west)

    def contains(self, x: float, y: float) -> bool:
        """Ray casting (even-odd), the boundary counted as inside."""
        inside = False
        v = self.vertices_m
        for i in range(len(v)):
            (x1, y1), (x2, y2) = v[i], v[(i + 1) % len(v)]
            if _segment_distance(x, y, x1, y1, x2, y2)[0] <= FENCE_TOLERANCE_M:
                return True
            if (y1 > y) != (y2 > y):
                x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
                if x < x_cross:
                    inside = not inside
        return inside

    def nearest_edge_point(self, x: float, y: float) -> tuple[float, float]:
        best = (math.inf, x, y)
        v = self.vertices_m
        for i in range(len(v)):
            (x1, y1), (x2, y2) = v[i], v[(i + 1) % len(v)]
            d, px, py = _segment_distance(x, y, x1, y1, x2, y2)
            if d < best[0]:
                best = (d, px, py)
        return best[1], best[2]


@dataclasses.dataclass(frozen=True)
class Circle:
    inclusion: bool
    center_m: tuple[float, float]
    radius_m: float

    def contains(self, x: float, y: float) -> bool:
        return math.hypot(x - self.center_m[0], y - self.center_m[1]) <= self.radius_m + FENCE_TOLERANCE_M

    def nearest_edge_point(self, x: float, y: float) -> tuple[float, float]:
        cx, cy = self.center_m
        d = math.hypot(x - cx, y - cy)
        if d == 0.0:
            return cx + self.radius_m, cy
        return cx + (x - cx) * self.radius_m / d, cy + (y - cy) * self.radius_m / d


def _segment_distance(x: float, y: float, x1: float, y1: float, x2: float,
                      y2: float) -> tuple[float, float, float]:
    """Distance from (x, y) to the segment, and the segment's nearest point."""
    dx, dy = x2 - x1, y2 - y1
    n2 = dx * dx + dy * dy
    t = 0.0 if n2 == 0.0 else max(0.0, min(1.0, ((x - x1) * dx + (y - y1) * dy) / n2))
    px, py = x1 + t * dx, y1 + t * dy
    return math.hypot(x - px, y - py), px, py


Shape = Polygon | Circle


def shapes_from_plan(items: Sequence[PlanItem], geo: frames.GeoFrame) -> tuple[Shape, ...]:
    """The fence plan's polygons and circles in the local frame (the plan is checked at upload)."""
    out: list[Shape] = []
    i = 0
    while i < len(items):
        item = items[i]
        x, y, _ = geo.nwu_from_lla(item.lat_deg, item.lon_deg, geo.origin_lla[2])
        if item.command in (Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            n = int(item.param1)
            vertices = []
            for vertex in items[i : i + n]:
                vx, vy, _ = geo.nwu_from_lla(vertex.lat_deg, vertex.lon_deg, geo.origin_lla[2])
                vertices.append((vx, vy))
            out.append(Polygon(item.command == Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, tuple(vertices)))
            i += n
            continue
        if item.command in (Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION):
            out.append(Circle(item.command == Cmd.NAV_FENCE_CIRCLE_INCLUSION, (x, y), float(item.param1)))
        i += 1
    return tuple(out)


class Geofence:
    """Both fences, as the commander asks about them."""

    def __init__(self) -> None:
        self.shapes: tuple[Shape, ...] = ()

    def load(self, items: Sequence[PlanItem], geo: frames.GeoFrame | None) -> None:
        self.shapes = shapes_from_plan(items, geo) if geo is not None else ()

    def active(self, params: ParamSet) -> bool:
        hor, ver, shapes = _kinds(params)
        return (shapes and bool(self.shapes)) or hor > 0 or ver > 0

    @staticmethod
    def ceiling_m(params: ParamSet) -> float:
        """The ceiling above home (m; 0: none counts)."""
        return _kinds(params)[1]

    def violation(self, point: tuple[float | None, float | None, float | None], home_m: tuple[float, float, float],
                  params: ParamSet) -> str | None:
        """Why ``point`` lies outside (None: inside, or no fence). A None coordinate is not checked."""
        hor, ver, use_shapes = _kinds(params)
        if hor <= 0 and ver <= 0 and not (use_shapes and self.shapes):
            return None  # (no fence: what the commander asks at every setpoint and update)
        hx, hy, hz = home_m
        x, y, z = point
        if ver > 0 and z is not None and z - hz > ver + FENCE_TOLERANCE_M:
            return f"above the geofence ({ver:g} m above home)"
        if x is None or y is None:
            return None
        if hor > 0 and math.hypot(x - hx, y - hy) > hor + FENCE_TOLERANCE_M:
            return f"outside the geofence ({hor:g} m from home)"
        if not use_shapes:
            return None
        inclusions = [s for s in self.shapes if s.inclusion]
        if inclusions and not any(s.contains(x, y) for s in inclusions):
            return "outside the geofence (its inclusion zones)"
        for k, shape in enumerate(self.shapes):
            if not shape.inclusion and shape.contains(x, y):
                kind = "polygon" if isinstance(shape, Polygon) else "circle"
                return f"inside an exclusion {kind} of the geofence (fence shape {k})"
        return None

    def leg_violation(self, a: tuple[float, float, float], b: tuple[float, float, float],
                      home_m: tuple[float, float, float], params: ParamSet) -> str | None:
        """Why the straight leg from ``a`` to ``b`` leaves the fence (None: it does not)."""
        n = max(1, int(math.ceil(math.dist(a, b) / LEG_STEP_M)))
        for k in range(n + 1):
            t = k / n
            p = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]))
            where = self.violation(p, home_m, params)
            if where is not None:
                return where
        return None

    def nearest_inside(self, point: tuple[float, float, float], home_m: tuple[float, float, float],
                       params: ParamSet) -> tuple[float, float, float]:
        """A point of the fence near ``point``, just inside (itself when inside)."""
        x, y, z = point
        hx, hy, hz = home_m
        hor, ver, _ = _kinds(params)
        if ver > 0 and z - hz > ver:
            z = hz + ver
        d = math.hypot(x - hx, y - hy)
        if hor > 0 and d > hor:
            x, y = hx + (x - hx) * hor / d, hy + (y - hy) * hor / d
        for _ in range(4):  # the nearest boundary of what is violated, then inwards (shapes may meet)
            if self.violation((x, y, z), home_m, params) is None:
                break
            inclusions = [s for s in self.shapes if s.inclusion]
            if inclusions and not any(s.contains(x, y) for s in inclusions):
                candidates = [(s, s.nearest_edge_point(x, y)) for s in inclusions]
                shape, (ex, ey) = min(candidates, key=lambda c: math.hypot(c[1][0] - x, c[1][1] - y))
            else:
                shape = next(s for s in self.shapes if not s.inclusion and s.contains(x, y))
                ex, ey = shape.nearest_edge_point(x, y)
            x, y = _nudge(shape, ex, ey)
        return (x, y, z)


#: GF_TYPE's bits (ArduPilot's FENCE_TYPE)
TYPE_CEILING, TYPE_CIRCLE, TYPE_PLAN = 1, 2, 4


def _kinds(params: ParamSet) -> tuple[float, float, bool]:
    """The fences that count: the distance from home and the ceiling (m, 0 off), and
    whether the fence plan's shapes do (``GF_ENABLE``, ``GF_TYPE``). A parameter set is
    immutable: the answer for the last one asked is kept (the commander asks every update)."""
    global _last_kinds
    last = _last_kinds  # (one read: another thread may replace it)
    if params is last[0]:
        return last[1]
    if not params["GF_ENABLE"]:
        kinds = (0.0, 0.0, False)
    else:
        bits = int(params["GF_TYPE"])
        kinds = (params["GF_MAX_HOR_DIST"] if bits & TYPE_CIRCLE else 0.0,
                 params["GF_MAX_VER_DIST"] if bits & TYPE_CEILING else 0.0, bool(bits & TYPE_PLAN))
    _last_kinds = (params, kinds)
    return kinds


_last_kinds: tuple[ParamSet | None, tuple[float, float, bool]] = (None, (0.0, 0.0, False))


def _nudge(shape: Shape, x: float, y: float) -> tuple[float, float]:
    """A boundary point moved INSIDE_MARGIN_M to the allowed side of ``shape``."""
    for angle in range(0, 360, 15):
        a = math.radians(angle)
        px, py = x + INSIDE_MARGIN_M * math.cos(a), y + INSIDE_MARGIN_M * math.sin(a)
        if shape.contains(px, py) == shape.inclusion and (
                not isinstance(shape, Polygon)
                or min(_segment_distance(px, py, *shape.vertices_m[i], *shape.vertices_m[(i + 1) % len(
                    shape.vertices_m)])[0] for i in range(len(shape.vertices_m))) >= 0.5 * INSIDE_MARGIN_M):
            return px, py
    return x, y
