"""groundstation.plans: QGroundControl .plan and QGC WPL 110 files read and written, bad files refused with
the file, item (or line) and field named, and the sample plan read as MAVSDK's own importer reads it.

tests/data/sample.plan is hand-written in QGroundControl's documented schema (its "Plan File Format"
page; doJumpIds as QGC numbers them: home 0, then 1, 2, ...; a survey's stored Items counted one by
one). tests/data/sample.waypoints is a Mission Planner style file (item 0 the home).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from groundstation import plans
from groundstation.plans import HomePosition, MissionItem, Plan
from sim.errors import ConfigError

from .mavsdk_helpers import DRONES, quadfcu

DATA = Path(__file__).parent / "data"
SAMPLE_PLAN = DATA / "sample.plan"
SAMPLE_WPL = DATA / "sample.waypoints"
FIELDS = [f.name for f in dataclasses.fields(MissionItem)]


def sample_json() -> dict:
    return json.loads(SAMPLE_PLAN.read_text())


def as_sent(item) -> tuple:
    """The fields of an item (ours or MAVSDK's) as MISSION_ITEM_INT carries them: floats as float32, NaN
    as None, so that NaN compares equal."""
    out = []
    for name in FIELDS:
        value = getattr(item, name)
        if name.startswith("param") or name == "z":
            value = float(np.float32(value))
            value = None if math.isnan(value) else value
        out.append(int(value) if isinstance(value, int) else value)
    return tuple(out)


def sent(items) -> list[tuple]:
    return [as_sent(item) for item in items]


# -- the sample plan, item by item ----------------------------------------------------------------------------

def test_the_sample_plan_reads_as_qgc_uploads_it_to_px4():
    plan = plans.read_plan(SAMPLE_PLAN)
    assert plan.home == HomePosition(47.397742, 8.545594, 488.0)
    assert (plan.cruise_speed_m_s, plan.hover_speed_m_s) == (15.0, 5.0)
    assert (plan.firmware_type, plan.vehicle_type) == (M.MAV_AUTOPILOT_PX4, M.MAV_TYPE_QUADROTOR)

    mission = plan.mission
    # 5 SimpleItems, the survey's 8 stored items, DO_JUMP, RTL: seq 0.. with the home dropped
    assert [item.command for item in mission] == [22, 16, 178, 16, 2000, *[16, 206] * 4, 177, 20]
    assert [item.seq for item in mission] == list(range(15))
    assert [item.current for item in mission] == [1] + [0] * 14
    takeoff, waypoint, speed, _, camera = mission[:5]
    assert math.isnan(takeoff.param4) and takeoff.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT  # null: NaN
    assert (takeoff.x, takeoff.y, takeoff.z) == (473977420, 85455940, 10.0)
    assert (takeoff.lat_deg, takeoff.lon_deg) == pytest.approx((47.397742, 8.545594), abs=1e-9)
    assert waypoint.params == (2.0, 1.5, 0.0, 90.0)  # hold s, acceptance m, pass-through, yaw deg
    assert speed.params == (1.0, 4.0, -1.0, 0.0) and speed.frame == M.MAV_FRAME_MISSION
    assert (camera.command, camera.param3) == (M.MAV_CMD_IMAGE_START_CAPTURE, 1.0)
    survey = mission[5:13]
    assert [(item.x, item.y, item.z) for item in survey[::2]] == [
        (473990000, 85445000, 30.0), (473990000, 85455000, 30.0),
        (473993000, 85455000, 30.0), (473993000, 85445000, 30.0)]
    assert [item.param1 for item in survey[1::2]] == [20.0, 0.0, 20.0, 0.0]  # trigger distance on, off
    jump = mission[13]
    assert jump.params[:2] == (1.0, 1.0)  # doJumpId 2 is the first waypoint, seq 1 once home is gone
    assert mission[jump.seq].command == M.MAV_CMD_DO_JUMP and mission[1] == waypoint

    fence = plan.fence
    assert [(item.command, item.frame, item.param1) for item in fence] == (
        [(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_FRAME_GLOBAL, 4.0)] * 4
        + [(M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, M.MAV_FRAME_GLOBAL, 25.0)])
    assert [(item.x, item.y) for item in fence] == [(474003000, 85432000), (474003000, 85480000),
                                                    (473968000, 85480000), (473968000, 85432000),
                                                    (473982000, 85440000)]
    assert {(item.mission_type, item.autocontinue, item.z) for item in fence} == {(M.MAV_MISSION_TYPE_FENCE, 0, 0.0)}
    assert [item.current for item in fence] == [1, 0, 0, 0, 0]

    assert sent(plan.rally) == [
        (0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_RALLY_POINT, 1, 0, 0.0, 0.0, 0.0, 0.0,
         473975000, 85450000, 30.0, M.MAV_MISSION_TYPE_RALLY),
        (1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_RALLY_POINT, 0, 0, 0.0, 0.0, 0.0, 0.0,
         473995000, 85465000, 40.0, M.MAV_MISSION_TYPE_RALLY)]


def test_degrees_round_to_the_nearest_dege7_where_qgc_truncates():
    """47.3993 deg * 1e7 is 473992999.99999994 as a double: QGC passes it to the int32 argument of
    mavlink_msg_mission_item_int_pack_chan and sends 473992999; MAVSDK and this module round."""
    assert int(47.3993 * 1e7) == 473992999
    assert plans.read_plan(SAMPLE_PLAN).mission[9].x == 473993000  # the survey's third waypoint
    assert MissionItem.from_deg(16, -47.3985099, 0.0, 0.0).x == -473985099  # half away from zero, both signs


def test_do_jump_targets_are_found_by_doJumpId_not_by_position():
    """QGC looks the target's doJumpId up; ids need not be the sequence numbers QGC itself writes."""
    data = sample_json()
    for entry in data["mission"]["items"]:
        if entry["type"] == "SimpleItem":
            entry["doJumpId"] += 100
    data["mission"]["items"][6]["params"][0] = 102  # still the first waypoint
    assert plans.read_plan_text(json.dumps(data)) == plans.read_plan(SAMPLE_PLAN)
    data["mission"]["items"][6]["params"][0] = 104  # the second waypoint: seq 3
    assert plans.read_plan_text(json.dumps(data)).mission[13].param1 == 3.0


def test_a_corridor_scan_is_read_from_its_stored_items_and_a_structure_scan_is_refused():
    data = sample_json()
    survey = data["mission"]["items"][5]
    corridor = {"type": "ComplexItem", "complexItemType": "CorridorScan", "version": 2, "CorridorWidth": 30,
                "EntryPoint": 0, "polyline": [[47.399, 8.5445], [47.399, 8.5455]],
                "TransectStyleComplexItem": survey["TransectStyleComplexItem"]}
    data["mission"]["items"][5] = corridor
    assert plans.read_plan_text(json.dumps(data)) == plans.read_plan(SAMPLE_PLAN)

    data["mission"]["items"][5] = {"type": "ComplexItem", "complexItemType": "StructureScan", "version": 3,
                                   "polygon": survey["polygon"], "Layers": 1, "StructureHeight": 25}
    with pytest.raises(ConfigError, match=r"^<plan>: mission item 5: complexItemType StructureScan: "
                                          r"QGroundControl stores no generated items"):
        plans.read_plan_text(json.dumps(data))


def test_mission_with_home_is_qgcs_ardupilot_upload():
    plan = plans.read_plan(SAMPLE_PLAN)
    with_home = plans.mission_with_home(plan)
    home = with_home[0]
    assert as_sent(home) == (0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0.0, 0.0, 0.0, 0.0,
                             473977420, 85455940, 488.0, M.MAV_MISSION_TYPE_MISSION)
    assert [item.seq for item in with_home] == list(range(16))
    assert [item.current for item in with_home] == [1] + [0] * 15
    assert with_home[14].param1 == 2.0  # DO_JUMP: the first waypoint is seq 2 behind the home
    rest = [dataclasses.replace(item, seq=item.seq - 1, current=0, param1=item.param1 - (item.command == 177))
            for item in with_home[1:]]
    assert rest == [dataclasses.replace(item, current=0) for item in plan.mission]


# -- round trips --------------------------------------------------------------------------------------------

def test_the_sample_plan_survives_write_and_read():
    plan = plans.read_plan(SAMPLE_PLAN)
    text = plans.write_plan_text(plan)
    assert plans.read_plan_text(text) == plan
    written = json.loads(text)
    items = written["mission"]["items"]
    assert {entry["type"] for entry in items} == {"SimpleItem"}  # the survey written as its items
    assert [entry["doJumpId"] for entry in items] == list(range(1, 16))
    assert items[13]["params"][0] == 2  # DO_JUMP by doJumpId
    assert items[0]["params"][3] is None  # NaN as null
    assert written["rallyPoints"]["version"] == 2 and written["geoFence"]["polygons"][0]["polygon"][0] == [47.4003,
                                                                                                       8.5432]
    assert plans.write_plan_text(plans.read_plan_text(text)) == text


def test_a_plan_with_every_kind_of_frame_survives_write_and_read(tmp_path):
    """NaN params and unset x/y, a local-frame item (x, y in metres * 1e4), MAV_FRAME_MISSION (raw), a terrain
    frame, a breach return point and rally points in several frames (written as rallyPoints version 3)."""
    nan = math.nan
    mission = plans.numbered([
        MissionItem.from_deg(M.MAV_CMD_NAV_TAKEOFF, 47.1, 8.2, 5.0, params=(nan, nan, nan, nan)),
        MissionItem(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.5, 0.0, nan, 123456, -20000, -7.5),
        MissionItem(0, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0.0, 0.0, 0.0, 0.0, 1, 0, 0.0),
        MissionItem.from_deg(M.MAV_CMD_NAV_LOITER_TIME, nan, nan, 12.25, frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                             params=(30.0, 0.0, 0.0, 0.0)),
        MissionItem(0, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_JUMP, 0, 1, 1.0, 2.0, 0.0, 0.0, 0, 0, 0.0),
    ])
    fence = plans.numbered([
        *(MissionItem.from_deg(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, lat, lon, 0.0, frame=M.MAV_FRAME_GLOBAL,
                               params=(3, 0, 0, 0), autocontinue=0)
          for lat, lon in ((47.0, 8.0), (47.001, 8.0), (47.0, 8.001))),
        MissionItem.from_deg(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 47.0, 8.0, 0.0, frame=M.MAV_FRAME_GLOBAL,
                             params=(250.5, 0, 0, 0), autocontinue=0),
        MissionItem.from_deg(M.MAV_CMD_NAV_FENCE_RETURN_POINT, 47.0005, 8.0005, 15.0, autocontinue=0),
    ], plans.FENCE)
    rally = plans.numbered([
        MissionItem.from_deg(M.MAV_CMD_NAV_RALLY_POINT, 47.01, 8.01, 510.0, frame=frame, autocontinue=0)
        for frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT)
    ], plans.RALLY)
    plan = Plan(mission, fence, rally, HomePosition(47.1, 8.2, 400.0), firmware_type=M.MAV_AUTOPILOT_ARDUPILOTMEGA)

    plans.write_plan(plan, tmp_path / "all.plan")
    assert plans.read_plan(tmp_path / "all.plan") == plan
    written = json.loads((tmp_path / "all.plan").read_text())
    assert written["mission"]["items"][1]["params"] == [0, 0.5, 0, None, 12.3456, -2, -7.5]
    assert written["mission"]["items"][3]["params"][4:] == [None, None, 12.25]
    assert written["geoFence"]["breachReturn"] == [47.0005, 8.0005, 15]
    assert written["rallyPoints"]["version"] == 3
    assert [point["frame"] for point in written["rallyPoints"]["points"]] == [0, 3, 10]
    assert "cruiseSpeed" not in written["mission"] and "vehicleType" not in written["mission"]

    plans.write_wpl(plan, tmp_path / "all.waypoints")  # the mission only
    assert plans.read_wpl(tmp_path / "all.waypoints") == Plan(mission=mission, home=plan.home)


