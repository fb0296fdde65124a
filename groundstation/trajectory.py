"""Trajectories a ground station streams as MAVLink position setpoints with feed-forward.

Frames and units
----------------
Everything here is in MAVLink's **LOCAL_NED** frame: north, east, down in metres,
relative to the trajectory's own origin (0, 0, 0). The ground station places that
origin at the vehicle's LOCAL_NED position (or wherever it means the trajectory to
start) and adds it before sending. Velocity is m/s and acceleration m/s^2 in the same
axes (the SET_POSITION_TARGET_LOCAL_NED feed-forward). Yaw is the NED heading in rad:
0 = north, positive clockwise seen from above (towards east); the yaw rate is its time
derivative in rad/s. Yaw is kept continuous (it is never wrapped here, so it may leave
(-pi, pi]); a sender wraps it. Altitude is "up": ``down_m = -altitude_m``. Times are s
from the trajectory's start. Waypoint files give yaw in degrees (``yaw_deg``); inside it
is rad.

A :class:`Trajectory` has a ``name``, a ``duration_s`` and :meth:`Trajectory.sample`,
which is vectorised over times and clips them to ``[0, duration_s]``: before 0 it holds
the start, and from ``duration_s`` on it holds the final point with zero velocity,
acceleration and yaw rate.

Sources
-------
* :func:`from_scenario`: the flight core's scenario reference (``sim.reference``, world
  north-west-up, psi counter-clockwise), converted to NED about the scenario's spawn point
  ``initial_position_m`` (the vehicle's LOCAL_NED origin) with ``fcu.frames``.
* :func:`load`: timed waypoint files (``.csv`` or ``.json``), interpolated ``"linear"`` or
  ``"cubic"`` (a clamped C2 spline, at rest at both ends); :func:`waypoints` builds the same
  from arrays.
* :func:`shape` / :data:`SHAPES`: generated shapes (square, circle, figure-eight, helix) with
  exact analytic derivatives. Each starts at rest at the origin (on the ground), climbs
  straight up to ``altitude_m`` and then flies the shape, with velocity and acceleration
  continuous everywhere and zero at both ends.
* :func:`resolve`: a CLI string: a scenario name, a shape name or a waypoint file path.
"""

from __future__ import annotations

import abc
import csv
import dataclasses
import inspect
import itertools
import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import BSpline, CubicSpline, make_interp_spline

from fcu import frames
from sim import scenarios as _scenarios
from sim.errors import ConfigError
from sim.state import R

__all__ = [
    "INTERPOLATIONS",
    "SHAPES",
    "Samples",
    "Trajectory",
    "TrajectoryError",
    "WaypointTrajectory",
    "circle",
    "figure_eight",
    "from_scenario",
    "helix",
    "load",
    "load_csv",
    "load_json",
    "resolve",
    "shape",
    "square",
    "waypoints",
]

INTERPOLATIONS = ("cubic", "quintic", "linear")
SUFFIXES = (".csv", ".json")

#: Waypoint fields of the files: the required ones, then the optional yaw.
REQUIRED_FIELDS = ("t_s", "north_m", "east_m", "down_m")
YAW_FIELD = "yaw_deg"
FIELDS = (*REQUIRED_FIELDS, YAW_FIELD)

_TWO_PI = 2.0 * math.pi

# The yaw (and yaw-rate) flip of fcu.frames: ``yaw_flu_from_ned`` negates, which is its own
# inverse, so the NED yaw of the inside psi is ``yaw_flu_from_ned(psi)``; its gain, for arrays.
_YAW_NED_PER_PSI = frames.yaw_flu_from_ned(1.0)


class TrajectoryError(ConfigError):
    """A trajectory that cannot be built: a bad file, name, option or value."""


# ---------------------------------------------------------------- samples and the base class


