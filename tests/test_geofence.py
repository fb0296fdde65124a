"""The geofence in lock-step over real UDP: uploaded polygons and circles (inclusion and
exclusion) and the parameter fence, the breach predicted from the braking distance
(GF_PREDICT: flown at the fence at full speed from five angles, the true plant position
never crosses it), each GF_ACTION, refused targets, and a mission that crosses it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcu.vehicle.modes import Mode
from fcu.vehicle.plans import Cmd, PlanType

from .lockstep import M, Rig
from .missionlink import said, upload, wp

VEL_ONLY = 0b1100_1100_0111  # use vx, vy, vz
RATES = {"HOME_POSITION": 0.5}  # a light link: the checks read the vehicle itself
OFFBOARD = 6


@pytest.fixture
def rig():
    r = Rig(rates=RATES)
    r.take_off(5.0 + 488.0)
    yield r
    r.close()


def square(half_m, exclusion=False, center=(0.0, 0.0)):
    """A square fence polygon (north/east half-width) as fence plan items."""
    cmd = Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION if exclusion else Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION
    n0, e0 = center
    corners = [(n0 - half_m, e0 - half_m), (n0 + half_m, e0 - half_m), (n0 + half_m, e0 + half_m),
               (n0 - half_m, e0 + half_m)]
    return [wp(i, n, e, alt=0.0, command=cmd, frame=M.MAV_FRAME_GLOBAL, params=(4, 0, 0, 0), kind=PlanType.FENCE)
            for i, (n, e) in enumerate(corners)]


def circle(seq, north_m, east_m, radius_m, exclusion=True):
    cmd = Cmd.NAV_FENCE_CIRCLE_EXCLUSION if exclusion else Cmd.NAV_FENCE_CIRCLE_INCLUSION
    return wp(seq, north_m, east_m, alt=0.0, command=cmd, frame=M.MAV_FRAME_GLOBAL, params=(radius_m, 0, 0, 0),
              kind=PlanType.FENCE)


def fly_velocity(rig, north, east, up, seconds, watch):
    """Stream a velocity setpoint (NED) at 20 Hz for ``seconds``, offboard engaged at once;
    ``watch`` sees the plant position every 10 ms."""
    gcs = rig.gcs
    for k in range(int(seconds / 0.05)):
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0,
                                                   north, east, -up, 0, 0, 0, 0, 0)
        for _ in range(5):
            rig.step(0.01)
            watch(rig.vehicle.position_m)
        if k == 2 and rig.vehicle.commander.mode is not Mode.OFFBOARD:
            assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD, 0).result == 0


def back_to_centre(rig):
    """Fly back to home in hold (a reposition), ready for the next run."""
    here = rig.server.ctx.lla((0.0, 0.0, 5.0))
    rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan,
                    x=int(here[0] * 1e7), y=int(here[1] * 1e7), z=here[2])
    assert rig.until(lambda: math.hypot(*rig.vehicle.position_m[:2]) < 0.2
                     and math.hypot(*rig.vehicle.velocity_m_s) < 0.05, 30)


ANGLES_DEG = (0.0, 17.0, 45.0, 71.0, 90.0)  # five headings at the fence


@pytest.mark.parametrize("shape", ["cylinder", "polygon"])
def test_flown_at_full_speed_from_five_angles_the_vehicle_stops_before_the_fence(rig, shape):
    cruise = rig.vehicle.params["MPC_XY_CRUISE"]  # the fastest horizontal speed a setpoint is flown at
    if shape == "cylinder":
        rig.vehicle.set_param("GF_MAX_HOR_DIST", 25.0)

        def outside(p):
            return math.hypot(p[0], p[1]) - 25.0
    else:
        assert upload(rig, square(25.0), PlanType.FENCE).type == M.MAV_MISSION_ACCEPTED

        def outside(p):
            return max(abs(p[0]), abs(p[1])) - 25.0
    for angle in ANGLES_DEG:
        worst = [-math.inf]
        said(rig)
        a = math.radians(angle)
        fly_velocity(rig, cruise * math.cos(a), cruise * math.sin(a), 0.0, 14.0,
                     lambda p, worst=worst: worst.__setitem__(0, max(worst[0], outside(p))))
        text = said(rig)
        assert "geofence breach predicted" in text and "holding where it stops" in text, (angle, text)
        assert rig.vehicle.commander.mode is Mode.HOLD
        assert worst[0] < 0.0, f"{angle} deg: {worst[0]:.3f} m past the fence"
        assert worst[0] > -3.0, f"{angle} deg: stopped {-worst[0]:.2f} m short (too early)"
        back_to_centre(rig)


def test_a_climb_at_full_speed_stops_below_the_fence(rig):
    rig.vehicle.set_param("GF_MAX_VER_DIST", 15.0)
    top = [0.0]
    fly_velocity(rig, 0.0, 0.0, rig.vehicle.params["MPC_Z_VEL_MAX_UP"], 10.0,
                 lambda p: top.__setitem__(0, max(top[0], p[2])))
    assert "geofence breach predicted: above the geofence" in said(rig)
    assert 13.0 < top[0] < 15.0


def test_an_exclusion_circle_is_not_entered(rig):
    fence = [*square(60.0), circle(4, 20.0, 0.0, 6.0)]
    assert upload(rig, fence, PlanType.FENCE).type == M.MAV_MISSION_ACCEPTED
    nearest = [math.inf]
    centre = rig.server.ctx.nwu_from_lla(*rig.server.ctx.lla((20.0, 0.0, 0.0))[:2], 488.0)
    fly_velocity(rig, 4.0, 0.0, 0.0, 10.0,
                 lambda p: nearest.__setitem__(0, min(nearest[0], math.hypot(p[0] - centre[0], p[1] - centre[1]))))
    assert "inside an exclusion circle of the geofence" in said(rig)
    assert nearest[0] > 6.0


def test_targets_in_an_exclusion_zone_or_outside_the_inclusion_are_refused(rig):
    fence = [*square(30.0), *[(it[0] + 4, *it[1:]) for it in square(5.0, exclusion=True, center=(15.0, 0.0))]]
    assert upload(rig, fence, PlanType.FENCE).type == M.MAV_MISSION_ACCEPTED
    said(rig)
    for north, needle in ((15.0, "inside an exclusion polygon"), (40.0, "its inclusion zones")):
        lat, lon, alt = rig.server.ctx.lla((north, 0.0, 5.0))
        ack = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan,
                              x=int(lat * 1e7), y=int(lon * 1e7), z=alt)
        assert ack.result == M.MAV_RESULT_DENIED
        assert needle in said(rig)
    rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b1101_1111_1000, 15.0, 0, -5,
                                                   0, 0, 0, 0, 0, 0, 0, 0)
    rig.step(0.05)
    assert "setpoint refused: inside an exclusion polygon" in said(rig)


def test_gf_type_chooses_the_fences_that_count(rig):
    """GF_TYPE (ArduPilot's FENCE_TYPE): 1 the ceiling, 2 the distance from home, 4 the plan."""
    assert upload(rig, square(30.0), PlanType.FENCE).type == M.MAV_MISSION_ACCEPTED
    rig.vehicle.set_param("GF_MAX_HOR_DIST", 20.0)
    rig.vehicle.set_param("GF_MAX_VER_DIST", 10.0)
    said(rig)

    def reposition(north, up=5.0):
        lat, lon, alt = rig.server.ctx.lla((north, 0.0, up))
        return rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan,
                               x=int(lat * 1e7), y=int(lon * 1e7), z=alt).result

    expected = {  # GF_TYPE: (25 m north, 40 m north, 15 m up) accepted?
        7: (False, False, False), 5: (True, False, False), 1: (True, True, False), 6: (False, False, True),
        0: (True, True, True)}
    for kinds, (at_25, at_40, up_15) in expected.items():
        rig.vehicle.set_param("GF_TYPE", kinds)
        got = (reposition(25.0), reposition(40.0), reposition(0.0, 15.0))
        accepted = M.MAV_RESULT_ACCEPTED
        assert got == tuple(accepted if ok else M.MAV_RESULT_DENIED for ok in (at_25, at_40, up_15)), (kinds, got)
    assert rig.vehicle.commander.fence.active(rig.vehicle.params) is False  # GF_TYPE 0: no fence at all