def test_local_frames_carry_metres_times_1e4_and_have_no_latitude():
    text = json.dumps({**sample_json(), "mission": {**sample_json()["mission"], "items": [
        {"type": "SimpleItem", "command": 16, "frame": M.MAV_FRAME_LOCAL_NED, "autoContinue": True,
         "params": [0, 0, 0, 0, 12.3456, -0.00005, -10]}]}})
    item = plans.read_plan_text(text).mission[0]
    assert (item.x, item.y) == (123456, -1)  # -0.5 rounds away from zero
    with pytest.raises(ValueError, match="not a global frame"):
        _ = item.lat_deg


def test_nan_params_make_equal_items():
    a = MissionItem.from_deg(16, 47.0, 8.0, 10.0, params=(0, 0, 0, math.nan))
    b = MissionItem.from_deg(16, 47.0, 8.0, 10.0, params=(0, 0, 0, float("nan")))
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != dataclasses.replace(b, param4=0.0)


finite = st.floats(-1e6, 1e6, allow_nan=False).map(lambda v: float(np.float32(v)))
param = st.one_of(finite, st.just(math.nan))


@st.composite
def items(draw) -> MissionItem:
    frame = draw(st.sampled_from([0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12, 20, 21]))
    if frame in plans.GLOBAL_FRAMES:
        x, y = draw(st.integers(-900_000_000, 900_000_000)), draw(st.integers(-1_800_000_000, 1_800_000_000))
    else:
        x, y = draw(st.integers(plans.INT32_MIN, plans.INT32_MAX)), draw(st.integers(plans.INT32_MIN, plans.INT32_MAX))
    command = draw(st.sampled_from([16, 17, 19, 20, 21, 22, 178, 183, 206, 2000, 3000]))
    return MissionItem(0, frame, command, 0, draw(st.integers(0, 1)), *draw(st.lists(param, min_size=4, max_size=4)),
                       x, y, draw(param))


