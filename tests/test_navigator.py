"""Flying missions (the navigator) in lock-step over real UDP with pymavlink's codec: items
reached in order, hold times, speed changes, jumps, pause and resume, set current, the
implicit takeoff, landing, RTL at the end, a new plan in flight, feasibility refusals, the
cornering bound, and the ArduPilot flavor's AUTO."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcu.vehicle.modes import Flavor, Mode
from fcu.vehicle.navigator import MissionState
from fcu.vehicle.plans import Cmd

from .lockstep import M, Rig
from .missionlink import NAN, do, said, upload, wp

AUTO, MISSION_SUB, LOITER_SUB = 4, 4, 3
#: what these tests read of the telemetry (the path comes from the vehicle itself): a light link
RATES = {"MISSION_CURRENT": 1.0}


@pytest.fixture
def rig():
    r = Rig(rates=RATES)
    yield r
    r.close()


def set_mode_mission(rig):
    return rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO, MISSION_SUB)


def arm(rig):
    ack = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED


class Flight:
    """What the ground station saw while a mission flew: reached items, MISSION_CURRENT, the path."""

    def __init__(self, rig):
        self.rig = rig
        rig.gcs.take("MISSION_ITEM_REACHED")  # what came before the flight
        rig.gcs.take("MISSION_CURRENT")
        self.reached: list[tuple[float, int]] = []
        self.current: list = []
        self.path: list[tuple[float, float, float, float]] = []

    def fly(self, seconds, until=None):
        rig = self.rig
        end = rig.vehicle.t_s + seconds
        while rig.vehicle.t_s < end - 1e-9:
            rig.step(0.05)
            t = rig.vehicle.t_s
            self.reached += [(t, m.seq) for m in rig.gcs.take("MISSION_ITEM_REACHED")]
            self.current += rig.gcs.take("MISSION_CURRENT")
            self.path.append((t, *rig.vehicle.position_m))
            if until is not None and until():
                return True
        return until is None

    @property
    def seqs(self):
        return [s for _, s in self.reached]


MISSION = [
    wp(0, alt=5.0, command=Cmd.NAV_TAKEOFF),
    wp(1, 15.0, 0.0, alt=5.0, params=(2.0, 0.0, 0.0, NAN)),  # hold 2 s
    do(2, Cmd.DO_CHANGE_SPEED, 1, 2.0, -1),
    wp(3, 15.0, 15.0, alt=8.0),
    do(4, Cmd.IMAGE_START_CAPTURE, 0, 1.0, 0),
    do(5, Cmd.NAV_RETURN_TO_LAUNCH),
]


def test_a_mission_is_flown_item_by_item_and_ends_with_the_return(rig):
    assert upload(rig, MISSION).type == M.MAV_MISSION_ACCEPTED
    assert set_mode_mission(rig).result == M.MAV_RESULT_ACCEPTED
    assert rig.vehicle.commander.mode is Mode.MISSION
    arm(rig)
    flight = Flight(rig)
    assert flight.fly(90.0, lambda: rig.vehicle.commander.mode is Mode.RTL)
    assert flight.seqs == [0, 1, 2, 3, 4]  # every item but the final return, once, in order
    times = dict((s, t) for t, s in flight.reached)
    path = np.array(flight.path)
    # reached where they are: within NAV_ACC_RAD (2 m) and NAV_MC_ALT_RAD (0.8 m)
    for seq, (north, west, up) in ((1, (15.0, 0.0, 5.0)), (3, (15.0, -15.0, 8.0))):
        row = path[np.argmin(abs(path[:, 0] - times[seq]))]
        assert math.hypot(row[1] - north, row[2] - west) <= 2.0 + 0.2 and abs(row[3] - up) <= 0.8 + 0.1
    # the 2 s hold at item 1, then DO_CHANGE_SPEED's 2 m/s on the way to item 3
    assert times[2] - times[1] == pytest.approx(2.0, abs=0.1)
    leg = path[(path[:, 0] > times[2] + 4.0) & (path[:, 0] < times[3] - 2.0)]
    speed = np.hypot(*np.gradient(leg[:, 1:3], leg[:, 0], axis=0).T)
    assert speed.max() == pytest.approx(2.0, abs=0.15)
    text = said(rig)
    assert "item 4 IMAGE_START_CAPTURE (0, 1, 0, 0) passed to the payload" in text and "mission: complete" in text
    states = [m.mission_state for m in flight.current]
    assert MissionState.ACTIVE in states and states[-1] == MissionState.COMPLETE
    assert [m.seq for m in flight.current if m.mission_state == MissionState.ACTIVE][:1] == [0]
    assert all(m.total == len(MISSION) for m in flight.current)
    assert {m.mission_mode for m in flight.current} == {1, 2}  # in mission mode, then out of it (RTL)
    # then RTL lands at home and disarms
    assert flight.fly(120.0, lambda: not rig.vehicle.armed)
    assert math.hypot(*rig.vehicle.position_m[:2]) < 0.5


def test_hold_pauses_and_mission_resumes_the_current_item(rig):
    upload(rig, MISSION)
    set_mode_mission(rig)
    arm(rig)
    flight = Flight(rig)
    assert flight.fly(30.0, lambda: 0 in flight.seqs)
    flight.fly(2.0)  # on the way to item 1
    assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO, LOITER_SUB).result == 0
    flight.fly(3.0)
    held = rig.vehicle.position_m
    flight.fly(5.0)
    assert math.dist(held, rig.vehicle.position_m) < 0.2  # holding
    paused = flight.current[-1]
    assert (paused.mission_state, paused.mission_mode, paused.seq) == (MissionState.PAUSED, 2, 1)
    assert set_mode_mission(rig).result == 0
    assert flight.fly(30.0, lambda: 1 in flight.seqs)  # resumed: item 1, not item 0 again
    assert flight.seqs == [0, 1]


def test_set_current_skips_ahead_and_do_jump_repeats(rig):
    plan = [wp(0, alt=4.0, command=Cmd.NAV_TAKEOFF), wp(1, 5.0, 0.0, alt=4.0), wp(2, 5.0, 5.0, alt=4.0),
            do(3, Cmd.DO_JUMP, 1, 2), wp(4, 0.0, 0.0, alt=4.0)]
    upload(rig, plan)
    set_mode_mission(rig)
    arm(rig)
    flight = Flight(rig)
    assert flight.fly(200.0, lambda: 4 in flight.seqs)
    assert flight.seqs == [0, 1, 2, 3, 1, 2, 3, 1, 2, 3, 4]  # jumped back twice, then went on
    # MISSION_SET_CURRENT: answered with MISSION_CURRENT, flown at once
    rig.gcs.mav.mission_set_current_send(1, 1, 2)
    rig.step(0.02)
    assert rig.gcs.last("MISSION_CURRENT").seq == 2
    flight.reached.clear()
    assert flight.fly(60.0, lambda: 4 in flight.seqs)
    assert flight.seqs == [2, 3, 4]  # from item 2 on (the jump's repeats are used up)
    rig.gcs.mav.mission_set_current_send(1, 1, 9)  # past the end: refused, the item stays
    rig.step(0.02)
    assert "no item 9" in said(rig)
    ack = rig.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1, 1)  # item 1, jump counters reset
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert rig.vehicle.commander.navigator.current == 1


def test_arming_in_mission_mode_with_a_waypoint_first_climbs_then_flies(rig):
    upload(rig, [wp(0, 8.0, 0.0, alt=6.0), wp(1, 0.0, 0.0, command=Cmd.NAV_LAND, alt=0.0)])
    set_mode_mission(rig)
    arm(rig)
    flight = Flight(rig)
    assert flight.fly(60.0, lambda: 0 in flight.seqs)
    path = np.array(flight.path)
    climb = path[path[:, 3] < 2.0]  # below MIS_TAKEOFF_ALT it climbed straight up
    assert np.abs(climb[:, 1]).max() < 0.3
    # then NAV_LAND at home: lands and disarms
    assert flight.fly(60.0, lambda: not rig.vehicle.armed)
    assert flight.seqs == [0, 1]
    assert math.hypot(*rig.vehicle.position_m[:2]) < 0.5


def test_a_new_plan_in_flight_replaces_the_old_at_once(rig):
    upload(rig, MISSION)
    set_mode_mission(rig)
    arm(rig)
    flight = Flight(rig)
    assert flight.fly(30.0, lambda: 0 in flight.seqs)
    new = [wp(0, -10.0, 0.0, alt=5.0), wp(1, -10.0, -10.0, alt=5.0, command=Cmd.NAV_LOITER_UNLIM)]
    assert upload(rig, new).type == M.MAV_MISSION_ACCEPTED
    rig.step(0.05)
    assert "new plan of 2 items" in said(rig)
    flight.reached.clear()
    assert flight.fly(60.0, lambda: 1 in flight.seqs)
    assert flight.seqs == [0, 1]
    x, y, _ = rig.vehicle.position_m
    assert math.hypot(x + 10.0, y - 10.0) < 2.0


def test_a_mission_that_cannot_be_flown_does_not_start(rig):
    said(rig)
    assert set_mode_mission(rig).result == M.MAV_RESULT_DENIED
    assert "no mission uploaded" in said(rig)
    upload(rig, [wp(0, 2000.0, 0.0)])
    assert set_mode_mission(rig).result == M.MAV_RESULT_DENIED
    assert "MIS_DIST_1WP" in said(rig)
    rig.vehicle.set_param("GF_MAX_HOR_DIST", 20.0)
    upload(rig, [wp(0, 10.0, 0.0), wp(1, 30.0, 0.0)])  # uploads, but crosses the fence
    ack = rig.command(M.MAV_CMD_MISSION_START, 0, 0)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "item 1 (NAV_WAYPOINT) is outside the geofence" in said(rig)
    assert rig.vehicle.commander.mode is not Mode.MISSION


def test_mission_start_and_pause_continue(rig):
    upload(rig, MISSION)
    arm(rig)
    assert rig.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
    flight = Flight(rig)
    assert flight.fly(30.0, lambda: 0 in flight.seqs)
    assert rig.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 0).result == M.MAV_RESULT_ACCEPTED
    assert rig.vehicle.commander.mode is Mode.HOLD
    assert rig.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 1).result == M.MAV_RESULT_ACCEPTED
    assert rig.vehicle.commander.mode is Mode.MISSION
    assert flight.fly(30.0, lambda: 1 in flight.seqs)


def test_a_90_degree_corner_at_cruise_speed_stays_within_the_bound(rig):
    """The cornering rule (docs/mavlink.md): the next waypoint is flown from the moment the
    acceptance circle (NAV_ACC_RAD 2 m) is entered. At the 5 m/s cruise speed the path
    stays within CORNER_BOUND_M of the planned legs."""
    upload(rig, [wp(0, alt=10.0, command=Cmd.NAV_TAKEOFF), wp(1, 60.0, 0.0, alt=10.0), wp(2, 60.0, 60.0, alt=10.0),
                 wp(3, 60.0, 60.0, alt=10.0, command=Cmd.NAV_LOITER_UNLIM)])
    set_mode_mission(rig)
    arm(rig)
    flight = Flight(rig)
    assert flight.fly(120.0, lambda: 2 in flight.seqs)
    path = np.array(flight.path)
    times = dict((s, t) for t, s in flight.reached)
    legs = path[(path[:, 0] > times[0]) & (path[:, 0] <= times[2])]
    north, east = legs[:, 1], -legs[:, 2]
    # distance to the polyline (0,0)-(60,0)-(60,60) in north/east
    d_leg1 = np.where(north <= 60.0, np.abs(east), np.hypot(north - 60.0, east))
    d_leg2 = np.where(east >= 0.0, np.abs(north - 60.0), np.hypot(north - 60.0, east))
    cross = np.minimum(d_leg1, d_leg2)
    speed = np.hypot(*np.gradient(legs[:, 1:3], legs[:, 0], axis=0).T)
    assert speed.max() > 4.8  # it did reach the cruise speed before the corner
    assert cross.max() < CORNER_BOUND_M, cross.max()


CORNER_BOUND_M = 3.0


def test_ardupilot_flavor_flies_auto_from_item_1():
    rig = Rig(flavor=Flavor.ARDUPILOT, rates=RATES)
    try:
        home = wp(0, alt=0.0, frame=M.MAV_FRAME_GLOBAL, params=(0, 0, 0, 0))
        plan = [home, wp(1, alt=4.0, command=Cmd.NAV_TAKEOFF), wp(2, 6.0, 0.0, alt=4.0)]
        assert upload(rig, plan).type == M.MAV_MISSION_ACCEPTED
        arm(rig)
        ack = rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)  # AUTO
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert rig.gcs.last("HEARTBEAT").custom_mode == 3
        flight = Flight(rig)
        assert flight.fly(60.0, lambda: 2 in flight.seqs)
        assert flight.seqs == [1, 2]  # item 0 is home: not flown
        assert all(m.total == 2 for m in flight.current)  # ... and not counted
    finally:
        rig.close()


def test_ardupilot_loiter_turns_circles_then_goes_on():
    """NAV_LOITER_TURNS (ArduCopter): two turns of 5 m about the item at CIRCLE_RATE's 20 deg/s."""
    rig = Rig(flavor=Flavor.ARDUPILOT, rates=RATES)
    try:
        home = wp(0, alt=0.0, frame=M.MAV_FRAME_GLOBAL, params=(0, 0, 0, 0))
        plan = [home, wp(1, alt=5.0, command=Cmd.NAV_TAKEOFF), wp(2, 10.0, 0.0, alt=5.0,
                command=Cmd.NAV_LOITER_TURNS, params=(2.0, 0.0, 5.0, 0.0)), wp(3, 0.0, 0.0, alt=5.0)]
        assert upload(rig, plan).type == M.MAV_MISSION_ACCEPTED
        arm(rig)
        assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3).result == 0
        flight = Flight(rig)
        assert flight.fly(120.0, lambda: 3 in flight.seqs)
        times = dict((s, t) for t, s in flight.reached)
        path = np.array(flight.path)
        circling = path[(path[:, 0] > times[2] + 10.0) & (path[:, 0] < times[3] - 10.0)]  # (out to the circle first)
        r = np.hypot(circling[:, 1] - 10.0, circling[:, 2])
        assert len(circling) > 20 and np.abs(r - 5.0).max() < 0.3, (r.min(), r.max())
        # two turns at 5 m x 20 deg/s = 1.75 m/s: 2 x 2 pi 5 / 1.75 = 36 s, and the way out and back
        assert 36.0 < times[3] - times[2] < 60.0
    finally:
        rig.close()