@dataclasses.dataclass(frozen=True, eq=False)
class Samples:
    """Setpoints at ``n`` times (LOCAL_NED about the trajectory's origin, SI units, yaw rad)."""

    t_s: np.ndarray  # (n,)
    position_ned_m: np.ndarray  # (n, 3)
    velocity_ned_m_s: np.ndarray  # (n, 3)
    acceleration_ned_m_s2: np.ndarray  # (n, 3)
    yaw_rad: np.ndarray  # (n,), continuous (not wrapped)
    yaw_rate_rad_s: np.ndarray  # (n,)

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        for name in ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(f"Samples.{name} must have shape ({n}, 3), got {getattr(self, name).shape}")
        for name in ("t_s", "yaw_rad", "yaw_rate_rad_s"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"Samples.{name} must have shape ({n},), got {getattr(self, name).shape}")

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def at(self, i: int) -> tuple[float, float, float, float, float, float, float, float, float, float, float]:
        """Row ``i`` as plain floats ``(n, e, d, vn, ve, vd, an, ae, ad, yaw, yaw_rate)``."""
        p, v, a = self.position_ned_m[i], self.velocity_ned_m_s[i], self.acceleration_ned_m_s2[i]
        return (
            float(p[0]), float(p[1]), float(p[2]),
            float(v[0]), float(v[1]), float(v[2]),
            float(a[0]), float(a[1]), float(a[2]),
            float(self.yaw_rad[i]), float(self.yaw_rate_rad_s[i]),
        )  # fmt: skip


class Trajectory(abc.ABC):
    """A setpoint trajectory over ``[0, duration_s]`` (see the module docstring for frames)."""

    def __init__(self, name: str, duration_s: float) -> None:
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise TrajectoryError(f"trajectory {name!r}: duration must be > 0 s, got {duration_s!r}")
        self.name = name
        self.duration_s = float(duration_s)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}, {self.duration_s:g} s>"

    def sample(self, t_s: np.ndarray | float) -> Samples:
        """Setpoints at the times ``t_s`` (s; a scalar gives one row).

        Times are clipped to ``[0, duration_s]``; before 0 the start is held and from
        ``duration_s`` on the final point, in both cases with zero velocity, acceleration
        and yaw rate.
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if t.ndim != 1:
            raise ValueError(f"sample times must be a scalar or 1-D, got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError("sample times must be finite")
        inside = np.clip(t, 0.0, self.duration_s)
        p, v, a, yaw, yaw_rate = self._evaluate(inside)
        held = (t < 0.0) | (t >= self.duration_s)
        v = np.where(held[:, None], 0.0, v)
        a = np.where(held[:, None], 0.0, a)
        yaw_rate = np.where(held, 0.0, yaw_rate)
        return Samples(t, p, v, a, yaw, yaw_rate)

    @abc.abstractmethod
    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration (n, 3), yaw and yaw rate (n,) at ``0 <= t <= duration_s``."""


# ---------------------------------------------------------------- scenarios


class ScenarioTrajectory(Trajectory):
    """A scenario's reference in NED about its spawn point (the vehicle's LOCAL_NED origin)."""

    def __init__(self, scenario: _scenarios.Scenario) -> None:
        super().__init__(scenario.name, scenario.duration_s)
        self.scenario = scenario
        self._origin_nwu = np.asarray(scenario.initial_position_m, dtype=float)

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        rows = self.scenario.reference.sample(t)
        p = frames.flipped_rows(rows[:, [R.X, R.Y, R.Z]] - self._origin_nwu)
        v = frames.flipped_rows(rows[:, [R.VX, R.VY, R.VZ]])
        a = frames.flipped_rows(rows[:, [R.AX, R.AY, R.AZ]])
        return p, v, a, _YAW_NED_PER_PSI * rows[:, R.PSI], _YAW_NED_PER_PSI * rows[:, R.DPSI]


def from_scenario(scenario: _scenarios.Scenario) -> Trajectory:
    """The reference of ``scenario`` as a NED trajectory relative to its ``initial_position_m``.

    Position, velocity and acceleration go through :func:`fcu.frames.flipped_rows` (NWU -> NED), yaw and
    yaw rate through the sign flip of :func:`fcu.frames.yaw_flu_from_ned`; psi stays continuous.
    """
    return ScenarioTrajectory(scenario)


# ---------------------------------------------------------------- timed waypoints


def _short_way(yaw_rad: np.ndarray) -> np.ndarray:
    """Waypoint yaws unwrapped so that consecutive ones differ by at most pi (the short way)."""
    step = np.diff(yaw_rad)
    step = (step + math.pi) % _TWO_PI - math.pi  # into [-pi, pi)
    return np.concatenate(([yaw_rad[0]], yaw_rad[0] + np.cumsum(step)))


def _check_interpolation(interpolation: object, where: str) -> str:
    if interpolation not in INTERPOLATIONS:
        raise TrajectoryError(f"{where}: unknown interpolation {interpolation!r}; known: {', '.join(INTERPOLATIONS)}")
    return str(interpolation)