@settings(max_examples=60, deadline=None)
@given(st.lists(items(), max_size=8), st.floats(-89, 89), st.floats(-179, 179), finite)
def test_any_mission_survives_both_formats(mission, lat_deg, lon_deg, alt_m):
    plan = Plan(plans.numbered(mission), home=HomePosition(lat_deg, lon_deg, alt_m))
    assert plans.read_plan_text(plans.write_plan_text(plan)).mission == plan.mission
    back = plans.read_wpl_text(plans.write_wpl_text(plan))
    assert back.mission == plan.mission
    assert back.home.lat_deg == pytest.approx(lat_deg, abs=5e-8) and back.home.alt_amsl_m == alt_m


# -- WPL ------------------------------------------------------------------------------------------------------

def test_a_wpl_file_gives_its_item_0_as_the_home():
    plan = plans.read_wpl(SAMPLE_WPL)
    assert plan.home == HomePosition(-35.363262, 149.165237, 584.09)
    assert [item.command for item in plan.mission] == [22, 16, 16, 178, 177, 20]
    assert [item.seq for item in plan.mission] == list(range(6))
    assert [item.current for item in plan.mission] == [1, 0, 0, 0, 0, 0]
    assert plan.mission[0].param1 == 15.0 and math.isnan(plan.mission[0].param4)
    assert plan.mission[1].params == (3.0, 2.0, 0.0, 45.0)
    assert (plan.mission[2].x, plan.mission[2].y, plan.mission[2].z) == (-353610000, 1491640000, 25.5)
    assert plan.mission[4].params[:2] == (1.0, 3.0)  # DO_JUMP to line index 2, the first waypoint: seq 1
    assert plan.fence == () and plan.rally == ()


