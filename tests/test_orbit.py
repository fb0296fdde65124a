"""MAV_CMD_DO_ORBIT as PX4's orbit mode, in lock-step over real UDP: the circle flown (radius,
direction by the radius's sign, speed), the yaw behaviours, NaN as default or keep, the
current position as centre, capped limits, ORBIT_EXECUTION_STATUS, the geofence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcu.vehicle.modes import Flavor, Mode

from .lockstep import M, Rig

INT32_MAX = 0x7FFFFFFF
RATES = {"ORBIT_EXECUTION_STATUS": 5.0}  # a light link: the path is read from the vehicle itself
NAN = math.nan


@pytest.fixture
def rig():
    r = Rig(rates=RATES)
    r.take_off(488.0 + 5.0)
    yield r
    r.close()


def orbit(rig, radius, speed=NAN, yaw=NAN, center=None, alt=NAN, frame=M.MAV_FRAME_GLOBAL):
    """DO_ORBIT by COMMAND_INT; ``center`` (north, west) m in the inside frame, None: here."""
    if center is None:
        x = y = INT32_MAX
    else:
        lat, lon, _ = rig.server.ctx.lla((center[0], center[1], 0.0))
        x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
    return rig.command_int(M.MAV_CMD_DO_ORBIT, frame, radius, speed, yaw, NAN, x=x, y=y, z=alt)


def track(rig, seconds):
    """(t, x, y, z, yaw) every 50 ms."""
    out = []
    for _ in range(int(seconds / 0.05)):
        rig.step(0.05)
        out.append((rig.vehicle.t_s, *rig.vehicle.position_m, rig.vehicle.attitude_rad[2]))
    return np.array(out)


def said(rig):
    return "".join(rig.gcs.texts())


@pytest.mark.parametrize("radius", [8.0, -8.0])
def test_the_circle_is_flown_at_its_radius_speed_and_direction(rig, radius):
    assert orbit(rig, radius, 2.0, 0, center=(10.0, 0.0), alt=488.0 + 6.0).result == M.MAV_RESULT_ACCEPTED
    assert rig.vehicle.commander.mode is Mode.ORBIT
    assert rig.gcs.last("HEARTBEAT").custom_mode == (3 << 16) | (1 << 24)  # PX4's POSCTL.ORBIT
    track(rig, 25.0)  # get onto the circle
    path = track(rig, 30.0)
    r = np.hypot(path[:, 1] - 10.0, path[:, 2])
    assert np.abs(r - 8.0).max() < 0.1 and np.abs(path[:, 3] - 6.0).max() < 0.05
    speed = np.hypot(*np.gradient(path[:, 1:3], path[:, 0], axis=0).T)
    assert speed.mean() == pytest.approx(2.0, abs=0.05)
    bearing = np.unwrap(np.arctan2(-path[:, 2], path[:, 1] - 10.0))  # north = 0, east = +pi/2 (NED heading)
    turning = np.sign(bearing[-1] - bearing[0])
    assert turning == (1.0 if radius > 0 else -1.0)  # > 0: clockwise seen from above (north -> east)
    # yaw behaviour 0: the nose at the centre
    to_center = np.arctan2(0.0 - path[:, 2], 10.0 - path[:, 1])
    assert np.abs(np.angle(np.exp(1j * (path[:, 4] - to_center)))).max() < math.radians(5)
    status = rig.gcs.last("ORBIT_EXECUTION_STATUS")
    assert status.radius == pytest.approx(radius) and status.frame == M.MAV_FRAME_GLOBAL
    assert status.x == round(rig.server.ctx.lla((10.0, 0.0, 0.0))[0] * 1e7)


def test_nan_keeps_what_is_flown_and_here_is_the_default_centre(rig):
    said(rig)
    assert orbit(rig, NAN).result == M.MAV_RESULT_ACCEPTED  # defaults: 10 m, 1 m/s, about here
    first = rig.vehicle.commander.orbit_state
    assert (abs(first.radius_m), first.speed_m_s) == (10.0, 1.0)
    assert first.center_m == pytest.approx(rig.vehicle.position_m[:2], abs=1e-6)
    rig.step(2.0)
    assert orbit(rig, NAN, 2.5, NAN).result == M.MAV_RESULT_ACCEPTED  # only the speed changes
    second = rig.vehicle.commander.orbit_state
    assert (second.radius_m, second.speed_m_s, second.center_m) == (first.radius_m, 2.5, first.center_m)


def test_values_past_the_limits_are_capped_not_refused(rig):
    said(rig)
    assert orbit(rig, 5.0, 50.0).result == M.MAV_RESULT_ACCEPTED
    state = rig.vehicle.commander.orbit_state
    assert state.speed_m_s == pytest.approx(math.sqrt(3.0 * 5.0))  # the centripetal limit sqrt(a r)
    assert orbit(rig, -50_000.0, NAN).result == M.MAV_RESULT_ACCEPTED
    assert rig.vehicle.commander.orbit_state.radius_m == -1000.0  # MC_ORBIT_RAD_MAX, the direction kept
    text = said(rig)
    assert "speed 50 m/s capped" in text and "radius 50000 m capped to 1000 m" in text


@pytest.mark.parametrize(("behaviour", "check"), [(1, "initial"), (3, "tangent")])
def test_yaw_behaviours(rig, behaviour, check):
    yaw0 = rig.vehicle.attitude_rad[2]
    assert orbit(rig, 6.0, 1.5, behaviour, center=(6.0, 0.0)).result == M.MAV_RESULT_ACCEPTED
    track(rig, 20.0)
    path = track(rig, 10.0)
    if check == "initial":
        want = np.full(len(path), yaw0)
    else:
        v = np.gradient(path[:, 1:3], path[:, 0], axis=0)
        want = np.arctan2(v[:, 1], v[:, 0])
    assert np.abs(np.angle(np.exp(1j * (path[:, 4] - want)))).max() < math.radians(6)


def test_orbit_refusals(rig):
    said(rig)
    assert orbit(rig, 0.0).result == M.MAV_RESULT_DENIED and "radius 0" in said(rig)
    assert orbit(rig, 5.0, 1.0, 9).result == M.MAV_RESULT_DENIED and "yaw behaviour 9" in said(rig)
    rig.vehicle.set_param("GF_MAX_HOR_DIST", 10.0)
    assert orbit(rig, 8.0, center=(5.0, 0.0)).result == M.MAV_RESULT_DENIED
    assert "the circle is outside the geofence" in said(rig)
    # leaving orbit: any other mode
    assert orbit(rig, 3.0).result == M.MAV_RESULT_ACCEPTED
    assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3).result == 0
    assert rig.vehicle.commander.mode is Mode.HOLD
    rig.step(0.5)
    rig.gcs.take("ORBIT_EXECUTION_STATUS")
    rig.step(1.0)
    assert rig.gcs.take("ORBIT_EXECUTION_STATUS") == []  # only while orbiting


def test_orbit_needs_a_flying_px4_vehicle():
    ground = Rig(rates=RATES)
    try:
        assert orbit(ground, 5.0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    finally:
        ground.close()
    ap = Rig(flavor=Flavor.ARDUPILOT, rates=RATES)
    try:
        assert orbit(ap, 5.0).result == M.MAV_RESULT_DENIED
        assert "CIRCLE mode" in said(ap)
    finally:
        ap.close()


# --- the same from the ground station ----------------------------------------------------------------------

def test_the_ground_station_library_orbits():
    from groundstation.sitl import Sitl

    with Sitl(rates="onboard") as sitl:
        uav = sitl.client
        uav.takeoff(4.0)
        uav.arm()
        uav.advance_until(lambda: sitl.vehicle.position_m[2] > 3.9, 20, "the climb")
        here = sitl.vehicle.position_m
        uav.orbit(-5.0, 1.5, 0)
        assert sitl.vehicle.commander.mode is Mode.ORBIT
        state = sitl.vehicle.commander.orbit_state
        assert (state.radius_m, state.speed_m_s) == (-5.0, 1.5)
        assert state.center_m == pytest.approx(here[:2], abs=1e-6)
        uav.advance(30.0)
        x, y, _ = sitl.vehicle.position_m
        assert math.hypot(x - here[0], y - here[1]) == pytest.approx(5.0, abs=0.1)


def test_quadgcs_orbit(tmp_path):
    from .test_quadgcs import gcs, vehicle

    with vehicle() as (url, _):
        r = gcs("orbit", "5", "--connect", url)
        assert r.rc == 1 and "orbit refused: not flying" in r.stderr, r.stderr  # on the ground
        assert gcs("takeoff", "--altitude", "3", "--connect", url).rc == 0  # PX4: climbs at arming
        assert gcs("arm", "--connect", url).rc == 0
        assert gcs("goto", "0", "0", "-3", "--wait", "--connect", url).rc == 0  # (up there)
        r = gcs("orbit", "5", "--speed", "1", "--connect", url)
        assert r.rc == 0 and "orbiting about here: radius 5 m (clockwise), 1 m/s" in r.stdout, r.stderr
        r = gcs("orbit", "5", "--center", "north,south", "--connect", url)
        assert r.rc == 2 and "--center 'north,south': expected LAT,LON" in r.stderr