def _hermite(p0, p1, t0, t1, u):
    """The cubic Hermite curve written out here (the vehicle's is fcu.vehicle.spline's)."""
    u = u[:, None]
    return ((2 * u**3 - 3 * u**2 + 1) * p0 + (u**3 - 2 * u**2 + u) * t0 + (-2 * u**3 + 3 * u**2) * p1
            + (u**3 - u**2) * t1)


def _unit(v, length):
    return v * length / np.linalg.norm(v)


def test_ardupilot_spline_waypoints_are_flown_as_a_smooth_curve_through_them():
    """NAV_SPLINE_WAYPOINT (ArduCopter): a curve through the spline waypoints, neither a
    straight leg nor a stop at each; tangents from the neighbours (fcu.vehicle.spline)."""
    rig = Rig(flavor=Flavor.ARDUPILOT, rates=RATES)
    try:
        home = wp(0, alt=0.0, frame=M.MAV_FRAME_GLOBAL, params=(0, 0, 0, 0))
        spline = dict(command=Cmd.NAV_SPLINE_WAYPOINT, params=(0.0, 0.0, 0.0, 0.0))
        plan = [home, wp(1, alt=5.0, command=Cmd.NAV_TAKEOFF), wp(2, 0.0, 0.0, alt=5.0),
                wp(3, 20.0, 20.0, alt=5.0, **spline), wp(4, 0.0, 40.0, alt=5.0, **spline),
                wp(5, 20.0, 60.0, alt=5.0, **spline)]
        assert upload(rig, plan).type == M.MAV_MISSION_ACCEPTED
        arm(rig)
        assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3).result == 0
        flight = Flight(rig)
        assert flight.fly(120.0, lambda: 5 in flight.seqs)
        flight.fly(8.0)
        assert flight.seqs == [1, 2, 3, 4, 5]
        times = dict((s, t) for t, s in flight.reached)
        path = np.array(flight.path)
        xy = path[:, 1:3]
        # the planned curves (world NWU: y is west); each tangent scaled to its chord
        p = {k: np.array(v) for k, v in {2: (0.0, 0.0), 3: (20.0, -20.0), 4: (0.0, -40.0), 5: (20.0, -60.0)}.items()}
        u = np.linspace(0.0, 1.0, 400)
        chord = {k: np.linalg.norm(p[k] - p[k - 1]) for k in (3, 4, 5)}
        t3_end = _unit(p[4] - p[2], chord[3])  # the next is a spline: towards it from the origin
        curves = [_hermite(p[2], p[3], p[3] - p[2], t3_end, u),
                  _hermite(p[3], p[4], _unit(t3_end, chord[4]), _unit(p[5] - p[3], chord[4]), u),
                  _hermite(p[4], p[5], _unit(p[5] - p[3], chord[5]), p[5] - p[4], u)]  # the last: stops
        planned = np.vstack(curves)
        on_curves = xy[(path[:, 0] > times[2]) & (path[:, 0] < times[5])]
        off = np.min(np.linalg.norm(on_curves[:, None, :] - planned[None, :, :], axis=2), axis=1)
        assert off.max() < 1.0, off.max()
        # ... which are not the straight legs: the path bulges out of them by metres
        def from_legs(q):
            best = np.inf
            for a, b in ((p[2], p[3]), (p[3], p[4]), (p[4], p[5])):
                k = np.clip(np.dot(q - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
                best = min(best, np.linalg.norm(q - (a + k * (b - a))))
            return best
        assert max(from_legs(q) for q in on_curves) > 2.5
        # through the spline waypoints without stopping, under the horizontal acceleration limit
        through = path[(path[:, 0] > times[3] - 3.0) & (path[:, 0] < times[4] + 3.0)]
        speed = np.hypot(*np.gradient(through[:, 1:3], through[:, 0], axis=0).T)
        assert speed.min() > 2.0, speed.min()
        # (where two splines meet, the tangent is shared but the curvature jumps, and the
        # reference takes that up with a moment above the cruise speed: 0.65 m/s measured)
        assert speed.max() < rig.vehicle.params["MPC_XY_CRUISE"] + 0.75
        # ... and at the last one (nothing follows) it stops there
        assert np.linalg.norm(np.array(rig.vehicle.position_m[:2]) - p[5]) < 0.3
    finally:
        rig.close()


@pytest.mark.parametrize("max_descent", [0.0, 2.0])
def test_ardupilot_payload_place_descends_releases_and_climbs_back(max_descent):
    """NAV_PAYLOAD_PLACE (ArduCopter): down to the touchdown (or param1 m at most), the
    release announced, back up to the item's altitude, then the next item."""
    rig = Rig(flavor=Flavor.ARDUPILOT, rates=RATES)
    try:
        home = wp(0, alt=0.0, frame=M.MAV_FRAME_GLOBAL, params=(0, 0, 0, 0))
        plan = [home, wp(1, alt=5.0, command=Cmd.NAV_TAKEOFF),
                wp(2, 10.0, 0.0, alt=5.0, command=Cmd.NAV_PAYLOAD_PLACE, params=(max_descent, 0.0, 0.0, 0.0)),
                wp(3, 0.0, 0.0, alt=5.0)]
        assert upload(rig, plan).type == M.MAV_MISSION_ACCEPTED
        arm(rig)
        assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3).result == 0
        flight = Flight(rig)
        assert flight.fly(120.0, lambda: 3 in flight.seqs)
        assert flight.seqs == [1, 2, 3] and rig.vehicle.armed
        times = dict((s, t) for t, s in flight.reached)
        path = np.array(flight.path)
        placing = path[(path[:, 0] > times[2]) & (path[:, 0] < times[3])]
        lowest = placing[np.argmin(placing[:, 3])]
        assert math.hypot(lowest[1] - 10.0, lowest[2]) < 0.3  # over the place
        text = said(rig)
        if max_descent == 0.0:
            assert lowest[3] < 0.1 and "item 2 payload placed and released" in text  # down to the ground
        else:
            assert lowest[3] == pytest.approx(5.0 - max_descent, abs=0.3) and "not released" in text
        back_up = placing[placing[:, 0] > lowest[0]]
        assert back_up[:, 3].max() > 5.0 - 0.8  # climbed back before going on
    finally:
        rig.close()