def test_a_wpl_file_survives_read_and_write_and_crlf():
    plan = plans.read_wpl(SAMPLE_WPL)
    text = plans.write_wpl_text(plan)
    assert plans.read_wpl_text(text) == plan
    assert plans.read_wpl_text(SAMPLE_WPL.read_text().replace("\n", "\r\n")) == plan
    assert text.splitlines()[6] == "5\t0\t0\t177\t2\t3\t0\t0\t0\t0\t0\t1"  # the file's own DO_JUMP target
    assert plans.read_wpl_text(plans.write_wpl_text(Plan())) == Plan()


def test_the_sample_plan_converts_to_wpl_and_back():
    plan = plans.read_plan(SAMPLE_PLAN)
    back = plans.read_wpl_text(plans.write_wpl_text(plan))
    assert back.mission == plan.mission and back.home == plan.home


# -- bad files ------------------------------------------------------------------------------------------------

def _edit(change):
    def edited() -> str:
        data = sample_json()
        change(data)
        return json.dumps(data)
    return edited


def _set(path: tuple, value):
    def change(data):
        for key in path[:-1]:
            data = data[key]
        data[path[-1]] = value
    return _edit(change)


def _delete(path: tuple):
    def change(data):
        for key in path[:-1]:
            data = data[key]
        del data[path[-1]]
    return _edit(change)


