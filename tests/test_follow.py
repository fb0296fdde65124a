"""Follow-me in lock-step over real UDP with pymavlink's codec: FOLLOW_TARGET reports of a
target moving at 3 m/s, the vehicle in AUTO.FOLLOW_TARGET keeping FLW_TGT_DST at FLW_TGT_FA
from the target's heading and FLW_TGT_HT above home, the nose on the target; a new angle
flown round the target; a lost target held; bad reports refused."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from fcu import frames
from fcu.vehicle.modes import Mode

from .lockstep import M, Rig

AUTO, FOLLOW_TARGET = 4, 8
POS_VEL = 0b11


class Target:
    """A target moving at ``velocity_ned`` (m/s) from ``start_ned`` (m), reported at 5 Hz."""

    def __init__(self, rig, start_ned, velocity_ned):
        self.rig = rig
        self.start = np.array(start_ned, dtype=float)
        self.velocity = np.array(velocity_ned, dtype=float)
        self.t0 = rig.vehicle.t_s
        self.rows: list[tuple] = []  # t, target N, E, vehicle N, E, up, yaw (inside)

    def ned(self):
        return self.start + self.velocity * (self.rig.vehicle.t_s - self.t0)

    def fly(self, seconds, report=True):
        rig = self.rig
        for _ in range(int(round(seconds / 0.2))):
            n, e, d = self.ned()
            lat, lon, alt = rig.server.ctx.lla(frames.nwu_from_ned(n, e, d))
            if report:
                rig.gcs.mav.follow_target_send(0, POS_VEL, int(lat * 1e7), int(lon * 1e7), alt,
                                               [float(c) for c in self.velocity], [0.0] * 3, [1.0, 0, 0, 0],
                                               [0.0] * 3, [0.0] * 3, 0)
            rig.step(0.2)
            vn, ve, vd = frames.ned_from_nwu(*rig.vehicle.position_m)
            tn, te, _ = self.ned()
            self.rows.append((rig.vehicle.t_s, tn, te, vn, ve, -vd, rig.vehicle.attitude_rad[2]))
        return np.array(self.rows)


@pytest.fixture
def rig():
    r = Rig(rates={"HEARTBEAT": 1.0})
    r.take_off(5.0 + 488.0)
    yield r
    r.close()


def follow_mode(rig):
    ack = rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO, FOLLOW_TARGET)
    assert ack.result == M.MAV_RESULT_ACCEPTED and rig.vehicle.commander.mode is Mode.FOLLOW


def test_follows_a_target_moving_at_3_m_s_behind_at_the_distance_and_height(rig):
    target = Target(rig, (10.0, 0.0, -1.0), (3.0, 0.0, 0.0))  # north at 3 m/s
    target.fly(0.4)
    follow_mode(rig)
    rows = target.fly(30.0)
    late = rows[rows[:, 0] > rows[-1, 0] - 10.0]
    p = rig.vehicle.params
    offset = late[:, 3:5] - late[:, 1:3]  # vehicle from target, N E
    distance = np.hypot(offset[:, 0], offset[:, 1])
    assert np.abs(distance - p["FLW_TGT_DST"]).max() < 0.2, (distance.min(), distance.max())
    bearing = np.degrees(np.arctan2(offset[:, 1], offset[:, 0]))  # from north, clockwise
    assert np.abs(((bearing - 180.0) + 180.0) % 360.0 - 180.0).max() < 2.0  # behind a north-bound target
    assert np.abs(late[:, 5] - p["FLW_TGT_HT"]).max() < 0.3  # FLW_TGT_HT above home
    heading = np.array([frames.heading_ned_deg(y) for y in late[:, 6]])
    assert np.abs((heading + 180.0) % 360.0 - 180.0).max() < 5.0  # the nose on the target (north)
    # FLW_TGT_FA 90: to the target's right (east of it), reached going round at most FLW_TGT_MAX_VEL
    rig.vehicle.set_param("FLW_TGT_FA", 90.0)
    rows = target.fly(20.0)
    late = rows[rows[:, 0] > rows[-1, 0] - 5.0]
    offset = late[:, 3:5] - late[:, 1:3]
    bearing = np.degrees(np.arctan2(offset[:, 1], offset[:, 0]))
    assert np.abs(bearing - 90.0).max() < 5.0


def test_a_lost_target_is_held_and_bad_reports_are_refused(rig):
    target = Target(rig, (10.0, 0.0, -1.0), (0.0, 3.0, 0.0))
    target.fly(0.4)
    follow_mode(rig)
    target.fly(10.0)
    rig.gcs.texts()
    target.fly(4.0, report=False)  # silent for more than 3 s
    assert "follow: no target (FOLLOW_TARGET), holding" in "".join(rig.gcs.texts())
    target.fly(3.0, report=False)  # (braking from 3 m/s)
    held = rig.vehicle.position_m
    target.fly(3.0, report=False)
    assert math.dist(held, rig.vehicle.position_m) < 0.2 and math.hypot(*rig.vehicle.velocity_m_s) < 0.1
    rig.gcs.mav.follow_target_send(0, 0, 0, 0, 0.0, [0.0] * 3, [0.0] * 3, [1.0, 0, 0, 0], [0.0] * 3, [0.0] * 3, 0)
    rig.gcs.mav.follow_target_send(0, POS_VEL, 95 * 10**7, 0, 500.0, [0.0] * 3, [0.0] * 3, [1.0, 0, 0, 0],
                                   [0.0] * 3, [0.0] * 3, 0)
    rig.step(0.05)
    text = "".join(rig.gcs.texts())
    assert "no position (est_capabilities bit 0)" in text and "out of range or not finite" in text
    target.fly(1.0)
    assert "follow: target back" in "".join(rig.gcs.texts())


def test_quadgcs_follow_streams_a_moving_target_that_the_vehicle_follows(tmp_path):
    from .test_quadgcs import gcs, vehicle

    prflt = tmp_path / "follow.params"
    prflt.write_text("COM_DISARM_PRFLT 0\nFLW_TGT_DST 6\n")
    # 3x real time, not the module's 5x: the target is streamed on the wall clock, and at 5x under a
    # full suite's load a fresh-clone run ended 6.34 m behind it (alone it ends 6.02 m behind at 5x)
    with vehicle("--speed", "3", "--params", prflt) as (url, _):
        assert gcs("arm", "--connect", url).rc == 0
        assert gcs("takeoff", "--altitude", "3", "--wait", "--connect", url).rc == 0
        r = gcs("follow", "--speed", "3", "--heading", "90", "--duration", "25", "--connect", url)
        assert r.rc == 0, r.stderr
        lines = [line for line in r.stdout.splitlines() if line.startswith("t ")]
        last = re.search(r"(\S+) m from the target, bearing\s+(\S+) deg, (\S+) m up", lines[-1])
        assert last is not None, r.stdout
        distance, bearing, up = (float(g) for g in last.groups())
        assert distance == pytest.approx(6.0, abs=0.3)  # FLW_TGT_DST
        assert bearing == pytest.approx(270.0, abs=6.0)  # behind (west of) an east-bound target
        assert up == pytest.approx(8.0, abs=0.5)  # FLW_TGT_HT
        assert "target stopped; holding" in r.stdout
        r = gcs("follow", "--rate", "0", "--connect", url)
        assert r.rc == 2 and "--rate" in r.stderr


# --- ArduPilot's FOLLOW (FOLL_*) ------------------------------------------------------------------

AP_FOLLOW = 23


@pytest.fixture
def ap():
    from fcu.vehicle.modes import Flavor

    r = Rig(Flavor.ARDUPILOT, rates={"HEARTBEAT": 1.0})
    r.take_off(5.0)
    yield r
    r.close()


def ap_follow(rig):
    return rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_FOLLOW)


def test_ardupilot_follow_needs_foll_enable_then_keeps_its_offset_from_the_leads_heading(ap):
    assert ap_follow(ap).result == M.MAV_RESULT_DENIED
    assert "set FOLL_ENABLE = 1 for FOLLOW" in "".join(ap.gcs.texts())
    for name, value in (("FOLL_ENABLE", 1), ("FOLL_OFS_TYPE", 1), ("FOLL_OFS_X", -10.0), ("FOLL_OFS_Y", 4.0),
                        ("FOLL_OFS_Z", -6.0)):
        ap.vehicle.set_param(name, value)
    target = Target(ap, (15.0, 5.0, -1.0), (0.0, 3.0, 0.0))  # east at 3 m/s, 1 m up
    target.fly(0.4)
    assert ap_follow(ap).result == M.MAV_RESULT_ACCEPTED and ap.vehicle.commander.mode is Mode.FOLLOW
    rows = target.fly(30.0)
    late = rows[rows[:, 0] > rows[-1, 0] - 10.0]
    offset = late[:, 3:5] - late[:, 1:3]  # vehicle from the lead, N E
    # heading east: 10 m behind is 10 m west, 4 m to the right is 4 m south
    assert np.abs(offset[:, 0] - (-4.0)).max() < 0.3 and np.abs(offset[:, 1] - (-10.0)).max() < 0.3, offset[-1]
    assert np.abs(late[:, 5] - (1.0 + 6.0)).max() < 0.3  # 6 m above the lead
    heading = np.array([frames.heading_ned_deg(y) for y in late[:, 6]])
    bearing = np.degrees(np.arctan2(-offset[:, 1], -offset[:, 0]))  # of the lead, from the vehicle
    assert np.abs((heading - bearing + 180.0) % 360.0 - 180.0).max() < 5.0  # FOLL_YAW_BEHAVE 1: facing it


def test_ardupilot_follow_of_another_vehicles_global_position_int_with_its_offset_at_entry(ap):
    """FOLL_SYSID 0: the first other system heard sending GLOBAL_POSITION_INT is the lead (a
    third system is ignored); offsets all 0: the vehicle keeps where it was from the lead."""
    ap.vehicle.set_param("FOLL_ENABLE", 1)
    ap.vehicle.set_param("FOLL_YAW_BEHAVE", 2)  # the lead's heading
    lead = M.MAVLink(ap.gcs, srcSystem=7, srcComponent=1)
    other = M.MAVLink(ap.gcs, srcSystem=9, srcComponent=1)
    n0, e0, _ = frames.ned_from_nwu(*ap.vehicle.position_m)
    start = (n0 + 20.0, e0 - 5.0, -3.0)  # NED: 20 m north, 5 m west, 3 m up
    rows = []
    for k in range(200):  # 40 s at 5 Hz: north at 2 m/s
        t = k * 0.2
        n, e, d = start[0] + 2.0 * t, start[1], start[2]
        lat, lon, alt = ap.server.ctx.lla(frames.nwu_from_ned(n, e, d))
        lead.global_position_int_send(int(t * 1000), int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 3000,
                                      200, 0, 0, 0)
        olat, olon, oalt = ap.server.ctx.lla(frames.nwu_from_ned(n - 60.0, e, d))
        other.global_position_int_send(int(t * 1000), int(olat * 1e7), int(olon * 1e7), int(oalt * 1000), 0,
                                       0, 0, 0, 0)
        if k == 2:
            here = frames.ned_from_nwu(*ap.vehicle.position_m)
            assert ap_follow(ap).result == M.MAV_RESULT_ACCEPTED
            entry = (here[0] - n, here[1] - e, here[2] - d)  # the offset kept from now on
        ap.step(0.2)
        vn, ve, vd = frames.ned_from_nwu(*ap.vehicle.position_m)
        rows.append((t, vn - n - 2.0 * 0.2, ve - e, vd - d, ap.vehicle.attitude_rad[2]))
    late = np.array(rows[-50:])
    assert np.abs(late[:, 1] - entry[0]).max() < 0.5 and np.abs(late[:, 2] - entry[1]).max() < 0.5, late[-1]
    assert np.abs(late[:, 3] - entry[2]).max() < 0.3
    heading = np.array([frames.heading_ned_deg(y) for y in late[:, 4]])
    assert np.abs((heading + 180.0) % 360.0 - 180.0).max() < 3.0  # the lead's heading: north


def test_ardupilot_follow_holds_while_the_lead_is_beyond_foll_dist_max(ap):
    ap.vehicle.set_param("FOLL_ENABLE", 1)
    ap.vehicle.set_param("FOLL_DIST_MAX", 50.0)
    target = Target(ap, (120.0, 0.0, -1.0), (0.0, 0.0, 0.0))
    target.fly(0.4)
    held = ap.vehicle.position_m
    assert ap_follow(ap).result == M.MAV_RESULT_ACCEPTED
    target.fly(5.0)
    assert math.dist(ap.vehicle.position_m, held) < 0.5
    assert "the lead is farther than FOLL_DIST_MAX, holding" in "".join(ap.gcs.texts())
