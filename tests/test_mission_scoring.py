"""Scoring a flown mission (groundstation.missionscore) and ``quadgcs fly PLAN.plan``: a small square
plan flown in lock-step over real UDP sockets in both flavors and recorded, then scored leg by leg;
a shifted plan scores worse; an unflown item is not reached; and the command against ``quadfcu serve``."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from groundstation.missions import Missions
from groundstation.missionscore import LogHome, cross_track_m, plan_points, read_mission_log, score_mission
from groundstation.plans import HomePosition, MissionItem, Plan, numbered, write_plan
from groundstation.record import Recorder
from groundstation.sitl import HOME_LLA, Sitl

from .mavclient import free_udp_port
from .test_quadgcs import gcs, gcs_start, vehicle

M = mavutil.mavlink
HOME_LAT, HOME_LON, HOME_AMSL = HOME_LLA
M_PER_DEG = 111_195.0
SIDE_M, ALT_M = 15.0, 5.0
CRUISE_M_S = 5.0  # MPC_XY_CRUISE's default
LAND_SPEED_M_S = 0.7  # MPC_LAND_SPEED's default
RATES = {"LOCAL_POSITION_NED": 20.0, "HOME_POSITION": 1.0, "MISSION_CURRENT": 1.0, "EXTENDED_SYS_STATE": 2.0,
         "GLOBAL_POSITION_INT": 5.0, "ATTITUDE": 10.0, "SYS_STATUS": 1.0}


def at(north_m: float, east_m: float, alt_m: float, command: int = M.MAV_CMD_NAV_WAYPOINT) -> MissionItem:
    lat = HOME_LAT + north_m / M_PER_DEG
    lon = HOME_LON + east_m / (M_PER_DEG * math.cos(math.radians(HOME_LAT)))
    return MissionItem.from_deg(command, lat, lon, alt_m, params=(0.0, 0.0, 0.0, math.nan))


def square_plan(side_m: float = SIDE_M, east_shift_m: float = 0.0) -> Plan:
    """Take off, three corners of a square, land where the last one is."""
    land = MissionItem.from_deg(M.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, params=(0.0, 0.0, 0.0, math.nan))
    s = east_shift_m
    items = [at(0, s, ALT_M, M.MAV_CMD_NAV_TAKEOFF), at(side_m, s, ALT_M), at(side_m, side_m + s, ALT_M),
             at(0, side_m + s, ALT_M), land]
    return Plan(numbered(items), home=HomePosition(HOME_LAT, HOME_LON, HOME_AMSL))


@pytest.fixture(scope="module", params=["px4", "ardupilot"])
def flown(request, tmp_path_factory) -> tuple[str, Path]:
    """The square flown to its disarm in lock-step, recorded as a tlog."""
    out = tmp_path_factory.mktemp(f"square-{request.param}")
    with Sitl(flavor=request.param, rates=RATES) as sitl:
        c = sitl.client
        recorder = Recorder(out, "square")
        c.attach(recorder)
        c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)  # ArduPilot streams none
        c.advance_until(lambda: c.counts.get("HOME_POSITION", 0) > 0, 3.0, "HOME_POSITION")
        missions = Missions(c)
        missions.upload_plan(square_plan())
        missions.start()
        c.arm()
        missions.wait_finished(120)
        c.advance_until(lambda: not c.telemetry.armed, 30, "the disarm")
        c.detach(recorder)
        recorder.close()
    return request.param, recorder.tlog_path


def test_the_legs_of_the_square_are_found_timed_and_scored(flown):
    flavor, tlog = flown
    log = read_mission_log(tlog)
    assert log.first_seq == (1 if flavor == "ardupilot" else 0)
    assert log.home is not None and log.t_armed_s is not None and len(log.position) > 400
    s = score_mission(log, square_plan())
    assert [(leg.from_item, leg.to_item) for leg in s.legs] == [(0, 1), (1, 2), (2, 3), (3, 4)]
    assert [leg.length_m for leg in s.legs] == pytest.approx([SIDE_M, SIDE_M, SIDE_M, 0.0], abs=0.01)
    assert s.items_reached == (0, 1, 2, 3, 4) and s.all_reached and s.position_items == s.mission_items == 5
    assert s.seq_reached == tuple(i + log.first_seq for i in range(5))
    for leg in s.legs[:3]:  # at cruise, give or take the acceleration and the corners cut
        assert 0.5 * leg.length_m / CRUISE_M_S < leg.time_s < 3.0 * leg.length_m / CRUISE_M_S, leg
        assert leg.samples >= 15 * leg.time_s  # 20 Hz
        assert 0.0 <= leg.rms_cross_track_m <= leg.max_cross_track_m < 3.0, leg
    assert s.legs[3].time_s > ALT_M / LAND_SPEED_M_S  # the landing: the descent at MPC_LAND_SPEED, then touchdown
    assert 0.5 < s.max_cross_track_m < 3.0  # the corners are cut inside the 2 m acceptance radius
    assert s.total_time_s > sum(leg.time_s for leg in s.legs)  # plus the climb to the takeoff point
    record = s.to_dict()
    assert json.loads(json.dumps(record)) == record  # JSON as it stands


def test_a_shifted_plan_scores_a_larger_cross_track(flown):
    _, tlog = flown
    log = read_mission_log(tlog)
    true = score_mission(log, square_plan())
    shifted = score_mission(log, square_plan(east_shift_m=5.0))
    assert shifted.max_cross_track_m > true.max_cross_track_m + 2.0
    assert shifted.legs[0].max_cross_track_m == pytest.approx(5.0, abs=0.2)  # flown 5 m west of leg 1
    assert shifted.legs[0].rms_cross_track_m > 4.5


def test_an_item_not_flown_is_not_reached(flown):
    _, tlog = flown
    longer = square_plan()
    longer = dataclasses.replace(longer, mission=numbered([*longer.mission, at(30.0, 30.0, ALT_M)]))
    s = score_mission(read_mission_log(tlog), longer)
    assert (s.position_items, s.position_items_reached, s.all_reached) == (6, 5, False)
    assert s.legs[-1].time_s is None and s.legs[-1].max_cross_track_m is None


def test_plan_points_in_the_local_frame_and_the_cross_track():
    home = LogHome(HOME_LAT, HOME_LON, HOME_AMSL, (1.0, -2.0, 0.5))  # home off the local origin
    points = plan_points(square_plan(), home)
    expected = [(1.0, -2.0, 0.5 - ALT_M), (1.0 + SIDE_M, -2.0, 0.5 - ALT_M), (1.0 + SIDE_M, SIDE_M - 2.0, -4.5),
                (1.0, SIDE_M - 2.0, -4.5), (1.0, SIDE_M - 2.0, 0.5)]  # the land: where the last corner is
    assert [i for i, _ in points] == [0, 1, 2, 3, 4]
    assert np.allclose([p for _, p in points], expected, atol=0.01)
    d = cross_track_m(np.array([[5.0, 1.0], [-3.0, 4.0], [13.0, 0.0]]), (0.0, 0.0), (10.0, 0.0))
    assert d == pytest.approx([1.0, 5.0, 3.0])  # beside it; beyond each end: from that end


def test_quadgcs_fly_a_plan_file(tmp_path):
    """A bad file: exit 2 before connecting. A plan: flown as a mission against ``quadfcu serve``,
    the table printed, the JSON and the PNG written."""
    bad = tmp_path / "bad.plan"
    bad.write_text('{"fileType": "Plan"}')
    refused = gcs_start("fly", bad, "--connect", f"udpin:127.0.0.1:{free_udp_port()}", "--timeout", "0.5").finish(20)
    assert refused.rc == 2 and "bad.plan" in refused.stderr and "no heartbeat" not in refused.stderr
    plan_file = tmp_path / "sq.plan"
    write_plan(square_plan(side_m=10.0), plan_file)
    out, summary = tmp_path / "out", tmp_path / "sq.json"
    with vehicle() as (url, _):
        proc = gcs("fly", plan_file, "--connect", url, "--out", out, "--json", summary, timeout=60)
    assert proc.rc == 0, proc.stderr
    text = proc.stdout
    assert "mission sq: legs" in text and "max cross-track" in text and "5 of 5" in text
    assert "item 4 (5/5) COMPLETE" in text  # the progress, a line per change in a pipe
    js = json.loads(summary.read_text())
    assert js["items_reached"] == [0, 1, 2, 3, 4] and js["all_reached"] and js["flavor"] == "px4"
    assert len(js["legs"]) == 4 and all(leg["time_s"] > 0 for leg in js["legs"])
    assert 0.0 < js["max_cross_track_m"] < 3.0 and js["total_time_s"] > 10.0
    assert Path(js["tlog"]) == out / "sq.tlog" and (out / "sq.csv").is_file()
    png = Path(js["plot"])
    assert png == out / "sq-path.png" and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