ITEMS = ("mission", "items")
SURVEY_ITEMS = (*ITEMS, 5, "TransectStyleComplexItem", "Items")
BAD_PLANS = {
    "not JSON": (lambda: "{ mission: 1 }", "not JSON: Expecting property name enclosed in double quotes at line 1 "
                                           "column 3"),
    "NaN constant": (lambda: SAMPLE_PLAN.read_text().replace("null", "NaN", 1), "not JSON: NaN (a .plan writes "
                                                                                 "an unset value as null)"),
    "a JSON array": (lambda: "[1, 2]", "top level: not a JSON object: [1, 2]"),
    "wrong fileType": (_set(("fileType",), "Mission"), 'fileType: "Mission", expected "Plan"'),
    "no geoFence": (_delete(("geoFence",)), "top level: missing key 'geoFence'"),
    "mission version 1": (_set(("mission", "version"), 1), "mission: version 1 is not supported (supported: 2)"),
    "no command": (_delete((*ITEMS, 3, "command")), "mission item 3: missing key 'command'"),
    "text param": (_set((*ITEMS, 3, "params", 4), "abc"), 'mission item 3: params[4]: not a number: "abc"'),
    "bool param": (_set((*ITEMS, 1, "params", 0), True), "mission item 1: params[0]: not a number: true"),
    "six params": (_set((*ITEMS, 0, "params"), [0, 0, 0, 0, 47, 8]),
                   "mission item 0: params: 6 values, expected 7 (param1..param4, x, y, z)"),
    "autoContinue 1": (_set((*ITEMS, 2, "autoContinue"), 1), "mission item 2: autoContinue: not true or false: 1"),
    "fractional frame": (_set((*ITEMS, 2, "frame"), 2.5), "mission item 2: frame: not an integer: 2.5"),
    "command too big": (_set((*ITEMS, 2, "command"), 70000),
                        "mission item 2: command: 70000 is not an integer in 0..65535"),
    "latitude 91": (_set((*ITEMS, 1, "params", 4), 91), "mission item 1: params[4]: 91.0 is no latitude "
                                                        "(|latitude| <= 90 deg)"),
    "unknown item type": (_set((*ITEMS, 4, "type"), "Item"),
                          'mission item 4: type: "Item", expected "SimpleItem" or "ComplexItem"'),
    "DO_JUMP nowhere": (_set((*ITEMS, 6, "params", 0), 99),
                        "mission item 6: params[0]: DO_JUMP to doJumpId 99, which no SimpleItem has"),
    "DO_JUMP into a survey": (_set((*ITEMS, 6, "params", 0), 7),
                              "mission item 6: params[0]: DO_JUMP to doJumpId 7, which no SimpleItem has"),
    "survey without Items": (_delete(SURVEY_ITEMS),
                             "mission item 5: TransectStyleComplexItem: missing key 'Items'"),
    "bad survey item": (_set((*SURVEY_ITEMS, 2, "params", 0), "x"),
                        'mission item 5: TransectStyleComplexItem.Items[2]: params[0]: not a number: "x"'),
    "unknown complex item": (_set((*ITEMS, 5, "complexItemType"), "spiral"),
                             'mission item 5: complexItemType: "spiral", expected one of survey, CorridorScan'),
    "home of two values": (_set(("mission", "plannedHomePosition"), [47.0, 8.0]),
                           "mission: plannedHomePosition: 2 values, expected 3 (latitude, longitude, altitude)"),
    "two-vertex polygon": (_set(("geoFence", "polygons", 0, "polygon"), [[47.0, 8.0], [47.1, 8.0]]),
                           "geoFence polygon 0: polygon: 2 vertices, a polygon needs at least 3"),
    "polygon without inclusion": (_delete(("geoFence", "polygons", 0, "inclusion")),
                                  "geoFence polygon 0: missing key 'inclusion'"),
    "vertex longitude 200": (_set(("geoFence", "polygons", 0, "polygon", 2, 1), 200),
                             "geoFence polygon 0: polygon[2][1]: 200.0 is no longitude (|longitude| <= 180 deg)"),
    "circle radius 0": (_set(("geoFence", "circles", 0, "circle", "radius"), 0),
                        "geoFence circle 0: circle: radius: 0 m, expected > 0"),
    "rally version 1": (_set(("rallyPoints", "version"), 1),
                        "rallyPoints: version 1 is not supported (supported: 2, 3)"),
    "rally point as object in version 2": (_set(("rallyPoints", "points", 1), {"coordinate": [47, 8, 30]}),
                                           'rally point 1: not an array: {"coordinate": [47, 8, 30]}'),
}