def _check_table(source: str, labels: Sequence[str], fields: Sequence[str], table: np.ndarray) -> None:
    """Checks the waypoint table (rows t, n, e, d, yaw): finite, enough rows, t0 >= 0, t increasing."""
    if table.shape[0] < 2:
        raise TrajectoryError(f"{source}: needs at least 2 waypoints, found {table.shape[0]}")
    for i, row in enumerate(table.tolist()):  # plain floats, for the messages
        for field, value in zip(fields, row):
            if not math.isfinite(value):
                raise TrajectoryError(f"{source} {labels[i]}, field {field}: not finite: {value!r}")
    t = table[:, 0].tolist()
    if t[0] < 0.0:
        raise TrajectoryError(f"{source} {labels[0]}, field {fields[0]}: the first time must be >= 0 s, got {t[0]!r}")
    for i in range(1, len(t)):
        if not t[i] > t[i - 1]:
            raise TrajectoryError(
                f"{source} {labels[i]}, field {fields[0]}: time {t[i]!r} s is not after {t[i - 1]!r} s "
                f"({labels[i - 1]}); times must increase strictly"
            )


class WaypointTrajectory(Trajectory):
    """Timed waypoints, interpolated.

    * ``"cubic"``: position and (short-way unwrapped) yaw follow a C2 cubic spline through
      the waypoints with zero velocity at the first and last one (``bc_type="clamped"``);
      velocity, acceleration and yaw rate are its exact derivatives. A clamped cubic fixes
      only the end velocities: the acceleration at the first and last waypoint is in general
      not zero, so the acceleration feed-forward steps there from (and to) the held rest.
    * ``"quintic"``: a C4 quintic spline through the waypoints with zero velocity and zero
      acceleration at the first and last one: no step in any feed-forward at the ends.
    * ``"linear"``: piecewise linear; the velocity (and yaw rate) feed-forward is the
      segment's slope (at a waypoint, that of the segment starting there), acceleration 0.

    The first waypoint's time ``t0`` may be later than 0: the first waypoint is then held
    (at rest) over ``[0, t0]``. The duration is the last waypoint's time.
    """

    def __init__(
        self,
        t_s: np.ndarray,
        position_ned_m: np.ndarray,
        yaw_rad: np.ndarray,
        interpolation: str = "cubic",
        name: str = "waypoints",
    ) -> None:
        self.interpolation = _check_interpolation(interpolation, name)
        t = np.asarray(t_s, dtype=float)
        p = np.asarray(position_ned_m, dtype=float)
        yaw = np.asarray(yaw_rad, dtype=float)
        if t.ndim != 1 or p.shape != (t.size, 3) or yaw.shape != (t.size,):
            raise TrajectoryError(
                f"{name}: waypoint arrays must be t (n,), position (n, 3), yaw (n,); "
                f"got {t.shape}, {p.shape}, {yaw.shape}"
            )
        labels = [f"waypoint {i}" for i in range(t.size)]
        _check_table(name, labels, ("t_s", "north_m", "east_m", "down_m", "yaw_rad"), np.column_stack((t, p, yaw)))
        super().__init__(name, float(t[-1]))
        self.t_waypoints_s = t.copy()
        self.position_waypoints_ned_m = p.copy()
        self.yaw_waypoints_rad = _short_way(yaw)
        values = np.column_stack((self.position_waypoints_ned_m, self.yaw_waypoints_rad))
        self._spline: CubicSpline | BSpline | None = None
        if self.interpolation == "cubic":
            self._spline = CubicSpline(self.t_waypoints_s, values, bc_type="clamped")
        elif self.interpolation == "quintic":
            rest = [(1, np.zeros(4)), (2, np.zeros(4))]  # velocity and acceleration 0 at both ends
            self._spline = make_interp_spline(self.t_waypoints_s, values, k=5, bc_type=(rest, rest))
        self._values = values
        self._slopes = np.diff(values, axis=0) / np.diff(self.t_waypoints_s)[:, None]

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        tw = self.t_waypoints_s
        before = t < tw[0]
        tc = np.maximum(t, tw[0])
        if self._spline is not None:
            x, dx, ddx = self._spline(tc), self._spline(tc, 1), self._spline(tc, 2)
        else:
            segment = np.clip(np.searchsorted(tw, tc, side="right") - 1, 0, tw.size - 2)
            dx = self._slopes[segment]
            x = self._values[segment] + dx * (tc - tw[segment])[:, None]
            ddx = np.zeros_like(x)
        dx = np.where(before[:, None], 0.0, dx)
        ddx = np.where(before[:, None], 0.0, ddx)
        return x[:, :3], dx[:, :3], ddx[:, :3], x[:, 3], dx[:, 3]


