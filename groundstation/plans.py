"""Mission files that ground-station users already have, read into and written from one :class:`Plan`
of MAVLink MISSION_ITEM_INT values: QGroundControl's ``.plan`` (JSON: mission, geofence, rally points)
and the ``QGC WPL 110`` text of MAVProxy and Mission Planner (``.waypoints``: a mission only).

What an item holds is what goes on the wire, decided once here for both formats:

* ``x``, ``y`` are MISSION_ITEM_INT's int32: degrees * 1e7 in the global frames, metres * 1e4 in the
  local ones (the MAVLink message definition: "local: x position in meters * 1e4"), the value itself in
  MAV_FRAME_MISSION. Degrees become integers rounded half away from zero (as MAVSDK's importer does);
  QGroundControl truncates instead (it hands a double to the int32 argument of
  ``mavlink_msg_mission_item_int_pack_chan``), which can send 1e-7 deg (1 cm) less.
* ``param1..4`` and ``z`` keep the file's doubles, so a round trip is exact; they become float32 only
  when sent. NaN means "unset" (a ``null`` in a ``.plan``); an unset x or y is INT32_MAX, MAVLink's
  unset integer.
* :attr:`Plan.mission` never holds the home: it is the list PX4 receives from QGroundControl, which
  drops its home item 0 and moves each DO_JUMP target one back (``PlanManager::writeMissionItems``).
  A DO_JUMP's ``param1`` is the seq of its target in that list. :func:`mission_with_home` gives the
  ArduPilot list (home at seq 0, as QGroundControl uploads to ArduPilot and as a WPL file holds it).
* ``current`` is 1 on the first item of each list and 0 elsewhere, as QGroundControl sends
  (``current = seq == 0``); a file's CURRENT column is not kept.

``.plan`` (QGroundControl's "Plan File Format", checked against its source):

* ``doJumpId``: a DO_JUMP's ``params[0]`` in the file is its target's doJumpId, looked up (first match)
  among the top-level SimpleItems only, as ``MissionController::_loadJsonMissionFileV2`` does; QGC
  writes doJumpId = its sequence number (home 0, then 1, 2, ... with a complex item counting each of
  its generated items), and so does :func:`write_plan`.
* ComplexItems: survey and CorridorScan keep their generated items under
  ``TransectStyleComplexItem.Items``; those are read. StructureScan and the landing patterns store only
  their pattern (QGC regenerates the items), so they are refused. Written plans hold SimpleItems only.
* geoFence (version 2) becomes fence items exactly as ``GeoFenceManager::sendToVehicle`` uploads them:
  per polygon vertex one NAV_FENCE_POLYGON_VERTEX_INCLUSION/EXCLUSION with the vertex count in param1,
  per circle one NAV_FENCE_CIRCLE_INCLUSION/EXCLUSION with the radius (m) in param1, all in
  MAV_FRAME_GLOBAL, then ``breachReturn`` as NAV_FENCE_RETURN_POINT (MAV_FRAME_GLOBAL_RELATIVE_ALT);
  autocontinue 0. Polygons come before circles, so a fence written from another order reads back
  reordered.
* rallyPoints become NAV_RALLY_POINT items (``RallyPointManager``): version 2 points
  ``[lat, lon, alt]`` in MAV_FRAME_GLOBAL_RELATIVE_ALT, version 3 points with their own ``frame``;
  autocontinue 0. Version 2 is written when every frame allows it (the version MAVSDK reads).

WPL: item 0 is the home (ArduPilot's convention, QGroundControl reads it so too): it becomes
:attr:`Plan.home` (its altitude taken as AMSL, its frame not checked, as QGC does), the items after it
become :attr:`Plan.mission` with seq and DO_JUMP targets one less. Written files put the home back.

MAVSDK's ``mission_raw.import_qgroundcontrol_mission`` (MAVSDK 4) differs from QGroundControl:
DO_JUMP ``param1`` is the file's doJumpId unresolved, so for PX4 it points one item past the target
QGC would send; for ArduPilot it adds the home in MAV_FRAME_GLOBAL_INT with ``current`` 0 (QGC:
MAV_FRAME_GLOBAL, ``current`` 1 on the home); it reads only survey complex items of version 5 and
rally points of version 2; an unset x/y becomes 0; local-frame x/y are scaled by 1e7. Its WPL import
(``import_mission_planner_mission``) keeps the home line as the first waypoint for PX4 and adds a second
home in front of it for ArduPilot. tests/test_plans.py checks the DO_JUMP, home and WPL departures.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from pymavlink.dialects.v20 import common as M

from sim.errors import ConfigError

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
GLOBAL_FRAMES = frozenset({
    M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
DEGE7_PER_DEG = 1e7  # x, y of the global frames
WIRE_PER_M = 1e4  # x, y of the local frames

_T = TypeVar("_T")
_POLYGON = {True: M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, False: M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION}
_CIRCLE = {True: M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, False: M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION}
_RALLY_V3_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT)
_WITH_ITEMS = ("survey", "CorridorScan")  # TransectStyleComplexItem: the generated items are stored
_REGENERATED = ("StructureScan", "fwLandingPattern", "vtolLandingPattern")
WPL_HEADER = "QGC WPL 110"
WPL_COLUMNS = ("INDEX", "CURRENT", "FRAME", "COMMAND", "P1", "P2", "P3", "P4", "X", "Y", "Z", "AUTOCONTINUE")


@dataclasses.dataclass(frozen=True, eq=False)
class MissionItem:
    """One MISSION_ITEM_INT, its fields as sent (target ids aside). Equal items compare equal with NaN
    params too: NaN is a value here ("unset"), not an unknown."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION

    def __post_init__(self) -> None:
        for name, low, high in (("seq", 0, 65535), ("frame", 0, 255), ("command", 0, 65535), ("current", 0, 255),
                                ("autocontinue", 0, 255), ("x", INT32_MIN, INT32_MAX), ("y", INT32_MIN, INT32_MAX),
                                ("mission_type", MISSION, RALLY)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ConfigError(f"{name}: {value!r} is not an integer in {low}..{high}")
        for name in ("param1", "param2", "param3", "param4", "z"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{name}: {value!r} is not a number")
            object.__setattr__(self, name, float(value))

    def _key(self) -> tuple[Any, ...]:
        values = (getattr(self, f.name) for f in dataclasses.fields(self))
        return tuple(None if isinstance(v, float) and math.isnan(v) else v for v in values)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MissionItem) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    @property
    def params(self) -> tuple[float, float, float, float]:
        return self.param1, self.param2, self.param3, self.param4

    @property
    def lat_deg(self) -> float:
        """Latitude of a global-frame item; NaN where x is unset."""
        return self._deg(self.x)

    @property
    def lon_deg(self) -> float:
        """Longitude of a global-frame item; NaN where y is unset."""
        return self._deg(self.y)

    def _deg(self, wire: int) -> float:
        if self.frame not in GLOBAL_FRAMES:
            raise ValueError(f"frame {self.frame} is not a global frame: x and y are no latitude and longitude")
        return _from_wire(wire, self.frame)

    @classmethod
    def from_deg(cls, command: int, lat_deg: float, lon_deg: float, alt_m: float, *,
                 frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT, params: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
                 seq: int = 0, current: int = 0, autocontinue: int = 1, mission_type: int = MISSION) -> MissionItem:
        """An item at a geodetic position (degrees; NaN for unset). The default frame, altitude relative to
        home, is the one QGroundControl gives waypoints."""
        if frame not in GLOBAL_FRAMES:
            raise ConfigError(f"frame {frame} is not a global frame")
        if len(params) != 4:
            raise ConfigError(f"params: {len(params)} values, expected 4 (param1..param4)")
        x = _coordinate_to_wire(lat_deg, frame, "latitude")
        y = _coordinate_to_wire(lon_deg, frame, "longitude")
        return cls(seq, frame, command, current, autocontinue, *params, x, y, alt_m, mission_type)


@dataclasses.dataclass(frozen=True)
class HomePosition:
    """The planned home: geodetic position in degrees, altitude in metres above mean sea level."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclasses.dataclass(frozen=True)
class Plan:
    """A mission (without the home; see the module's notes), a fence and rally points, each a list as
    uploaded (seq 0, 1, ...; build one with :func:`numbered`), and the plan's metadata. ``firmware_type``
    is a MAV_AUTOPILOT, ``vehicle_type`` a MAV_TYPE; it, the speeds and the home are None where the file
    does not say (a WPL file says none of them but the home)."""

    mission: tuple[MissionItem, ...] = ()
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    home: HomePosition | None = None
    cruise_speed_m_s: float | None = None
    hover_speed_m_s: float | None = None
    firmware_type: int = M.MAV_AUTOPILOT_GENERIC
    vehicle_type: int | None = None

    def __post_init__(self) -> None:
        for name, kind in (("mission", MISSION), ("fence", FENCE), ("rally", RALLY)):
            items = tuple(getattr(self, name))
            object.__setattr__(self, name, items)
            for i, item in enumerate(items):
                if item.seq != i or item.mission_type != kind:
                    raise ConfigError(f"{name}[{i}]: seq {item.seq}, mission_type {item.mission_type}; expected seq "
                                      f"{i}, mission_type {kind} (numbered() gives these)")
        for i, item in enumerate(self.mission):
            problem = _jump_problem(item, len(self.mission))
            if problem:
                raise ConfigError(f"mission[{i}]: {problem}")


def numbered(items: Iterable[MissionItem], mission_type: int = MISSION) -> tuple[MissionItem, ...]:
    """``items`` as one list is uploaded: seq 0, 1, ... in order, ``current`` 1 on the first item only
    (QGroundControl's convention), all of ``mission_type``."""
    return tuple(dataclasses.replace(item, seq=i, current=int(i == 0), mission_type=mission_type)
                 for i, item in enumerate(items))


def mission_with_home(plan: Plan) -> tuple[MissionItem, ...]:
    """The mission as QGroundControl uploads it to ArduPilot: the planned home at seq 0 (NAV_WAYPOINT,
    MAV_FRAME_GLOBAL, altitude AMSL, ``current`` 1), then the mission with DO_JUMP targets one later."""
    if plan.home is None:
        raise ConfigError("the plan has no home position for item 0")
    home = MissionItem.from_deg(M.MAV_CMD_NAV_WAYPOINT, plan.home.lat_deg, plan.home.lon_deg, plan.home.alt_amsl_m,
                                frame=M.MAV_FRAME_GLOBAL)
    return numbered([home, *(_shift_jump(item, +1) for item in plan.mission)])


def _shift_jump(item: MissionItem, by: int) -> MissionItem:
    if item.command != M.MAV_CMD_DO_JUMP:
        return item
    return dataclasses.replace(item, param1=item.param1 + by)


def _jump_problem(item: MissionItem, count: int) -> str | None:
    """Why a DO_JUMP's target (param1, a seq) is no item of a list of ``count``; None if it is one."""
    if item.command != M.MAV_CMD_DO_JUMP:
        return None
    target = item.param1
    if not math.isfinite(target) or target != int(target) or not 0 <= target < count:
        return f"DO_JUMP to {target:g}, which is no item of this mission (0..{count - 1})"
    return None


# -- x and y: the one scaling of both formats ------------------------------------------------------------

def _wire_per_unit(frame: int) -> float:
    if frame in GLOBAL_FRAMES:
        return DEGE7_PER_DEG
    if frame == M.MAV_FRAME_MISSION:
        return 1.0
    return WIRE_PER_M


def _to_wire(value: float, frame: int) -> int:
    """A file's param5/param6 (degrees, metres, or the raw value) as MISSION_ITEM_INT's x/y."""
    if math.isnan(value):
        return INT32_MAX
    if math.isinf(value):
        raise ConfigError(f"infinite: {value}")
    scaled = value * _wire_per_unit(frame)
    wire = int(math.copysign(math.floor(abs(scaled) + 0.5), scaled))  # std::round, as MAVSDK rounds
    if not INT32_MIN <= wire <= INT32_MAX:
        raise ConfigError(f"{value!r} does not fit MISSION_ITEM_INT's int32 in frame {frame}")
    return wire


def _from_wire(wire: int, frame: int) -> float:
    return math.nan if wire == INT32_MAX else wire / _wire_per_unit(frame)


def _coordinate_to_wire(value: float, frame: int, axis: str) -> int:
    limit = 90.0 if axis == "latitude" else 180.0
    if frame in GLOBAL_FRAMES and abs(value) > limit:  # NaN passes: unset
        raise ConfigError(f"{value!r} is no {axis} (|{axis}| <= {limit:g} deg)")
    return _to_wire(value, frame)


def _at(where: str, check: Callable[..., _T], *args: Any) -> _T:
    """``check(*args)``, its ConfigError prefixed with ``where``."""
    try:
        return check(*args)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


# -- reading JSON values with errors that name the field ---------------------------------------------------

def _shown(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _member(obj: dict[str, Any], key: str, where: str) -> Any:
    if key not in obj:
        raise ConfigError(f"{where}: missing key {key!r}")
    return obj[key]


def _object(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: not a JSON object: {_shown(value)}")
    return value


def _array(value: Any, where: str) -> list[Any]:
    if not isinstance(value, list):
        raise ConfigError(f"{where}: not an array: {_shown(value)}")
    return value


def _number(value: Any, where: str, null_is_nan: bool = False) -> float:
    if value is None and null_is_nan:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: not a number: {_shown(value)}")
    return float(value)


def _integer(value: Any, where: str) -> int:
    number = _number(value, where)
    if not math.isfinite(number) or number != int(number):
        raise ConfigError(f"{where}: not an integer: {_shown(value)}")
    return int(number)


def _boolean(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: not true or false: {_shown(value)}")
    return value


def _version(obj: dict[str, Any], where: str, supported: Sequence[int]) -> int:
    version = _integer(_member(obj, "version", where), f"{where}: version")
    if version not in supported:
        raise ConfigError(f"{where}: version {version} is not supported (supported: {', '.join(map(str, supported))})")
    return version


def _position(value: Any, where: str, with_alt: bool) -> tuple[float, ...]:
    """``[lat, lon]`` or ``[lat, lon, alt]`` (degrees, metres), as QGroundControl stores coordinates."""
    values = _array(value, where)
    names = ("latitude", "longitude", "altitude")[: 3 if with_alt else 2]
    if len(values) != len(names):
        raise ConfigError(f"{where}: {len(values)} values, expected {len(names)} ({', '.join(names)})")
    numbers = tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(values))
    for i, axis in enumerate(names[:2]):
        _at(f"{where}[{i}]", _coordinate_to_wire, numbers[i], M.MAV_FRAME_GLOBAL, axis)
    return numbers


# -- .plan --------------------------------------------------------------------------------------------------

def read_plan(path: str | Path) -> Plan:
    """A QGroundControl ``.plan`` file; :class:`ConfigError` naming the file, item and field if it is bad."""
    return read_plan_text(_read_text(path), str(path))


def read_plan_text(text: str, source: str = "<plan>") -> Plan:
    try:
        root = _object(_parse_json(text), "top level")
        if _member(root, "fileType", "top level") != "Plan":
            raise ConfigError(f"fileType: {_shown(root['fileType'])}, expected \"Plan\"")
        _version(root, "top level", (1,))
        mission, home, metadata = _read_mission(_object(_member(root, "mission", "top level"), "mission"))
        fence = _read_fence(_object(_member(root, "geoFence", "top level"), "geoFence"))
        rally = _read_rally(_object(_member(root, "rallyPoints", "top level"), "rallyPoints"))
        return Plan(mission, fence, rally, home, **metadata)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None


def _parse_json(text: str) -> Any:
    def refuse(constant: str) -> None:  # Python's json would take these; JSON (and QGC) has only null
        raise ConfigError(f"not JSON: {constant} (a .plan writes an unset value as null)")

    try:
        return json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as err:
        raise ConfigError(f"not JSON: {err.msg} at line {err.lineno} column {err.colno}") from None


def _read_mission(obj: dict[str, Any]) -> tuple[tuple[MissionItem, ...], HomePosition, dict[str, Any]]:
    _version(obj, "mission", (2,))
    metadata: dict[str, Any] = {"firmware_type": _integer(_member(obj, "firmwareType", "mission"),
                                                          "mission: firmwareType")}
    if "vehicleType" in obj:
        metadata["vehicle_type"] = _integer(obj["vehicleType"], "mission: vehicleType")
    for key, name in (("cruiseSpeed", "cruise_speed_m_s"), ("hoverSpeed", "hover_speed_m_s")):
        if key in obj:
            metadata[name] = _number(obj[key], f"mission: {key}")
    home = HomePosition(*_position(_member(obj, "plannedHomePosition", "mission"), "mission: plannedHomePosition",
                                   with_alt=True))
    items: list[MissionItem] = []
    jump_targets: dict[int, int] = {}  # doJumpId -> index in items; top-level SimpleItems only, as QGC
    jumps: list[tuple[int, str]] = []
    for i, value in enumerate(_array(_member(obj, "items", "mission"), "mission: items")):
        where = f"mission item {i}"
        entry = _object(value, where)
        kind = _member(entry, "type", where)
        if kind == "SimpleItem":
            item, jump_id = _read_simple(entry, where)
            if jump_id is not None:
                jump_targets.setdefault(jump_id, len(items))
            if item.command == M.MAV_CMD_DO_JUMP:
                jumps.append((len(items), where))
            items.append(item)
        elif kind == "ComplexItem":
            items.extend(_read_complex(entry, where))
        else:
            raise ConfigError(f"{where}: type: {_shown(kind)}, expected \"SimpleItem\" or \"ComplexItem\"")
    for index, where in jumps:
        target = items[index].param1
        target_id = int(target) if math.isfinite(target) and target == int(target) else None
        if target_id not in jump_targets:
            raise ConfigError(f"{where}: params[0]: DO_JUMP to doJumpId {target:g}, which no SimpleItem has")
        items[index] = dataclasses.replace(items[index], param1=float(jump_targets[target_id]))
    return numbered(items), home, metadata


def _read_simple(entry: dict[str, Any], where: str) -> tuple[MissionItem, int | None]:
    """One SimpleItem (seq and current left 0) and its doJumpId, if it has one."""
    command = _integer(_member(entry, "command", where), f"{where}: command")
    frame = _integer(_member(entry, "frame", where), f"{where}: frame")
    autocontinue = _boolean(_member(entry, "autoContinue", where), f"{where}: autoContinue")
    params = _array(_member(entry, "params", where), f"{where}: params")
    if len(params) != 7:
        raise ConfigError(f"{where}: params: {len(params)} values, expected 7 (param1..param4, x, y, z)")
    p = [_number(v, f"{where}: params[{k}]", null_is_nan=True) for k, v in enumerate(params)]
    x = _at(f"{where}: params[4]", _coordinate_to_wire, p[4], frame, "latitude")
    y = _at(f"{where}: params[5]", _coordinate_to_wire, p[5], frame, "longitude")
    jump_id = _integer(entry["doJumpId"], f"{where}: doJumpId") if "doJumpId" in entry else None
    item = _at(where, MissionItem, 0, frame, command, 0, int(autocontinue), *p[:4], x, y, p[6])
    return item, jump_id


def _read_complex(entry: dict[str, Any], where: str) -> list[MissionItem]:
    kind = _member(entry, "complexItemType", where)
    if kind in _REGENERATED:
        raise ConfigError(f"{where}: complexItemType {kind}: QGroundControl stores no generated items for it "
                          "(it rebuilds them from the pattern), so there are none to read")
    if kind not in _WITH_ITEMS:
        raise ConfigError(f"{where}: complexItemType: {_shown(kind)}, expected one of {', '.join(_WITH_ITEMS)}")
    inner = f"{where}: TransectStyleComplexItem"
    stored = _array(_member(_object(_member(entry, "TransectStyleComplexItem", where), inner), "Items", inner),
                    f"{inner}.Items")
    if not stored:
        raise ConfigError(f"{inner}.Items: empty")
    items = []
    for k, value in enumerate(stored):
        at = f"{inner}.Items[{k}]"
        item, _ = _read_simple(_object(value, at), at)
        # QGC resolves no doJumpId in here: a DO_JUMP keeps its sequence number and loses the home
        items.append(_shift_jump(item, -1))
    return items


def _read_fence(obj: dict[str, Any]) -> tuple[MissionItem, ...]:
    _version(obj, "geoFence", (2,))
    items = []
    for i, value in enumerate(_array(_member(obj, "polygons", "geoFence"), "geoFence: polygons")):
        where = f"geoFence polygon {i}"
        polygon, inclusion = _fence_shape(value, where)
        vertices = _array(_member(polygon, "polygon", where), f"{where}: polygon")
        if len(vertices) < 3:
            raise ConfigError(f"{where}: polygon: {len(vertices)} vertices, a polygon needs at least 3")
        for k, vertex in enumerate(vertices):
            lat, lon = _position(vertex, f"{where}: polygon[{k}]", with_alt=False)
            items.append(MissionItem.from_deg(_POLYGON[inclusion], lat, lon, 0.0, frame=M.MAV_FRAME_GLOBAL,
                                              params=(len(vertices), 0.0, 0.0, 0.0), autocontinue=0))
    for i, value in enumerate(_array(_member(obj, "circles", "geoFence"), "geoFence: circles")):
        where = f"geoFence circle {i}"
        circle, inclusion = _fence_shape(value, where)
        shape = _object(_member(circle, "circle", where), f"{where}: circle")
        lat, lon = _position(_member(shape, "center", f"{where}: circle"), f"{where}: circle: center", with_alt=False)
        radius_m = _number(_member(shape, "radius", f"{where}: circle"), f"{where}: circle: radius")
        if not radius_m > 0.0:
            raise ConfigError(f"{where}: circle: radius: {radius_m:g} m, expected > 0")
        items.append(MissionItem.from_deg(_CIRCLE[inclusion], lat, lon, 0.0, frame=M.MAV_FRAME_GLOBAL,
                                          params=(radius_m, 0.0, 0.0, 0.0), autocontinue=0))
    if "breachReturn" in obj:
        lat, lon, alt_m = _position(obj["breachReturn"], "geoFence: breachReturn", with_alt=True)
        items.append(MissionItem.from_deg(M.MAV_CMD_NAV_FENCE_RETURN_POINT, lat, lon, alt_m, autocontinue=0))
    return numbered(items, FENCE)


def _fence_shape(value: Any, where: str) -> tuple[dict[str, Any], bool]:
    """A geoFence polygon or circle object (version 1, what QGC 4 writes) and whether it is an inclusion."""
    shape = _object(value, where)
    _version(shape, where, (1,))
    return shape, _boolean(_member(shape, "inclusion", where), f"{where}: inclusion")


def _read_rally(obj: dict[str, Any]) -> tuple[MissionItem, ...]:
    version = _version(obj, "rallyPoints", (2, 3))
    items = []
    for i, value in enumerate(_array(_member(obj, "points", "rallyPoints"), "rallyPoints: points")):
        where = f"rally point {i}"
        frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
        if version == 3:
            point = _object(value, where)
            frame = _integer(_member(point, "frame", where), f"{where}: frame")
            if frame not in _RALLY_V3_FRAMES:
                raise ConfigError(f"{where}: frame: {frame}, expected one of {_RALLY_V3_FRAMES}")
            value = _member(point, "coordinate", where)
        lat, lon, alt_m = _position(value, where if version == 2 else f"{where}: coordinate", with_alt=True)
        items.append(MissionItem.from_deg(M.MAV_CMD_NAV_RALLY_POINT, lat, lon, alt_m, frame=frame, autocontinue=0))
    return numbered(items, RALLY)


def write_plan(plan: Plan, path: str | Path) -> None:
    Path(path).write_text(write_plan_text(plan), encoding="utf-8")


def write_plan_text(plan: Plan) -> str:
    """The plan as QGroundControl writes one (keys sorted, 4-space indent); NaN becomes ``null``."""
    if plan.home is None:
        raise ConfigError("the plan has no home position (a .plan needs plannedHomePosition)")
    home = plan.home
    mission: dict[str, Any] = {
        "version": 2,
        "firmwareType": plan.firmware_type,
        "plannedHomePosition": [_json_number(v, "home") for v in (home.lat_deg, home.lon_deg, home.alt_amsl_m)],
        "items": [_simple_json(item, f"mission[{i}]") for i, item in enumerate(plan.mission)],
    }
    for key, value in (("vehicleType", plan.vehicle_type), ("cruiseSpeed", plan.cruise_speed_m_s),
                       ("hoverSpeed", plan.hover_speed_m_s)):
        if value is not None:
            mission[key] = _json_number(value, key)
    root = {"fileType": "Plan", "groundStation": "quadfcu", "version": 1, "mission": mission,
            "geoFence": _fence_json(plan.fence), "rallyPoints": _rally_json(plan.rally)}
    return json.dumps(root, indent=4, sort_keys=True, allow_nan=False) + "\n"


def _json_number(value: float, where: str) -> float | int | None:
    if math.isnan(value):
        return None
    if math.isinf(value):
        raise ConfigError(f"{where}: infinite, which a .plan cannot hold")
    return int(value) if value == int(value) and abs(value) < 2**53 else value


def _file_params(item: MissionItem) -> list[float]:
    """param1..param4, x, y, z as the files hold them: x, y unscaled (degrees, metres, raw)."""
    return [*item.params, _from_wire(item.x, item.frame), _from_wire(item.y, item.frame), item.z]


def _simple_json(item: MissionItem, where: str) -> dict[str, Any]:
    params = _file_params(item)
    if item.command == M.MAV_CMD_DO_JUMP:
        params[0] += 1  # the target's doJumpId: its seq with QGC's home at 0
    return {"type": "SimpleItem", "command": item.command, "frame": item.frame,
            "autoContinue": bool(item.autocontinue), "doJumpId": item.seq + 1,
            "params": [_json_number(v, f"{where}: params[{k}]") for k, v in enumerate(params)]}


def _lat_lon(item: MissionItem, where: str) -> list[float | int | None]:
    return [_json_number(_at(where, _checked_deg, item, axis), where) for axis in ("lat_deg", "lon_deg")]


def _checked_deg(item: MissionItem, axis: str) -> float:
    try:
        return float(getattr(item, axis))
    except ValueError as err:
        raise ConfigError(str(err)) from None


def _fence_json(items: Sequence[MissionItem]) -> dict[str, Any]:
    polygons: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    fence: dict[str, Any] = {"version": 2, "polygons": polygons, "circles": circles}
    i = 0
    while i < len(items):
        item, where = items[i], f"fence[{i}]"
        if item.command in _POLYGON.values():
            count = item.param1
            vertices = items[i:i + int(count)] if math.isfinite(count) and count == int(count) else ()
            if count < 3 or len(vertices) != count or any(v.command != item.command or v.param1 != count
                                                          for v in vertices):
                raise ConfigError(f"{where}: a polygon of {count:g} vertices (param1) needs that many items of "
                                  f"command {item.command} with that param1, and at least 3")
            polygons.append({"version": 1, "inclusion": item.command == _POLYGON[True],
                             "polygon": [_lat_lon(v, f"fence[{i + k}]") for k, v in enumerate(vertices)]})
            i += len(vertices)
            continue
        if item.command in _CIRCLE.values():
            circles.append({"version": 1, "inclusion": item.command == _CIRCLE[True],
                            "circle": {"center": _lat_lon(item, where), "radius": _json_number(item.param1, where)}})
        elif item.command == M.MAV_CMD_NAV_FENCE_RETURN_POINT and "breachReturn" not in fence:
            fence["breachReturn"] = [*_lat_lon(item, where), _json_number(item.z, where)]
        else:
            raise ConfigError(f"{where}: command {item.command} has no place in a .plan geoFence (polygon "
                              "vertices, circles and one return point)")
        i += 1
    return fence


def _rally_json(items: Sequence[MissionItem]) -> dict[str, Any]:
    def point(item: MissionItem, i: int) -> list[float | int | None]:
        if item.command != M.MAV_CMD_NAV_RALLY_POINT:
            raise ConfigError(f"rally[{i}]: command {item.command}, expected NAV_RALLY_POINT")
        return [*_lat_lon(item, f"rally[{i}]"), _json_number(item.z, f"rally[{i}]")]

    if all(item.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT for item in items):
        return {"version": 2, "points": [point(item, i) for i, item in enumerate(items)]}
    for i, item in enumerate(items):
        if item.frame not in _RALLY_V3_FRAMES:
            raise ConfigError(f"rally[{i}]: frame {item.frame}, a .plan holds rally points in {_RALLY_V3_FRAMES}")
    return {"version": 3, "points": [{"coordinate": point(item, i), "frame": item.frame}
                                     for i, item in enumerate(items)]}


# -- QGC WPL 110 --------------------------------------------------------------------------------------------

def read_wpl(path: str | Path) -> Plan:
    """A ``QGC WPL 110`` file (MAVProxy, Mission Planner); :class:`ConfigError` naming the file and line."""
    return read_wpl_text(_read_text(path), str(path))


def read_wpl_text(text: str, source: str = "<waypoints>") -> Plan:
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        first = lines[0] if lines else ""
        raise ConfigError(f"{source}: line 1: {first[:40]!r}, expected {WPL_HEADER!r}")
    items: list[MissionItem] = []
    numbers = []
    for number, line in enumerate(lines[1:], start=2):
        if line.strip() and not line.lstrip().startswith("#"):
            items.append(_at(f"{source}: line {number}", _wpl_item, line, len(items)))
            numbers.append(number)
    if not items:
        return Plan()
    first = items[0]
    if first.frame not in GLOBAL_FRAMES:
        raise ConfigError(f"{source}: line {numbers[0]}: item 0, the home, is in frame {first.frame}, not a "
                          "global frame")
    home = HomePosition(first.lat_deg, first.lon_deg, first.z)
    mission = numbered(_shift_jump(item, -1) for item in items[1:])
    for item, number in zip(mission, numbers[1:]):
        problem = _jump_problem(item, len(mission))
        if problem:
            raise ConfigError(f"{source}: line {number}: {problem} (counted without the home, item 0)")
    return Plan(mission=mission, home=home)


def _wpl_item(line: str, index: int) -> MissionItem:
    fields = line.split()  # tabs by the format; spaces taken too
    if len(fields) != len(WPL_COLUMNS):
        raise ConfigError(f"{len(fields)} fields, expected {len(WPL_COLUMNS)} ({' '.join(WPL_COLUMNS)})")
    value = dict(zip(WPL_COLUMNS, fields))

    def integer(column: str) -> int:
        try:
            return int(value[column])
        except ValueError:
            raise ConfigError(f"{column}: not an integer: {value[column]!r}") from None

    def number(column: str) -> float:
        try:
            return float(value[column])
        except ValueError:
            raise ConfigError(f"{column}: not a number: {value[column]!r}") from None

    if integer("INDEX") != index:
        raise ConfigError(f"INDEX: {value['INDEX']}, expected {index} (items are numbered 0, 1, ... in order)")
    frame = integer("FRAME")
    x = _at("X", _coordinate_to_wire, number("X"), frame, "latitude")
    y = _at("Y", _coordinate_to_wire, number("Y"), frame, "longitude")
    return MissionItem(index, frame, integer("COMMAND"), integer("CURRENT"), integer("AUTOCONTINUE"),
                       number("P1"), number("P2"), number("P3"), number("P4"), x, y, number("Z"))


def write_wpl(plan: Plan, path: str | Path) -> None:
    Path(path).write_text(write_wpl_text(plan), encoding="utf-8")


def write_wpl_text(plan: Plan) -> str:
    """The mission as a ``QGC WPL 110`` file, the home as item 0 (fence and rally points have no place
    in it). A plan without home and mission gives the header alone."""
    lines = [WPL_HEADER]
    if plan.home is not None or plan.mission:
        for item in mission_with_home(plan):
            fields = (item.seq, item.current, item.frame, item.command, *_file_params(item), item.autocontinue)
            lines.append("\t".join(_wpl_number(v) for v in fields))
    return "\n".join(lines) + "\n"


def _wpl_number(value: float) -> str:
    if math.isfinite(value) and value == int(value) and abs(value) < 2**53:
        return str(int(value))
    return repr(float(value))  # the shortest text that reads back to the same double; "nan" as MAVProxy


def _read_text(path: str | Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8-sig")  # a byte-order mark, as Windows editors write, dropped
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