@pytest.mark.parametrize("case", sorted(BAD_PLANS))
def test_a_bad_plan_names_the_file_item_and_field(case, tmp_path):
    text, message = BAD_PLANS[case]
    path = tmp_path / "mission.plan"
    path.write_text(text())
    with pytest.raises(ConfigError) as caught:
        plans.read_plan(path)
    assert str(caught.value) == f"{path}: {message}"


WPL_LINES = SAMPLE_WPL.read_text().splitlines()


def _wpl_with(number: int, line: str | None) -> str:
    """The sample with (1-based) line ``number`` replaced, or removed where ``line`` is None."""
    lines = list(WPL_LINES)
    if line is None:
        del lines[number - 1]
    else:
        lines[number - 1] = line
    return "\n".join(lines) + "\n"


BAD_WPL = {
    "empty file": ("", "line 1: '', expected 'QGC WPL 110'"),
    "bad header": (_wpl_with(1, "QGC WPL 120"), "line 1: 'QGC WPL 120', expected 'QGC WPL 110'"),
    "eleven fields": (_wpl_with(3, WPL_LINES[2].rsplit("\t", 1)[0]),
                      "line 3: 11 fields, expected 12 (INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X Y Z AUTOCONTINUE)"),
    "text param": (_wpl_with(4, WPL_LINES[3].replace("2.000000", "abc")), "line 4: P2: not a number: 'abc'"),
    "fractional command": (_wpl_with(4, WPL_LINES[3].replace("\t16\t", "\t16.5\t")),
                           "line 4: COMMAND: not an integer: '16.5'"),
    "index out of order": (_wpl_with(4, None), "line 4: INDEX: 3, expected 2 (items are numbered 0, 1, ... in order)"),
    "latitude 95": (_wpl_with(5, WPL_LINES[4].replace("-35.361000", "95")),
                    "line 5: X: 95.0 is no latitude (|latitude| <= 90 deg)"),
    "DO_JUMP to the home": (_wpl_with(7, WPL_LINES[6].replace("\t2.000000", "\t0.000000", 1)),
                            "line 7: DO_JUMP to -1, which is no item of this mission (0..5) (counted without the "
                            "home, item 0)"),
    "home in a local frame": (_wpl_with(2, WPL_LINES[1].replace("\t0\t16\t", "\t1\t16\t")),
                              "line 2: item 0, the home, is in frame 1, not a global frame"),
}


