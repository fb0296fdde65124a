"""Flying a formation: a trajectory for each vehicle of a fleet, streamed in offboard to all
of them at once, each scored, and the vehicles' separation watched.

Frames. Every vehicle's LOCAL_NED frame has its origin at its own home (PX4 SITL's, and
``quadfcu serve --count``'s, spawn point). The formation is laid out in one common frame,
the *formation frame*: north-east-down, metres, its origin at the LOCAL_NED origin of the
formation's first vehicle (the *leader*, the first system named). Where each vehicle's
LOCAL_NED origin lies in it comes from the vehicle's HOME_POSITION: its geodetic position
(latitude, longitude, altitude AMSL) and its position in LOCAL_NED together place the
frame's origin on the globe (:func:`origins_from_homes`), and
:func:`fcu.frames.local_ned_from_global` gives that origin about the leader's.

A vehicle of the formation (:class:`Member`) has a trajectory and, optionally, a *slot*:
an offset in the formation frame from the formation's reference point. The reference point
is the leader's present position for a relative flight (shapes by default), the formation
frame's origin for an absolute one. A member without a slot flies its trajectory from where
it stands (relative) or in its own LOCAL_NED frame (absolute), as ``quadgcs fly`` flies one
vehicle. When a slot's start is away from the vehicle, every vehicle first *joins*: up to a
common altitude, across to above its start, down to it (minimum-jerk legs, the same
durations for all, at most :data:`JOIN_PEAK_SPEED_M_S`), and the trajectories start
together when the join ends.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from fcu import frames

from . import analysis
from .client import Client, CommandRefused, GroundStationError, Home, LinkTimeout, Setpoint
from .flying import TELEMETRY_HZ, setpoint_source
from .record import Recorder
from .trajectory import Samples, Trajectory, TrajectoryError, resolve, waypoints

JOIN_PEAK_SPEED_M_S = 1.0  # the fastest a joining vehicle moves
JOIN_ALTITUDE_M = 1.0  # the lowest altitude of the join's crossing leg (formation frame, above its origin)
JOIN_TOLERANCE_M = 0.3  # a start this close to the vehicle needs no join
GROUND_CLEARANCE_M = 0.2  # a start less than this above its vehicle's home is on the ground
DEFAULT_MIN_SEPARATION_M = 1.0
LAYOUTS = ("line", "column", "grid")
#: how far back the separation meter extrapolates a position by its velocity (s)
MAX_EXTRAPOLATION_S = 0.2


class FormationError(GroundStationError):
    """A formation that cannot be flown as given: bad offsets, a bad file, vehicles too close."""


@dataclasses.dataclass(frozen=True)
class Member:
    """A vehicle of the formation: its system id, its trajectory and its slot (None: where it stands)."""

    system_id: int
    trajectory: Trajectory
    offset_ned_m: tuple[float, float, float] | None = None


def layout_offsets(count: int, spacing_m: float, layout: str = "line") -> list[tuple[float, float, float]]:
    """Slots ``spacing_m`` apart in the formation frame: ``line`` abreast (to the east),
    ``column`` one behind the other (to the south), ``grid`` rows of ceil(sqrt(count)) to
    the east, rows to the south."""
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise FormationError(f"offset spacing must be a number > 0 m, got {spacing_m!r}")
    if layout not in LAYOUTS:
        raise FormationError(f"formation layout {layout!r}: one of {', '.join(LAYOUTS)}")
    columns = {"line": count, "column": 1, "grid": math.ceil(math.sqrt(count))}[layout]
    return [(-(i // columns) * spacing_m, (i % columns) * spacing_m, 0.0) for i in range(count)]


_KEYS = {"system", "north_m", "east_m", "down_m", "trajectory"}


def read_formation(path: str | Path, default: Trajectory | None, interpolation: str = "cubic") -> list[Member]:
    """The members of a formation file: TOML (``[[vehicle]]`` tables) or JSON
    (``{"vehicle": [...]}``), each with ``system`` (its id), optionally its slot
    ``north_m``, ``east_m``, ``down_m`` (formation frame, m; any of them given makes a slot,
    the others 0) and ``trajectory`` (a scenario, shape or waypoint file, resolved against
    the formation file's folder; default: the command's)."""
    where = Path(path)
    try:
        text = where.read_text()
    except OSError as exc:
        raise FormationError(f"--formation {path}: cannot read it ({exc.strerror or exc})") from None
    try:
        data = json.loads(text) if where.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "JSON" if where.suffix.lower() == ".json" else "TOML"
        raise FormationError(f"--formation {path}: not {kind}: {exc}") from None
    if not isinstance(data, dict) or set(data) - {"vehicle"}:
        extra = sorted(set(data) - {"vehicle"}) if isinstance(data, dict) else [type(data).__name__]
        raise FormationError(f"--formation {path}: unknown table or key {', '.join(map(repr, extra))} "
                             "(expected [[vehicle]] tables)")
    tables = data.get("vehicle")
    if not isinstance(tables, list) or not tables:
        raise FormationError(f"--formation {path}: no vehicles (give a [[vehicle]] table for each)")
    members: list[Member] = []
    for index, table in enumerate(tables, start=1):
        where_text = f"--formation {path}: vehicle {index}"
        if not isinstance(table, dict):
            raise FormationError(f"{where_text}: expected a table of keys, got {table!r}")
        unknown = set(table) - _KEYS
        if unknown:
            raise FormationError(f"{where_text}: unknown key {sorted(unknown)[0]!r}; keys: {', '.join(sorted(_KEYS))}")
        system = table.get("system")
        if isinstance(system, bool) or not isinstance(system, int) or not 1 <= system <= 255:
            raise FormationError(f"{where_text}: system must be a system id 1-255, got {system!r}")
        if any(m.system_id == system for m in members):
            raise FormationError(f"{where_text}: system {system} is in the formation twice")
        offset = None
        if {"north_m", "east_m", "down_m"} & set(table):
            values = []
            for key in ("north_m", "east_m", "down_m"):
                v = table.get(key, 0.0)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise FormationError(f"{where_text}: {key} must be a finite number (m), got {v!r}")
                values.append(float(v))
            offset = (values[0], values[1], values[2])
        spec = table.get("trajectory")
        if spec is None:
            if default is None:
                raise FormationError(f"{where_text}: no trajectory (give one here or on the command line)")
            trajectory = default
        else:
            if not isinstance(spec, str):
                raise FormationError(f"{where_text}: trajectory must be a name or a file, got {spec!r}")
            local = where.parent / spec
            try:
                trajectory = resolve(str(local) if local.is_file() else spec, interpolation)
            except TrajectoryError as exc:
                raise FormationError(f"{where_text}: {exc}") from None
        members.append(Member(system, trajectory, offset))
    return members


def check_slots(members: Sequence[Member], min_separation_m: float) -> None:
    """Slots of one trajectory closer than ``min_separation_m``: the vehicles would fly into each other."""
    slotted = [m for m in members if m.offset_ned_m is not None]
    for a, b in itertools.combinations(slotted, 2):
        assert a.offset_ned_m is not None and b.offset_ned_m is not None
        gap = math.dist(a.offset_ned_m, b.offset_ned_m)
        if a.trajectory is b.trajectory and gap < min_separation_m:
            raise FormationError(
                f"formation: systems {a.system_id} and {b.system_id} have slots {gap:.2f} m apart "
                f"(north/east/down {triple_text(a.offset_ned_m)} and {triple_text(b.offset_ned_m)}), less than the "
                f"minimum separation {min_separation_m:g} m")


def triple_text(v: Sequence[float]) -> str:
    """A slot or offset as north/east/down text (``0/2/0``)."""
    return "/".join(f"{x:g}" for x in v)


# ------------------------------------------------------------------------------ the plan


def origins_from_homes(homes: dict[int, Home], leader: int) -> dict[int, tuple[float, float, float]]:
    """Each vehicle's LOCAL_NED origin in the formation frame (NED about the leader's
    LOCAL_NED origin, m), from HOME_POSITION: home's geodetic position less its LOCAL_NED
    position is the origin on the globe."""
    def origin(h: Home) -> tuple[float, float, float]:
        return frames.global_from_local_ned(-h.north_m, -h.east_m, -h.down_m, h.latitude_deg, h.longitude_deg,
                                            h.altitude_amsl_m)

    ref = origin(homes[leader])
    return {system: frames.local_ned_from_global(*origin(home), *ref) for system, home in homes.items()}


class Joined(Trajectory):
    """Consecutive trajectories, each starting where the one before ends (its time from 0)."""

    def __init__(self, name: str, parts: Sequence[Trajectory]) -> None:
        super().__init__(name, sum(p.duration_s for p in parts))
        self.parts = tuple(parts)
        self.starts_s = np.cumsum([0.0] + [p.duration_s for p in parts[:-1]])

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = t.size
        p, v, a = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        yaw, yaw_rate = np.zeros(n), np.zeros(n)
        index = np.searchsorted(self.starts_s[1:], t, side="right")
        for i, part in enumerate(self.parts):
            mask = index == i
            if np.any(mask):
                s: Samples = part.sample(np.minimum(t[mask] - self.starts_s[i], part.duration_s - 1e-12))
                p[mask], v[mask], a[mask] = s.position_ned_m, s.velocity_ned_m_s, s.acceleration_ned_m_s2
                yaw[mask], yaw_rate[mask] = s.yaw_rad, s.yaw_rate_rad_s
        return p, v, a, yaw, yaw_rate


class Later(Trajectory):
    """A trajectory from ``skip_s`` on (its time 0 is the base's ``skip_s``)."""

    def __init__(self, base: Trajectory, skip_s: float) -> None:
        super().__init__(base.name, base.duration_s - skip_s)
        self.base = base
        self.skip_s = skip_s

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        s = self.base.sample(np.minimum(t + self.skip_s, self.base.duration_s - 1e-12))
        return s.position_ned_m, s.velocity_ned_m_s, s.acceleration_ned_m_s2, s.yaw_rad, s.yaw_rate_rad_s


def climb_end_s(trajectory: Trajectory, step_s: float = 0.01) -> float:
    """The end of a trajectory's opening straight climb (every shape's take-off): the first
    time it is at rest at the top, before it first moves sideways or turns; 0 if none."""
    t = np.arange(0.0, trajectory.duration_s, step_s)
    s = trajectory.sample(t)
    sideways = np.linalg.norm(s.position_ned_m[:, :2] - s.position_ned_m[0, :2], axis=1) > 1e-3
    turned = np.abs(s.yaw_rad - s.yaw_rad[0]) > 1e-3
    moved = sideways | turned
    first = int(np.argmax(moved)) if moved.any() else len(t)
    if first == 0:
        return 0.0
    down = s.position_ned_m[:first, 2]
    at_rest = np.linalg.norm(s.velocity_ned_m_s[:first], axis=1) < 1e-3
    top = (down < down[0] - 0.1) & (down < down.min() + 1e-3)  # risen, and as high as it gets
    candidates = np.flatnonzero(at_rest & top)
    return float(t[candidates[0]]) if candidates.size else 0.0


def lift_off_s(trajectory: Trajectory, height_m: float = JOIN_ALTITUDE_M, step_s: float = 0.01) -> float:
    """The first time a trajectory is ``height_m`` above its start (0 if it never is)."""
    t = np.arange(0.0, trajectory.duration_s, step_s)
    down = trajectory.sample(t).position_ned_m[:, 2]
    risen = np.flatnonzero(down <= down[0] - height_m)
    return float(t[risen[0]]) if risen.size else 0.0


@dataclasses.dataclass(frozen=True)
class Plan:
    """What one vehicle flies: ``trajectory`` (the join, then its own from ``skip_s`` on)
    shifted by ``shift_ned_m`` into its LOCAL_NED frame, whose origin is ``origin_ned_m``
    in the formation frame."""

    member: Member
    trajectory: Trajectory
    shift_ned_m: tuple[float, float, float]
    origin_ned_m: tuple[float, float, float]
    join_s: float
    skip_s: float = 0.0  # the opening climb the join flew instead

    @property
    def system_id(self) -> int:
        return self.member.system_id

    @property
    def scored_s(self) -> float:
        """How long its own trajectory lasts after the join."""
        return self.member.trajectory.duration_s - self.skip_s

    def formation_positions(self, t_s: np.ndarray) -> np.ndarray:
        """The reference at the times ``t_s`` (s from the start) in the formation frame, (n, 3)."""
        return self.trajectory.sample(t_s).position_ned_m + np.add(self.shift_ned_m, self.origin_ned_m)


def _reference_point(members: Sequence[Member], present_ned_m: dict[int, tuple[float, float, float]],
                     origins_ned_m: dict[int, tuple[float, float, float]], relative: bool) -> np.ndarray:
    """What the slots are offsets from, in the formation frame: the leader's present position
    (relative), or the frame's origin."""
    leader = members[0].system_id
    return np.add(present_ned_m[leader], origins_ned_m[leader]) if relative else np.zeros(3)


def plan(members: Sequence[Member], present_ned_m: dict[int, tuple[float, float, float]],
         origins_ned_m: dict[int, tuple[float, float, float]], relative: bool) -> list[Plan]:
    """Each member's flight: its shift into its own LOCAL_NED (``present_ned_m``: where each
    is now in its own LOCAL_NED; ``origins_ned_m``: its origin in the formation frame), and
    the join where a slot is away from its vehicle. A joining vehicle skips its
    trajectory's opening climb (:func:`climb_end_s`): the join ends at the top of it. One
    that starts on the ground without a straight climb is joined where it is first
    JOIN_ALTITUDE_M up (:func:`lift_off_s`): the join does not land a vehicle at its start
    to take off again."""
    anchor = _reference_point(members, present_ned_m, origins_ned_m, relative)
    shifts, heres = {}, {}
    for m in members:
        origin, here = np.asarray(origins_ned_m[m.system_id]), np.asarray(present_ned_m[m.system_id])
        if m.offset_ned_m is None:
            shift = here.copy() if relative else np.zeros(3)
        else:
            shift = anchor + np.asarray(m.offset_ned_m) - origin
        shifts[m.system_id] = shift
        heres[m.system_id] = here + origin

    def start(m: Member, at_s: float) -> np.ndarray:  # formation frame
        return m.trajectory.sample(at_s).position_ned_m[0] + shifts[m.system_id] + origins_ned_m[m.system_id]

    def opening_s(m: Member) -> float:  # what the join flies instead of the trajectory's start
        climb = climb_end_s(m.trajectory)
        on_ground = start(m, 0.0)[2] > origins_ned_m[m.system_id][2] - GROUND_CLEARANCE_M  # (down: NED)
        return climb if climb > 0.0 or not on_ground else lift_off_s(m.trajectory)

    joining = any(math.dist(start(m, 0.0), heres[m.system_id]) > JOIN_TOLERANCE_M for m in members)
    skips = {m.system_id: opening_s(m) if joining else 0.0 for m in members}
    starts = {m.system_id: start(m, skips[m.system_id]) for m in members}
    legs: list[tuple[int, float]] = []  # (leg 0 up, 1 across, 2 down; its duration s), the same for all
    points: dict[int, list[np.ndarray]] = {}
    if joining:
        cross_down = min(-JOIN_ALTITUDE_M, *(p[2] for p in heres.values()), *(p[2] for p in starts.values()))
        points = {s: [heres[s], np.array([*heres[s][:2], cross_down]), np.array([*starts[s][:2], cross_down]),
                      starts[s]] for s in starts}
        for leg in range(3):
            longest = max(float(np.linalg.norm(p[leg + 1] - p[leg])) for p in points.values())
            if longest > 1e-3:  # a minimum-jerk move peaks at 1.875 times its mean speed
                legs.append((leg, max(1.0, 1.875 * longest / JOIN_PEAK_SPEED_M_S)))
    join_s = float(sum(d for _, d in legs))
    plans = []
    for m in members:
        s, origin = m.system_id, np.asarray(origins_ned_m[m.system_id])
        own_trajectory = Later(m.trajectory, skips[s]) if skips[s] > 0 else m.trajectory
        parts: list[Trajectory] = []
        if legs:
            yaw0 = float(own_trajectory.sample(0.0).yaw_rad[0])
            own = [p - origin - shifts[s] for p in points[s]]  # in the trajectory's own frame
            parts = [waypoints([0.0, duration], [own[i], own[i + 1]], [yaw0, yaw0], interpolation="quintic",
                               name=f"join {i + 1}") for i, duration in legs]
        parts.append(own_trajectory)
        trajectory = Joined(f"{m.trajectory.name} for system {s}", parts) if len(parts) > 1 else own_trajectory
        plans.append(Plan(m, trajectory, tuple(float(v) for v in shifts[s]),  # type: ignore[arg-type]
                          tuple(float(v) for v in origin), join_s, skips[s]))  # type: ignore[arg-type]
    return plans


def assign_slots(members: Sequence[Member], present_ned_m: dict[int, tuple[float, float, float]],
                 origins_ned_m: dict[int, tuple[float, float, float]], relative: bool) -> list[Member]:
    """``members`` with their slots given to the vehicles anew: the assignment that makes the
    sum of the squared horizontal distances from each vehicle to the start of its trajectory
    in its slot least (the members' order and trajectories kept; members without a slot
    keep none). That is the assignment of CAPT (Turpin, Michael and Kumar, "Concurrent
    assignment and planning of trajectories for multiple robots", IJRR 2014): vehicles that
    move at once on straight legs of the same duration, as the join's crossing leg moves
    them, do not meet when their starts and their goals are far enough apart. A layout of
    slots given in the order of ``--fleet`` may send a vehicle across another's path; this
    one does not."""
    from scipy.optimize import linear_sum_assignment

    placed = [i for i, m in enumerate(members) if m.offset_ned_m is not None]
    if len(placed) < 2:
        return list(members)
    anchor = _reference_point(members, present_ned_m, origins_ned_m, relative)
    offsets = [np.asarray(members[i].offset_ned_m) for i in placed]
    cost = np.empty((len(placed), len(placed)))
    for row, i in enumerate(placed):
        m = members[i]
        here = np.add(present_ned_m[m.system_id], origins_ned_m[m.system_id])
        start = m.trajectory.sample(0.0).position_ned_m[0] + anchor  # (plus the slot's offset)
        for col, offset in enumerate(offsets):
            d = start + offset - here
            cost[row, col] = d[0] ** 2 + d[1] ** 2
    rows, cols = linear_sum_assignment(cost)
    out = list(members)
    for row, col in zip(rows, cols):
        i = placed[row]
        out[i] = dataclasses.replace(members[i], offset_ned_m=members[placed[col]].offset_ned_m)
    return out


def planned_separation(plans: Sequence[Plan], step_s: float = 0.05) -> tuple[float, int, int, float]:
    """The closest the references of two vehicles come: (distance m, system, system, time s
    from the start); (inf, 0, 0, 0) for one vehicle."""
    total = max(p.trajectory.duration_s for p in plans)
    t = np.arange(0.0, total + step_s, step_s)
    paths = {p.system_id: p.formation_positions(t) for p in plans}
    best = (math.inf, 0, 0, 0.0)
    for a, b in itertools.combinations(paths, 2):
        d = np.linalg.norm(paths[a] - paths[b], axis=1)
        i = int(np.argmin(d))
        if d[i] < best[0]:
            best = (float(d[i]), a, b, float(t[i]))
    return best


def check_plan(plans: Sequence[Plan], min_separation_m: float) -> tuple[float, int, int, float]:
    """:func:`planned_separation`, refused when under ``min_separation_m``."""
    closest = planned_separation(plans)
    d, a, b, t = closest
    if d < min_separation_m:
        join_s = plans[0].join_s
        when = f"in the join, at t = {t:.1f} s" if t < join_s else f"at t = {t - join_s:.1f} s of the trajectory"
        raise FormationError(
            f"formation: the references of systems {a} and {b} come {d:.2f} m close {when}, less than the minimum "
            f"separation {min_separation_m:g} m (other offsets, another order of --fleet or, with --offset-spacing, "
            "--assign-slots nearest; or --min-separation)")
    return closest


# ------------------------------------------------------------------------------ flying


class SeparationMeter:
    """The closest any two vehicles come, from their telemetry in the formation frame
    (LOCAL_POSITION_NED plus each vehicle's origin, carried forward by its velocity to the
    vehicle's present time)."""

    def __init__(self, origins_ned_m: dict[int, tuple[float, float, float]]) -> None:
        self.origins = {s: np.asarray(o, dtype=float) for s, o in origins_ned_m.items()}
        self.closest = (math.inf, 0, 0, 0.0)  # distance, system, system, time
        self.nearest: dict[int, float] = {s: math.inf for s in origins_ned_m}

    def sample(self, clients: dict[int, Client], t_s: float) -> None:
        here = {}
        for system, client in clients.items():
            p = client.telemetry.position
            if p is None:
                return
            age = min(max(client.vehicle_time_s - p.time_s, 0.0), MAX_EXTRAPOLATION_S)
            here[system] = self.origins[system] + np.array(
                [p.north_m + p.north_m_s * age, p.east_m + p.east_m_s * age, p.down_m + p.down_m_s * age])
        for a, b in itertools.combinations(sorted(here), 2):
            d = float(np.linalg.norm(here[a] - here[b]))
            self.nearest[a], self.nearest[b] = min(self.nearest[a], d), min(self.nearest[b], d)
            if d < self.closest[0]:
                self.closest = (d, a, b, t_s)


class _Gate:
    """A setpoint source that holds the start until :attr:`start_s` (stream time) is set."""

    def __init__(self, source: Callable[[float], Setpoint]) -> None:
        self.source = source
        self.start_s = math.inf

    def __call__(self, t_s: float) -> Setpoint:
        return self.source(t_s - self.start_s if math.isfinite(self.start_s) else 0.0)


@dataclasses.dataclass
class VehicleOutcome:
    plan: Plan
    tlog: Path
    csv: Path
    t0_vehicle_s: float = math.nan  # the vehicle's time at the formation's time 0
    metrics: dict[str, object] | None = None


@dataclasses.dataclass
class FormationOutcome:
    vehicles: dict[int, VehicleOutcome]
    separation: SeparationMeter
    completed: bool = False
    reason: str = "interrupted"  # "completed", "link lost" or "interrupted"
    lost: list[int] = dataclasses.field(default_factory=list)
    elapsed_s: float = 0.0  # formation time reached


def fly_formation(
    clients: dict[int, Client],
    plans: Sequence[Plan],
    out_dir: str | Path,
    *,
    name: str = "formation",
    rate_hz: float = 50.0,
    finish: str = "hold",
    on_progress: Callable[[float, float], None] | None = None,
    on_warning: Callable[[str], None] | None = None,
    settle_s: float = 5.0,
    sample_s: float = 0.02,
) -> FormationOutcome:
    """Fly every plan at once, each vehicle on its client (all on one clock): record each
    (``NAME-SYSTEM.tlog`` and ``.csv`` in ``out_dir``), ask for telemetry at
    TELEMETRY_HZ, arm, stream each one's start in offboard, then start all trajectories at
    one instant; watch the separation meanwhile; then ``finish`` (hold, land, none) and
    score each vehicle's trajectory (after the join) from its log. A link lost stops every
    stream (the others are asked to hold); Ctrl-C likewise, then the KeyboardInterrupt goes on."""
    if finish not in ("hold", "land", "none"):
        raise GroundStationError(f"finish must be hold, land or none, got {finish!r}")
    warn = on_warning or (lambda text: None)
    clock = next(iter(clients.values())).clock
    recorders = {p.system_id: Recorder(out_dir, f"{name}-{p.system_id}") for p in plans}
    vehicles = {p.system_id: VehicleOutcome(p, recorders[p.system_id].tlog_path, recorders[p.system_id].csv_path)
                for p in plans}
    outcome = FormationOutcome(vehicles, SeparationMeter({p.system_id: p.origin_ned_m for p in plans}))
    total = max(p.trajectory.duration_s for p in plans)
    gates: dict[int, _Gate] = {}
    streams = {}
    try:
        for system, recorder in recorders.items():
            clients[system].attach(recorder)
        for system, client in clients.items():
            for message in ("LOCAL_POSITION_NED", "ATTITUDE"):
                try:
                    client.set_message_rate(message, TELEMETRY_HZ)
                except CommandRefused as exc:
                    warn(f"system {system}: {message} at {TELEMETRY_HZ:g} Hz refused ({exc}); the score is less exact")
        for client in clients.values():  # all armed first: none waits long in offboard for the others
            if not client.telemetry.armed:
                client.arm()
        for p in plans:
            gates[p.system_id] = _Gate(setpoint_source(p.trajectory, rate_hz, p.shift_ned_m))
            streams[p.system_id] = clients[p.system_id].start_offboard(gates[p.system_id], rate_hz)
        t_go = clock.now() + 0.05  # all together, a little ahead of now
        for system, stream in streams.items():
            gates[system].start_s = t_go - stream.t0_s
            vehicles[system].t0_vehicle_s = clients[system].vehicle_time_s + (t_go - clock.now())
        next_progress = -math.inf
        while True:
            now = clock.now()
            t = now - t_go
            outcome.elapsed_s = min(max(t, 0.0), total)
            outcome.separation.sample(clients, outcome.elapsed_s)
            lost = [s for s, c in clients.items() if not c.link_ok]
            if lost:
                outcome.reason, outcome.lost = "link lost", lost
                _stop_all(clients, hold=[s for s in clients if s not in lost])
                warn(f"link lost to system{'s' if len(lost) > 1 else ''} {', '.join(map(str, lost))}: stopped "
                     "streaming to every vehicle; the others were asked to hold")
                break
            if on_progress is not None and (now >= next_progress or t >= total):
                on_progress(outcome.elapsed_s, total)
                next_progress = now + 0.5
            if t >= total + 1.0 / rate_hz:
                break
            time.sleep(sample_s / getattr(clock, "rate", 1.0))
        if outcome.reason != "link lost":
            outcome.completed, outcome.reason = True, "completed"
            for client in clients.values():
                client.stop_streams()
            _wait_covered(clients, vehicles, total, warn)
            silent: list[int] = []  # the vehicles that went silent as the formation ended
            for system, client in clients.items():
                try:
                    if finish == "hold":
                        client.hold()
                    elif finish == "land":
                        client.land()
                except LinkTimeout:
                    silent.append(system)
            if finish == "land":
                for system, client in clients.items():
                    if system not in silent:
                        client.advance_until(lambda c=client: not c.telemetry.armed, 120.0, "landing and disarm")
            if silent:
                outcome.completed, outcome.reason, outcome.lost = False, "link lost", silent
                warn(f"link lost to system{'s' if len(silent) > 1 else ''} {', '.join(map(str, silent))} at the end "
                     f"(no answer to {finish}); its offboard-loss failsafe holds it")
    except KeyboardInterrupt:
        _stop_all(clients, hold=list(clients))
        raise
    finally:
        for system, recorder in recorders.items():
            clients[system].detach(recorder)
            recorder.close()
    if outcome.completed:
        for v in vehicles.values():
            start = v.t0_vehicle_s + v.plan.join_s
            window = (start, start + v.plan.scored_s)
            v.metrics = analysis.score(analysis.reconstruct(analysis.read_tlog(v.tlog), window), settle_s)
    return outcome


def _stop_all(clients: dict[int, Client], hold: Sequence[int]) -> None:
    for client in clients.values():
        client.stop_streams()
    for system in hold:
        try:
            clients[system].hold()
        except (GroundStationError, OSError):
            pass


def _wait_covered(clients: dict[int, Client], vehicles: dict[int, VehicleOutcome], total: float,
                  warn: Callable[[str], None]) -> None:
    """Until each log holds its vehicle's state up to the end of the flight."""
    for system, client in clients.items():
        t_last = vehicles[system].t0_vehicle_s + total

        def covered(c: Client = client, t_last: float = t_last) -> bool:
            p, a = c.telemetry.position, c.telemetry.attitude
            return p is not None and a is not None and min(p.time_s, a.time_s) >= t_last - 1e-6

        try:
            client.advance_until(covered, 2.0, f"system {system}: telemetry up to the end of the flight")
        except GroundStationError as exc:
            warn(f"{exc}; its score covers less")