def test_a_mission_across_an_exclusion_zone_uploads_but_does_not_start(rig):
    fence = [*square(60.0), circle(4, 20.0, 0.0, 5.0)]
    assert upload(rig, fence, PlanType.FENCE).type == M.MAV_MISSION_ACCEPTED
    mission = [wp(0, 0.0, -10.0, alt=5.0), wp(1, 40.0, -10.0, alt=5.0), wp(2, 40.0, 10.0, alt=5.0),
               wp(3, 0.0, 10.0, alt=5.0)]  # around the circle: fine
    assert upload(rig, mission).type == M.MAV_MISSION_ACCEPTED
    assert rig.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
    assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3).result == 0  # hold
    across = [wp(0, 0.0, 0.0, alt=5.0), wp(1, 40.0, 0.0, alt=5.0)]  # through the circle
    assert upload(rig, across).type == M.MAV_MISSION_ACCEPTED
    said(rig)
    assert rig.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_DENIED
    assert "the leg to item 1 (NAV_WAYPOINT) crosses the geofence: inside an exclusion circle" in said(rig)
    assert rig.vehicle.commander.mode is Mode.HOLD


@pytest.mark.parametrize(("action", "mode", "needle"), [
    (0, Mode.OFFBOARD, None),
    (1, Mode.OFFBOARD, "geofence breach predicted"),
    (3, Mode.RTL, "returning"),
    (5, Mode.LAND, "landing"),
])
def test_each_gf_action_is_taken(rig, action, mode, needle):
    rig.vehicle.set_param("GF_MAX_HOR_DIST", 15.0)
    rig.vehicle.set_param("GF_ACTION", action)
    said(rig)
    fly_velocity(rig, 3.0, 0.0, 0.0, 8.0, lambda p: None)
    text = said(rig)
    assert rig.vehicle.commander.mode is mode
    if needle is None:
        assert "geofence" not in text
    else:
        assert needle in text and text.count("geofence breach") == 1  # said once