@pytest.mark.parametrize("case", sorted(BAD_WPL))
def test_a_bad_wpl_file_names_the_file_and_line(case, tmp_path):
    text, message = BAD_WPL[case]
    path = tmp_path / "mission.waypoints"
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        plans.read_wpl(path)
    assert str(caught.value) == f"{path}: {message}"


def test_unreadable_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"missing\.plan: cannot read: "):
        plans.read_plan(tmp_path / "missing.plan")
    (tmp_path / "binary.waypoints").write_bytes(b"QGC WPL 110\n\xff\xfe\n")
    with pytest.raises(ConfigError, match=r"binary\.waypoints: cannot read: 'utf-8' codec"):
        plans.read_wpl(tmp_path / "binary.waypoints")


def test_plans_that_no_file_can_hold_are_refused():
    plan = plans.read_plan(SAMPLE_PLAN)
    with pytest.raises(ConfigError, match=r"^mission\[3\]: seq 4, mission_type 0; expected seq 3"):
        Plan(plan.mission[:3] + plan.mission[4:])
    with pytest.raises(ConfigError, match=r"^mission\[13\]: DO_JUMP to 20, which is no item"):
        far = dataclasses.replace(plan.mission[13], param1=20.0)
        dataclasses.replace(plan, mission=(*plan.mission[:13], far, *plan.mission[14:]))
    with pytest.raises(ConfigError, match=r"^the plan has no home position"):
        plans.write_plan_text(dataclasses.replace(plan, home=None))
    with pytest.raises(ConfigError, match=r"^mission\[1\]: params\[1\]: infinite"):
        plans.write_plan_text(dataclasses.replace(plan, mission=plans.numbered(
            [plan.mission[0], dataclasses.replace(plan.mission[1], param2=math.inf)])))
    with pytest.raises(ConfigError, match=r"^fence\[0\]: a polygon of 4 vertices \(param1\) needs that many"):
        plans.write_plan_text(dataclasses.replace(plan, fence=plans.numbered(plan.fence[1:], plans.FENCE)))
    with pytest.raises(ConfigError, match=r"^rally\[0\]: command 16, expected NAV_RALLY_POINT"):
        plans.write_plan_text(dataclasses.replace(plan, rally=plans.numbered(plan.mission[1:2], plans.RALLY)))
    with pytest.raises(ConfigError, match=r"^x: 2147483648 is not an integer in -2147483648\.\.2147483647"):
        dataclasses.replace(plan.mission[0], x=2**31)


# -- the same items as MAVSDK's importer --------------------------------------------------------------------

MODULES = {"grpc": "mavsdk_grpc", "native": "mavsdk.asyncio"}


def _variants() -> dict[str, str]:
    """The sample changed where MAVSDK's importer departs from QGroundControl's reading."""
    corridor = sample_json()
    corridor["mission"]["items"][5]["complexItemType"] = "CorridorScan"
    rally_v3 = sample_json()
    rally_v3["rallyPoints"] = {"version": 3, "points": [{"coordinate": [47.1, 8.1, 30.0], "frame": 3}]}
    unset_and_local = sample_json()
    items = unset_and_local["mission"]["items"]
    items[1]["params"][4] = None
    items[3]["frame"], items[3]["params"][4:6] = M.MAV_FRAME_LOCAL_NED, [12.5, -3.25]
    return {name: json.dumps(data) for name, data in
            (("corridor", corridor), ("rally_v3", rally_v3), ("unset_and_local", unset_and_local))}


async def _imported(api: str, flavor: str) -> dict:
    """What MAVSDK imports from the sample plan, the sample WPL file and the variants, on one connection;
    a variant MAVSDK refuses gives its MissionRawError (each API has its own class)."""
    with quadfcu("--flavor", flavor) as port:
        async with DRONES[api](port) as drone:
            importer = drone.mission_raw
            out = {"plan": await importer.import_qgroundcontrol_mission(str(SAMPLE_PLAN)),
                   "wpl": await importer.import_mission_planner_mission(str(SAMPLE_WPL))}
            for name, text in _variants().items():
                try:
                    out[name] = await importer.import_qgroundcontrol_mission_from_string(text)
                except Exception as err:
                    out[name] = err
            return out