def waypoints(
    t_s: Sequence[float] | np.ndarray,
    position_ned_m: Sequence[Sequence[float]] | np.ndarray,
    yaw_rad: Sequence[float] | np.ndarray | None = None,
    *,
    interpolation: str = "cubic",
    name: str = "waypoints",
) -> WaypointTrajectory:
    """A trajectory through timed NED waypoints (yaw rad, default 0); see :class:`WaypointTrajectory`."""
    t = np.asarray(t_s, dtype=float)
    yaw = np.zeros(t.shape) if yaw_rad is None else np.asarray(yaw_rad, dtype=float)
    return WaypointTrajectory(t, np.asarray(position_ned_m, dtype=float), yaw, interpolation, name)


def _from_table(source: str, labels: list[str], table: np.ndarray, interpolation: str, name: str) -> WaypointTrajectory:
    _check_table(source, labels, FIELDS, table)
    return WaypointTrajectory(table[:, 0], table[:, 1:4], np.radians(table[:, 4]), interpolation, name)


def load_csv(path: str | os.PathLike[str], interpolation: str = "cubic") -> WaypointTrajectory:
    """Timed waypoints from a CSV file with a header row.

    Columns ``t_s, north_m, east_m, down_m`` are required, ``yaw_deg`` is optional (0 when
    the column is absent), in any order. Blank lines and lines starting with ``#`` are
    skipped; line numbers in errors count every line of the file, from 1.
    """
    path = Path(path)
    source = str(path)
    _check_interpolation(interpolation, source)
    text = _read_text(path)
    header: list[str] | None = None
    labels: list[str] = []
    rows: list[list[float]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = [f.strip() for f in next(csv.reader([stripped]))]
        if header is None:
            header = fields
            _check_header(source, lineno, header)
            continue
        where = f"line {lineno}"
        if len(fields) != len(header):
            raise TrajectoryError(
                f"{source} {where}: expected {len(header)} fields ({', '.join(header)}), found {len(fields)}"
            )
        record = {YAW_FIELD: 0.0}
        for column, value in zip(header, fields):
            try:
                record[column] = float(value)
            except ValueError:
                raise TrajectoryError(f"{source} {where}, field {column}: not a number: {value!r}") from None
        labels.append(where)
        rows.append([record[f] for f in FIELDS])
    if header is None:
        raise TrajectoryError(f"{source}: no header row (expected columns {', '.join(FIELDS)})")
    table = np.array(rows, dtype=float).reshape(-1, len(FIELDS))
    return _from_table(source, labels, table, interpolation, path.stem)


def _check_header(source: str, lineno: int, header: list[str]) -> None:
    seen: set[str] = set()
    for column in header:
        if column not in FIELDS:
            raise TrajectoryError(
                f"{source} line {lineno}, field {column!r}: unknown column; accepted: {', '.join(FIELDS)}"
            )
        if column in seen:
            raise TrajectoryError(f"{source} line {lineno}, field {column}: column given twice")
        seen.add(column)
    for column in REQUIRED_FIELDS:
        if column not in seen:
            raise TrajectoryError(
                f"{source} line {lineno}: missing required column {column!r}; header found: {', '.join(header)}"
            )


def load_json(path: str | os.PathLike[str], interpolation: str = "cubic") -> WaypointTrajectory:
    """Timed waypoints from a JSON file.

    ``{"name": optional str, "interpolation": optional "cubic" | "linear" (overrides the
    argument), "waypoints": [{"t_s": .., "north_m": .., "east_m": .., "down_m": ..,
    "yaw_deg": optional}, ...]}``. Errors name the waypoint by its index, ``waypoints[i]``.
    """
    path = Path(path)
    source = str(path)
    try:
        doc = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise TrajectoryError(f"{source} line {exc.lineno}, column {exc.colno}: not valid JSON: {exc.msg}") from None
    if not isinstance(doc, dict):
        raise TrajectoryError(f"{source}: the top level must be an object with a 'waypoints' list")
    unknown = sorted(set(doc) - {"name", "interpolation", "waypoints"})
    if unknown:
        raise TrajectoryError(f"{source}: unknown field {unknown[0]!r}; accepted: name, interpolation, waypoints")
    name = doc.get("name", path.stem)
    if not isinstance(name, str):
        raise TrajectoryError(f"{source}, field name: must be a string, got {name!r}")
    interpolation = _check_interpolation(doc.get("interpolation", interpolation), f"{source}, field interpolation")
    items = doc.get("waypoints")
    if not isinstance(items, list):
        raise TrajectoryError(f"{source}, field waypoints: must be a list of waypoint objects, got {items!r}")
    labels: list[str] = []
    rows: list[list[float]] = []
    for i, item in enumerate(items):
        where = f"waypoints[{i}]"
        if not isinstance(item, dict):
            raise TrajectoryError(f"{source} {where}: must be an object with fields {', '.join(FIELDS)}, got {item!r}")
        for key in item:
            if key not in FIELDS:
                raise TrajectoryError(f"{source} {where}, field {key!r}: unknown field; accepted: {', '.join(FIELDS)}")
        row = []
        for field in FIELDS:
            if field not in item:
                if field == YAW_FIELD:
                    row.append(0.0)
                    continue
                raise TrajectoryError(f"{source} {where}, field {field}: missing")
            value = item[field]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TrajectoryError(f"{source} {where}, field {field}: not a number: {value!r}")
            row.append(float(value))
        labels.append(where)
        rows.append(row)
    table = np.array(rows, dtype=float).reshape(-1, len(FIELDS))
    return _from_table(source, labels, table, interpolation, name)


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise TrajectoryError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{path}: cannot read: {exc}") from None


def load(path: str | os.PathLike[str], interpolation: str = "cubic") -> WaypointTrajectory:
    """A timed waypoint file, by suffix: ``.csv`` (:func:`load_csv`) or ``.json`` (:func:`load_json`)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return load_csv(path, interpolation)
    if suffix == ".json":
        return load_json(path, interpolation)
    raise TrajectoryError(f"{path}: unknown waypoint file type {path.suffix!r}; accepted: {', '.join(SUFFIXES)}")


# ---------------------------------------------------------------- generated shapes

_Eval = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk time scaling ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` and its first two derivatives."""
    tau = np.clip(tau, 0.0, 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
    ds = 30.0 * t2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


def _quintic_integral(tau: np.ndarray) -> np.ndarray:
    """``integral_0^tau s``: ``2.5 tau^4 - 3 tau^5 + tau^6`` (1/2 at tau = 1)."""
    return tau**4 * (2.5 + tau * (-3.0 + tau))


#: Peak over mean speed of a minimum-jerk move (``max ds/dtau``).
_MIN_JERK_PEAK = 1.875


@dataclasses.dataclass(frozen=True)
class _Segment:
    t0: float
    duration: float
    evaluate: Callable[[np.ndarray], _Eval]  # local time in [0, duration]


def _line(p0: np.ndarray, p1: np.ndarray, duration: float) -> _Segment:
    """A minimum-jerk straight move from rest at ``p0`` to rest at ``p1``; yaw 0."""
    delta = p1 - p0

    def evaluate(t: np.ndarray) -> _Eval:
        s, ds, dds = _quintic(t / duration)
        z = np.zeros_like(t)
        return p0 + s[:, None] * delta, (ds / duration)[:, None] * delta, (dds / duration**2)[:, None] * delta, z, z

    return _Segment(0.0, duration, evaluate)


def _ramped_phase(t: np.ndarray, omega: float, ramp_s: float, total_rad: float) -> tuple[np.ndarray, ...]:
    """Phase theta(t) from 0 to ``total_rad``: the rate ramps 0 -> ``omega`` -> 0 along the quintic.

    Ramp-in ``theta' = omega s(t / ramp_s)`` (covers ``omega ramp_s / 2``), cruise at
    ``omega``, ramp-out the mirror image; theta' and theta'' are continuous and zero at
    both ends. Lasts ``total_rad / omega + ramp_s``.
    """
    end = total_rad / omega + ramp_s
    cruise_end = end - ramp_s
    theta = omega * (0.5 * ramp_s + (t - ramp_s))
    rate = np.full_like(t, omega)
    accel = np.zeros_like(t)
    for mask, tau, sign in ((t < ramp_s, t / ramp_s, 1.0), (t > cruise_end, (end - t) / ramp_s, -1.0)):
        tau = np.clip(tau[mask], 0.0, 1.0)
        s, ds, _ = _quintic(tau)
        big_s = omega * ramp_s * _quintic_integral(tau)
        theta[mask] = big_s if sign > 0 else total_rad - big_s
        rate[mask] = omega * s
        accel[mask] = sign * omega * ds / ramp_s
    return theta, rate, accel


_Curve = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def _phase_curve(
    curve: _Curve, offset: np.ndarray, omega: float, ramp_s: float, total_rad: float, face_along: bool
) -> _Segment:
    """``offset + f(theta(t))`` with theta from :func:`_ramped_phase`; f returns f, df/dtheta, d2f/dtheta2 (n, 3).

    With ``face_along`` the yaw is theta itself (the curves that support it are built so
    that their heading of travel is theta).
    """

    def evaluate(t: np.ndarray) -> _Eval:
        theta, rate, accel = _ramped_phase(t, omega, ramp_s, total_rad)
        f, df, ddf = curve(theta)
        v = df * rate[:, None]
        a = ddf * (rate * rate)[:, None] + df * accel[:, None]
        if face_along:
            return offset + f, v, a, theta.copy(), rate.copy()
        z = np.zeros_like(t)
        return offset + f, v, a, z, z.copy()

    return _Segment(0.0, total_rad / omega + ramp_s, evaluate)


class ShapeTrajectory(Trajectory):
    """Consecutive segments (each continuous with the next up to acceleration)."""

    def __init__(self, name: str, segments: Sequence[_Segment], options: dict[str, Any]) -> None:
        placed, t0 = [], 0.0
        for segment in segments:
            placed.append(dataclasses.replace(segment, t0=t0))
            t0 += segment.duration
        super().__init__(name, t0)
        self.segments = tuple(placed)
        self.options = dict(options)

    def _evaluate(self, t: np.ndarray) -> _Eval:
        n = t.size
        p, v, a = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        yaw, yaw_rate = np.zeros(n), np.zeros(n)
        index = np.searchsorted([s.t0 for s in self.segments[1:]], t, side="right")
        for i, segment in enumerate(self.segments):
            mask = index == i
            if np.any(mask):
                local = np.clip(t[mask] - segment.t0, 0.0, segment.duration)
                p[mask], v[mask], a[mask], yaw[mask], yaw_rate[mask] = segment.evaluate(local)
        return p, v, a, yaw, yaw_rate


def _number(shape_name: str, option: str, value: object, *, positive: bool = True) -> float:
    """An option as a finite float; > 0 when ``positive``, else >= 0."""
    try:
        if isinstance(value, bool):
            raise TypeError
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TrajectoryError(f"{shape_name}: option {option} must be a number, got {value!r}") from None
    if not math.isfinite(x) or (x <= 0.0 if positive else x < 0.0):
        bound = "> 0" if positive else ">= 0"
        raise TrajectoryError(f"{shape_name}: option {option} must be finite and {bound}, got {value!r}")
    return x


def _climb(altitude_m: float, climb_speed_m_s: float) -> list[_Segment]:
    """The take-off: straight up from the origin to ``altitude_m`` (none at altitude 0)."""
    if altitude_m == 0.0:
        return []
    top = np.array([0.0, 0.0, -altitude_m])
    return [_line(np.zeros(3), top, _MIN_JERK_PEAK * altitude_m / climb_speed_m_s)]


def _ramp(shape_name: str, ramp_s: float | None, period_s: float, laps: float) -> float:
    longest = laps * period_s
    if ramp_s is None:
        return min(0.5 * period_s, longest)
    ramp = _number(shape_name, "ramp_s", ramp_s)
    if ramp > longest:
        raise TrajectoryError(
            f"{shape_name}: option ramp_s must be at most laps * period_s = {longest:g} s, got {ramp:g}"
        )
    return ramp


def square(
    side_m: float = 2.0, altitude_m: float = 1.5, speed_m_s: float = 0.5, climb_speed_m_s: float = 0.5
) -> Trajectory:
    """Climb to ``altitude_m``, then a square of ``side_m``: origin -> north -> north-east -> east -> origin.

    That is clockwise seen from above. Each side (and the climb) is a minimum-jerk move
    between rest points, so velocity and acceleration are continuous and zero at every
    corner; ``speed_m_s`` (``climb_speed_m_s``) is the peak speed along a side (the climb),
    1.875 times the mean. Yaw 0 throughout.
    """
    name = "square"
    side = _number(name, "side_m", side_m)
    altitude = _number(name, "altitude_m", altitude_m, positive=False)
    speed = _number(name, "speed_m_s", speed_m_s)
    climb = _number(name, "climb_speed_m_s", climb_speed_m_s)
    d = -altitude
    corners = [np.array(c) for c in ((0.0, 0.0, d), (side, 0.0, d), (side, side, d), (0.0, side, d), (0.0, 0.0, d))]
    segments = _climb(altitude, climb)
    segments += [_line(p0, p1, _MIN_JERK_PEAK * side / speed) for p0, p1 in itertools.pairwise(corners)]
    options = dict(side_m=side, altitude_m=altitude, speed_m_s=speed, climb_speed_m_s=climb)
    return ShapeTrajectory(name, segments, options)


def _circle_curve(radius: float, climb_per_rad: float = 0.0) -> _Curve:
    """``(R sin th, R (1 - cos th), -c th)``: starts at 0 heading north, clockwise from above, heading = th."""

    def curve(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, c = np.sin(theta), np.cos(theta)
        z = np.zeros_like(theta)
        f = np.column_stack((radius * s, radius * (1.0 - c), -climb_per_rad * theta))
        df = np.column_stack((radius * c, radius * s, z - climb_per_rad))
        ddf = np.column_stack((-radius * s, radius * c, z))
        return f, df, ddf

    return curve


def circle(
    radius_m: float = 1.0,
    altitude_m: float = 1.5,
    period_s: float = 20.0,
    laps: float = 1.0,
    face_along: bool = False,
    ramp_s: float | None = None,
    climb_speed_m_s: float = 0.5,
) -> Trajectory:
    """Climb to ``altitude_m``, then ``laps`` of a circle through the origin, centre ``radius_m`` east of it.

    The circle starts heading north and runs clockwise seen from above. The angular rate
    ramps from 0 to ``2 pi / period_s`` over ``ramp_s`` (default ``min(period_s / 2, laps
    period_s)``) along a quintic, and back to 0 at the end, so the whole flight lasts the
    climb plus ``laps period_s + ramp_s``. Yaw 0, or with ``face_along`` the direction of
    travel (0 at the start, so there is no jump).
    """
    name = "circle"
    radius = _number(name, "radius_m", radius_m)
    altitude = _number(name, "altitude_m", altitude_m, positive=False)
    period = _number(name, "period_s", period_s)
    n_laps = _number(name, "laps", laps)
    climb = _number(name, "climb_speed_m_s", climb_speed_m_s)
    ramp = _ramp(name, ramp_s, period, n_laps)
    offset = np.array([0.0, 0.0, -altitude])
    segments = _climb(altitude, climb)
    face = bool(face_along)
    segments.append(_phase_curve(_circle_curve(radius), offset, _TWO_PI / period, ramp, _TWO_PI * n_laps, face))
    options = dict(
        radius_m=radius, altitude_m=altitude, period_s=period, laps=n_laps, face_along=face, ramp_s=ramp,
        climb_speed_m_s=climb,
    )
    return ShapeTrajectory(name, segments, options)


def figure_eight(
    size_m: float = 2.0,
    altitude_m: float = 1.5,
    period_s: float = 20.0,
    laps: float = 1.0,
    ramp_s: float | None = None,
    climb_speed_m_s: float = 0.5,
) -> Trajectory:
    """Climb to ``altitude_m``, then ``laps`` of a figure eight: the lemniscate of Gerono.

    ``north = a sin th``, ``east = (a / 2) sin 2 th`` with ``a = size_m / 2``: ``size_m``
    long (north-south) and ``size_m / 2`` wide, crossing itself at the origin, where it
    starts heading north-east; the northern lobe is flown clockwise, the southern one
    counter-clockwise (seen from above). Gerono's curve is chosen over Bernoulli's for its
    plain trigonometric parametrisation (exact derivatives of any order). The phase ramps
    as in :func:`circle`. Yaw 0 throughout (no ``face_along``).
    """
    name = "figure-eight"
    a = 0.5 * _number(name, "size_m", size_m)
    altitude = _number(name, "altitude_m", altitude_m, positive=False)
    period = _number(name, "period_s", period_s)
    n_laps = _number(name, "laps", laps)
    climb = _number(name, "climb_speed_m_s", climb_speed_m_s)
    ramp = _ramp(name, ramp_s, period, n_laps)

    def curve(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, c, s2, c2 = np.sin(theta), np.cos(theta), np.sin(2.0 * theta), np.cos(2.0 * theta)
        z = np.zeros_like(theta)
        return (
            np.column_stack((a * s, 0.5 * a * s2, z)),
            np.column_stack((a * c, a * c2, z)),
            np.column_stack((-a * s, -2.0 * a * s2, z)),
        )

    segments = _climb(altitude, climb)
    offset = np.array([0.0, 0.0, -altitude])
    segments.append(_phase_curve(curve, offset, _TWO_PI / period, ramp, _TWO_PI * n_laps, False))
    options = dict(
        size_m=2.0 * a, altitude_m=altitude, period_s=period, laps=n_laps, ramp_s=ramp, climb_speed_m_s=climb
    )
    return ShapeTrajectory(name, segments, options)


def helix(
    radius_m: float = 1.0,
    climb_m: float = 1.0,
    altitude_m: float = 1.0,
    period_s: float = 20.0,
    turns: float = 2.0,
    face_along: bool = False,
    ramp_s: float | None = None,
    climb_speed_m_s: float = 0.5,
) -> Trajectory:
    """Climb to ``altitude_m``, then ``turns`` of the :func:`circle`, rising ``climb_m`` in proportion to the angle.

    ``climb_m`` may be negative (a descending helix) as long as the end stays at or above
    the origin's altitude. The vertical speed follows the angular rate, so it ramps in and
    out with it. ``face_along`` as for :func:`circle` (the horizontal direction of travel).
    """
    name = "helix"
    radius = _number(name, "radius_m", radius_m)
    try:
        rise = float(climb_m)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{name}: option climb_m must be a number, got {climb_m!r}") from None
    if not math.isfinite(rise):
        raise TrajectoryError(f"{name}: option climb_m must be finite, got {climb_m!r}")
    altitude = _number(name, "altitude_m", altitude_m, positive=False)
    if altitude + rise < 0.0:
        raise TrajectoryError(
            f"{name}: altitude_m + climb_m must be >= 0 (the end would be below the origin), got {altitude + rise:g}"
        )
    period = _number(name, "period_s", period_s)
    n_turns = _number(name, "turns", turns)
    climb = _number(name, "climb_speed_m_s", climb_speed_m_s)
    ramp = _ramp(name, ramp_s, period, n_turns)
    total = _TWO_PI * n_turns
    segments = _climb(altitude, climb)
    face = bool(face_along)
    offset = np.array([0.0, 0.0, -altitude])
    segments.append(_phase_curve(_circle_curve(radius, rise / total), offset, _TWO_PI / period, ramp, total, face))
    options = dict(
        radius_m=radius, climb_m=rise, altitude_m=altitude, period_s=period, turns=n_turns, face_along=face,
        ramp_s=ramp, climb_speed_m_s=climb,
    )
    return ShapeTrajectory(name, segments, options)


SHAPES: dict[str, Callable[..., Trajectory]] = {
    "square": square,
    "circle": circle,
    "figure-eight": figure_eight,
    "helix": helix,
}


def shape(name: str, **options: Any) -> Trajectory:
    """The generated shape ``name`` (a key of :data:`SHAPES`) with ``options`` (its keyword arguments)."""
    factory = SHAPES.get(name)
    if factory is None:
        raise TrajectoryError(f"unknown shape {name!r}; known: {', '.join(SHAPES)}")
    accepted = list(inspect.signature(factory).parameters)
    for option in options:
        if option not in accepted:
            raise TrajectoryError(f"shape {name!r} has no option {option!r}; options: {', '.join(accepted)}")
    return factory(**options)


# ---------------------------------------------------------------- CLI strings


def resolve(spec: str, interpolation: str = "cubic") -> Trajectory:
    """A trajectory named on a command line: a scenario (``sim.scenarios.SCENARIOS``), a shape
    (:data:`SHAPES`, default options) or a path to a ``.csv`` / ``.json`` waypoint file
    (interpolated as ``interpolation`` says unless a JSON file says otherwise)."""
    if spec in _scenarios.SCENARIOS:
        return from_scenario(_scenarios.get(spec))
    if spec in SHAPES:
        return shape(spec)
    path = Path(spec)
    if path.is_file():
        return load(path, interpolation)
    raise TrajectoryError(
        f"{spec!r} is not a scenario ({', '.join(_scenarios.SCENARIOS)}), not a shape ({', '.join(SHAPES)}) "
        f"and no file {spec!r} was found (waypoint files: {', '.join(SUFFIXES)})"
    )