def test_gf_action_terminate_cuts_the_motors(rig):
    rig.vehicle.set_param("GF_MAX_HOR_DIST", 15.0)
    rig.vehicle.set_param("GF_ACTION", 4)
    fly_velocity(rig, 3.0, 0.0, 0.0, 8.0, lambda p: None)
    assert not rig.vehicle.armed and "flight termination" in said(rig)
    heights = []
    for _ in range(40):
        rig.step(0.05)
        heights.append(rig.vehicle.position_m[2])
    assert heights[-1] < 0.05 and np.all(np.diff(heights) <= 1e-6)  # it fell


# --- rally points ---------------------------------------------------------------------------------------------

def test_rtl_goes_to_the_closest_of_home_and_the_rally_points(rig):
    rally = [wp(0, 40.0, 0.0, alt=10.0, command=Cmd.NAV_RALLY_POINT, params=(0, 0, 0, 0), kind=PlanType.RALLY),
             wp(1, -40.0, 0.0, alt=10.0, command=Cmd.NAV_RALLY_POINT, params=(0, 0, 0, 0), kind=PlanType.RALLY)]
    assert upload(rig, rally, PlanType.RALLY).type == M.MAV_MISSION_ACCEPTED
    rig.vehicle.set_param("RTL_RETURN_ALT", 10.0)
    lat, lon, alt = rig.server.ctx.lla((30.0, 0.0, 5.0))  # 10 m from rally point 0, 30 m from home
    assert rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan, x=int(lat * 1e7),
                           y=int(lon * 1e7), z=alt).result == 0
    assert rig.until(lambda: abs(rig.vehicle.position_m[0] - 30.0) < 0.1, 30)
    said(rig)
    assert rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    assert rig.until(lambda: not rig.vehicle.armed, 90)
    x, y, _ = rig.vehicle.position_m
    assert math.hypot(x - 40.0, y) < 0.3  # landed at rally point 0
    text = said(rig)
    assert "return: to rally point 0, 10 m away" in text and "landing at the rally point" in text


def test_rtl_near_home_lands_at_home_despite_rally_points(rig):
    rally = [wp(0, 40.0, 0.0, alt=10.0, command=Cmd.NAV_RALLY_POINT, params=(0, 0, 0, 0), kind=PlanType.RALLY)]
    assert upload(rig, rally, PlanType.RALLY).type == M.MAV_MISSION_ACCEPTED
    lat, lon, alt = rig.server.ctx.lla((-8.0, 0.0, 5.0))
    assert rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan, x=int(lat * 1e7),
                           y=int(lon * 1e7), z=alt).result == 0
    assert rig.until(lambda: abs(rig.vehicle.position_m[0] + 8.0) < 0.1, 30)
    said(rig)
    assert rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    assert rig.until(lambda: not rig.vehicle.armed, 120)
    assert math.hypot(*rig.vehicle.position_m[:2]) < 0.3
    assert "landing at home" in said(rig)


def test_rally_limit_and_home_exclusion():
    rig = Rig(rates=RATES)
    try:
        rig.take_off(488.0 + 5.0)
        rally = [wp(0, 60.0, 0.0, alt=10.0, command=Cmd.NAV_RALLY_POINT, params=(0, 0, 0, 0), kind=PlanType.RALLY)]
        assert upload(rig, rally, PlanType.RALLY).type == M.MAV_MISSION_ACCEPTED
        cmd = rig.vehicle.commander
        # home excluded: the rally point, though home is nearer
        rig.vehicle.set_param("RALLY_INCL_HOME", 0)
        assert cmd._rtl_destination((5.0, 0.0, 5.0)) == pytest.approx((60.0, 0.0), abs=0.01)
        # beyond RALLY_LIMIT_KM a rally point is not returned to
        rig.vehicle.set_param("RALLY_INCL_HOME", 1)
        rig.vehicle.set_param("RALLY_LIMIT_KM", 0.004)  # 4 m: the rally point, 5 m away, is too far
        assert cmd._rtl_destination((55.0, 0.0, 5.0)) == pytest.approx((0.0, 0.0), abs=1e-6)
    finally:
        rig.close()