@pytest.mark.filterwarnings("ignore:path is deprecated:DeprecationWarning")  # mavsdk_grpc's importlib use
@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
@pytest.mark.parametrize("api", sorted(MODULES))
def test_mavsdk_imports_the_sample_plan_as_we_read_it(api, flavor):
    """MAVSDK's ``mission_raw.import_qgroundcontrol_mission`` on the same file, field by field (float32,
    NaN-aware), with its documented departures from QGroundControl's upload, which this module follows:

    * DO_JUMP: MAVSDK copies the doJumpId (2) into param1. QGC resolves it to the target's sequence number
      (``MissionController::_loadJsonMissionFileV2``: the first waypoint, 2 with QGC's home at 0) and for
      PX4, which gets no home, sends it one less (``PlanManager::writeMissionItems``): 1. So for PX4
      MAVSDK's jump lands one item late, on the DO_CHANGE_SPEED; for ArduPilot the two agree.
    * ArduPilot's home item 0: MAVSDK writes MAV_FRAME_GLOBAL_INT and leaves ``current`` on seq 1; QGC
      (``MissionSettingsItem::appendMissionItems``, ``PlanManager::_handleMissionRequest``) sends
      MAV_FRAME_GLOBAL and ``current = seq == 0``.
    * MAVSDK refuses a CorridorScan and rally points of version 3, which QGC reads; it reads an unset
      (``null``) x as 0 (MAVLink's unset integer is INT32_MAX) and scales local-frame x, y by 1e7 (the
      message definition: metres * 1e4).
    * WPL (``import_mission_planner_mission``): MAVSDK keeps line 0, the home, as a mission item, for PX4
      too; QGC (and this module) take it as the home. For PX4 MAVSDK's list is then ours with the home put
      back (:func:`plans.mission_with_home`); for ArduPilot it adds a second home in front of it.
    """
    pytest.importorskip(MODULES[api])
    out = asyncio.run(asyncio.wait_for(_imported(api, flavor), 60))
    imported, imported_wpl = out["plan"], out["wpl"]
    plan = plans.read_plan(SAMPLE_PLAN)

    if flavor == "px4":
        expected = list(plan.mission)
        expected[13] = dataclasses.replace(expected[13], param1=expected[13].param1 + 1)  # MAVSDK's DO_JUMP
    else:
        home, *rest = plans.mission_with_home(plan)
        expected = [dataclasses.replace(home, frame=M.MAV_FRAME_GLOBAL_INT, current=0),
                    dataclasses.replace(rest[0], current=1), *rest[1:]]
    assert sent(imported.mission_items) == sent(expected)
    assert sent(imported.geofence_items) == sent(plan.fence)
    assert sent(imported.rally_items) == sent(plan.rally)
    wpl_with_home = plans.mission_with_home(plans.read_wpl(SAMPLE_WPL))
    if flavor == "ardupilot":  # MAVSDK puts a copy of the first line, the home already, in front of it
        wpl_with_home = plans.numbered([dataclasses.replace(wpl_with_home[0], frame=M.MAV_FRAME_GLOBAL_INT),
                                        *wpl_with_home])
    assert sent(imported_wpl.mission_items) == sent(wpl_with_home)

    variants = {name: plans.read_plan_text(text) for name, text in _variants().items()}
    for name in ("corridor", "rally_v3"):
        assert type(out[name]).__name__ == "MissionRawError", name
        assert variants[name].mission == plan.mission
    assert variants["rally_v3"].rally[0].x == 471000000
    theirs, ours = out["unset_and_local"].mission_items[-15:], variants["unset_and_local"].mission
    assert (theirs[1].x, ours[1].x) == (0, plans.INT32_MAX)
    assert ((theirs[3].x, theirs[3].y), (ours[3].x, ours[3].y)) == ((125_000_000, -32_500_000), (125_000, -32_500))
