"""fcu.frames: the inside NWU/FLU frames against MAVLink's NED/FRD, rates, forces and geodesy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sim.jit
from fcu.frames import (
    EARTH_RADIUS_M,
    body_rates_frd,
    euler_from_quaternion_frd,
    euler_rates_from_body_frd,
    flu_euler_from_frd,
    frd_euler_from_flu,
    global_from_local_ned,
    heading_ned_deg,
    local_ned_from_global,
    ned_from_nwu,
    nwu_from_ned,
    quaternion_frd,
    rotation_nwu_from_flu,
    specific_force_frd,
)
from sim.disturbance import NONE
from sim.vehicle import Vehicle

G = 9.81
HOME = (47.397742, 8.545594, 488.0)  # PX4's default SITL home (Zurich)
R_EARTH = 6371000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH
T = np.diag([1.0, -1.0, -1.0])  # NWU <-> NED and FLU <-> FRD
FAST = settings(deadline=None, max_examples=60)

finite = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-math.pi, math.pi)
tilt = st.floats(-1.4, 1.4)  # |theta| < pi/2, away from gimbal lock
rate = st.floats(-10.0, 10.0)


def _angle_diff(a, b):
    return abs(math.remainder(a - b, 2.0 * math.pi))


def _quat_matrix(q):
    """Rotation matrix of a Hamilton quaternion (w, x, y, z), written out from its definition."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _destination(lat_deg, lon_deg, bearing_rad, distance_m):
    """The great-circle destination on PX4's sphere (spherical trigonometry, an independent
    reference for the projection: azimuthal equidistant keeps distance and azimuth from home)."""
    lat, lon, delta = math.radians(lat_deg), math.radians(lon_deg), distance_m / R_EARTH
    lat2 = math.asin(math.sin(lat) * math.cos(delta) + math.cos(lat) * math.sin(delta) * math.cos(bearing_rad))
    lon2 = lon + math.atan2(math.sin(bearing_rad) * math.sin(delta) * math.cos(lat),
                            math.cos(delta) - math.sin(lat) * math.sin(lat2))
    return math.degrees(lat2), math.degrees(math.remainder(lon2, 2.0 * math.pi))


def _distance_bearing(lat1_deg, lon1_deg, lat2_deg, lon2_deg):
    """Haversine distance (m) and initial bearing (rad) on PX4's sphere."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dl = math.radians(lon2_deg - lon1_deg)
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    bearing = math.atan2(math.sin(dl) * math.cos(p2),
                         math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl))
    return 2 * R_EARTH * math.asin(math.sqrt(h)), bearing


# ------------------------------------------------------------------------ positions


def test_positions_named_directions():
    assert ned_from_nwu(5.0, 0.0, 0.0) == (5.0, 0.0, 0.0)  # north stays north
    assert ned_from_nwu(0.0, 5.0, 0.0) == (0.0, -5.0, 0.0)  # 5 m west is e = -5
    assert ned_from_nwu(0.0, 0.0, 2.0) == (0.0, 0.0, -2.0)  # 2 m up is d = -2
    assert nwu_from_ned(1.0, 2.0, 3.0) == (1.0, -2.0, -3.0)


@FAST
@given(finite, finite, finite)
def test_position_round_trips(a, b, c):
    assert nwu_from_ned(*ned_from_nwu(a, b, c)) == (a, b, c)
    assert ned_from_nwu(*nwu_from_ned(a, b, c)) == (a, b, c)


# ------------------------------------------------------------------------ geodesy


def test_five_metres_north_west_and_two_up():
    lat, lon, alt = global_from_local_ned(*ned_from_nwu(5.0, 0.0, 0.0), *HOME)
    assert lat > HOME[0]
    assert lat - HOME[0] == pytest.approx(5.0 / 111_320.0, rel=1e-2)
    assert math.radians(lat - HOME[0]) == pytest.approx(5.0 / R_EARTH, rel=1e-9)
    assert lon == HOME[1] and alt == HOME[2]

    n, e, d = ned_from_nwu(0.0, 5.0, 0.0)
    assert (n, e, d) == (0.0, -5.0, 0.0)
    lat, lon, alt = global_from_local_ned(n, e, d, *HOME)
    assert lon < HOME[1]
    assert math.radians(HOME[1] - lon) == pytest.approx(5.0 / (R_EARTH * math.cos(math.radians(HOME[0]))), rel=1e-7)
    assert lat == pytest.approx(HOME[0], abs=1e-10)  # 5 m along the east-west great circle: 2 um of curvature

    n, e, d = ned_from_nwu(0.0, 0.0, 2.0)
    lat, lon, alt = global_from_local_ned(n, e, d, *HOME)
    assert (lat, lon) == HOME[:2]
    assert alt == pytest.approx(HOME[2] + 2.0, abs=1e-12)
    assert local_ned_from_global(lat, lon, alt, *HOME) == pytest.approx((0.0, 0.0, -2.0), abs=1e-12)


def test_the_projection_is_px4s_sphere():
    """PX4 projects on a sphere of 6371 km, not on the WGS-84 ellipsoid: 1 km east of its SITL
    home is 0.3 % further in longitude on the ellipsoid, 2.6 m, which PX4 tools would see."""
    assert EARTH_RADIUS_M == R_EARTH
    _, lon, _ = global_from_local_ned(0.0, 1000.0, 0.0, *HOME)
    _, lon_ref = _destination(HOME[0], HOME[1], math.pi / 2, 1000.0)
    east_error_m = math.radians(lon - lon_ref) * R_EARTH * math.cos(math.radians(HOME[0]))
    assert abs(east_error_m) < 1e-6


@pytest.mark.parametrize("home", [HOME, (0.0, 179.9995, 0.0), (-62.5, -60.0, 10.0), (80.0, 0.0, 0.0)])
def test_geodesy_matches_great_circles_over_three_kilometres(home):
    for k in range(12):
        az = k * math.pi / 6.0 + 0.1
        for dist in (0.3, 40.0, 3000.0):
            n, e = dist * math.cos(az), dist * math.sin(az)
            lat, lon, _ = global_from_local_ned(n, e, 0.0, *home)
            assert -180.0 < lon <= 180.0
            lat_ref, lon_ref = _destination(home[0], home[1], az, dist)
            assert math.radians(lat - lat_ref) * R_EARTH == pytest.approx(0.0, abs=1e-6)
            assert math.radians(math.remainder(lon - lon_ref, 360.0)) * R_EARTH * math.cos(math.radians(lat)) \
                == pytest.approx(0.0, abs=1e-6)
            # and back: the local offset has the great circle's length and bearing
            n2, e2, _ = local_ned_from_global(lat_ref, lon_ref, 0.0, home[0], home[1], 0.0)
            dist_ref, bearing_ref = _distance_bearing(home[0], home[1], lat_ref, lon_ref)
            assert math.hypot(n2, e2) == pytest.approx(dist_ref, abs=1e-6)
            assert math.atan2(e2, n2) == pytest.approx(bearing_ref, abs=1e-9 + 1e-6 / dist)


def test_east_is_the_great_circle_not_the_parallel():
    # 1 km east along the great circle ends south of the parallel by s^2 tan(lat) / (2 R), ~8.5 cm here
    lat, _, _ = global_from_local_ned(0.0, 1000.0, 0.0, *HOME)
    drop_m = math.radians(HOME[0] - lat) * R_EARTH
    assert drop_m == pytest.approx(1000.0**2 * math.tan(math.radians(HOME[0])) / (2.0 * R_EARTH), rel=1e-3)


@FAST
@given(
    st.floats(-3000.0, 3000.0),
    st.floats(-3000.0, 3000.0),
    st.floats(-500.0, 500.0),
    st.floats(-85.0, 85.0),
    st.floats(-180.0, 180.0),
    st.floats(-100.0, 3000.0),
)
def test_geodesy_round_trips(n, e, d, home_lat, home_lon, home_alt):
    home = (home_lat, home_lon, home_alt)
    lat, lon, alt = global_from_local_ned(n, e, d, *home)
    n2, e2, d2 = local_ned_from_global(lat, lon, alt, *home)
    assert math.hypot(n2 - n, e2 - e) < 1e-6
    assert d2 == pytest.approx(d, abs=1e-9)
    lat2, lon2, alt2 = global_from_local_ned(n2, e2, d2, *home)
    assert abs(math.radians(lat2 - lat)) * R_EARTH < 1e-6
    assert abs(math.radians(math.remainder(lon2 - lon, 360.0))) * R_EARTH * math.cos(math.radians(lat)) < 1e-6
    assert alt2 == pytest.approx(alt, abs=1e-9)


# ------------------------------------------------------------------------ Euler angles


def test_yaw_west_is_ned_minus_ninety_heading_270():
    roll, pitch, yaw = frd_euler_from_flu(0.0, 0.0, math.radians(90.0))
    assert (roll, pitch) == (0.0, -0.0)
    assert yaw == pytest.approx(-math.pi / 2.0)
    assert heading_ned_deg(math.radians(90.0)) == pytest.approx(270.0)
    assert heading_ned_deg(math.radians(-90.0)) == pytest.approx(90.0)  # clockwise: east
    assert heading_ned_deg(0.0) == 0.0
    assert heading_ned_deg(1e-18) == 0.0  # a hair west of north: (-tiny) % 360 rounds to 360, never returned
    assert heading_ned_deg(math.pi) == pytest.approx(180.0)
    assert heading_ned_deg(3.0 * math.pi / 2.0) == pytest.approx(90.0)


def test_yaw_wrapped():
    assert frd_euler_from_flu(0.0, 0.0, 3.0 * math.pi / 2.0)[2] == pytest.approx(math.pi / 2.0)
    assert frd_euler_from_flu(0.0, 0.0, math.pi)[2] == math.pi  # -pi -> pi: the interval is (-pi, pi]
    assert frd_euler_from_flu(0.0, 0.0, -math.pi)[2] == math.pi
    assert flu_euler_from_frd(0.0, 0.0, 7.0)[2] == pytest.approx(-7.0 + 2.0 * math.pi)


def test_positive_theta_is_nose_down_negative_pitch_and_flies_north():
    theta = 0.2
    assert frd_euler_from_flu(0.0, theta, 0.0)[1] == -theta
    # the FRD nose points down (d > 0) in NED
    nose_ned = _quat_matrix(quaternion_frd(*frd_euler_from_flu(0.0, theta, 0.0))) @ [1.0, 0.0, 0.0]
    assert nose_ned[2] == pytest.approx(math.sin(theta))
    # and the plant (eq 12, row x'') accelerates north under hover thrust
    plant = sim.jit.plain("sim.dynamics")
    veh = Vehicle()
    x = plant.initial_state(position_m=(0.0, 0.0, 5.0), attitude_rad=(0.0, theta, 0.0))
    w = veh.hover_omega_rad_s
    acc = plant.state_derivative(x, w, w, w, w, veh.to_array(), NONE.to_array(), 0.0)
    assert acc[7] > 0.5 and abs(acc[9]) < 1e-12


@FAST
@given(angle, tilt, st.floats(-20.0, 20.0))
def test_euler_round_trips(phi, theta, psi):
    roll, pitch, yaw = frd_euler_from_flu(phi, theta, psi)
    assert -math.pi < yaw <= math.pi
    assert (roll, pitch) == (phi, -theta)
    phi2, theta2, psi2 = flu_euler_from_frd(roll, pitch, yaw)
    assert (phi2, theta2) == (phi, theta)
    assert -math.pi < psi2 <= math.pi
    assert _angle_diff(psi2, psi) < 1e-12
    assert frd_euler_from_flu(phi2, theta2, psi2) == pytest.approx((roll, pitch, yaw), abs=1e-12)


@FAST
@given(angle, tilt, angle)
def test_frd_matrix_is_the_conjugated_inside_matrix(phi, theta, psi):
    r_inside = rotation_nwu_from_flu(phi, theta, psi)
    np.testing.assert_allclose(r_inside, _rz(psi) @ _ry(theta) @ _rx(phi), atol=1e-15)
    q = quaternion_frd(*frd_euler_from_flu(phi, theta, psi))
    assert math.fsum(c * c for c in q) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(_quat_matrix(q), T @ r_inside @ T, atol=1e-14)


def test_rotation_matches_eq_12_thrust_direction():
    phi, theta, psi = 0.3, -0.4, 2.0
    sf, cf, s_t, c_t, sp, cp = (math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta),
                                math.sin(psi), math.cos(psi))
    thrust_dir = [cf * s_t * cp + sf * sp, cf * s_t * sp - sf * cp, cf * c_t]  # eq 12, rows x'', y'', z''
    np.testing.assert_allclose(rotation_nwu_from_flu(phi, theta, psi) @ [0.0, 0.0, 1.0], thrust_dir, atol=1e-15)


# ------------------------------------------------------------------------ quaternion


@FAST
@given(angle, tilt, angle)
def test_quaternion_nose_points_along_the_heading(phi, theta, psi):
    q = quaternion_frd(*frd_euler_from_flu(phi, theta, psi))
    nose = _quat_matrix(q) @ [1.0, 0.0, 0.0]
    azimuth_deg = math.degrees(math.atan2(nose[1], nose[0]))  # east over north
    diff = (azimuth_deg - heading_ned_deg(psi) + 180.0) % 360.0 - 180.0
    assert abs(diff) < 1e-9


def test_quaternion_named_attitudes():
    # yaw west (psi = +90 deg): q = rotation by -90 deg about NED down
    q = quaternion_frd(*frd_euler_from_flu(0.0, 0.0, math.pi / 2.0))
    assert q == pytest.approx((math.sqrt(0.5), 0.0, 0.0, -math.sqrt(0.5)), abs=1e-15)
    assert quaternion_frd(0.0, 0.0, 0.0) == (1.0, 0.0, 0.0, 0.0)


def test_quaternion_agrees_with_pymavlink():
    pmq = pytest.importorskip("pymavlink.quaternion")
    rng = np.random.default_rng(3)
    for _ in range(20):
        roll, pitch, yaw = rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)
        q = quaternion_frd(roll, pitch, yaw)
        np.testing.assert_allclose(q, pmq.Quaternion([roll, pitch, yaw]).q, atol=1e-12)
        np.testing.assert_allclose(euler_from_quaternion_frd(q), pmq.Quaternion(list(q)).euler, atol=1e-9)


@FAST
@given(angle, st.floats(-1.5, 1.5), angle, st.sampled_from([1.0, -1.0, 2.5]))
def test_quaternion_round_trips(roll, pitch, yaw, scale):
    q = quaternion_frd(roll, pitch, yaw)
    roll2, pitch2, yaw2 = euler_from_quaternion_frd([scale * c for c in q])  # -q is the same rotation
    assert -math.pi < yaw2 <= math.pi
    assert pitch2 == pytest.approx(pitch, abs=1e-7)
    assert _angle_diff(roll2, roll) < 1e-7 and _angle_diff(yaw2, yaw) < 1e-7
    q2 = np.array(quaternion_frd(roll2, pitch2, yaw2))
    sign = 1.0 if float(np.dot(q2, q)) >= 0.0 else -1.0  # q and -q are the same rotation
    np.testing.assert_allclose(sign * q2, q, atol=1e-12)


# ------------------------------------------------------------------------ body rates


def _eq4(phi, theta):
    sf, cf, s_t, c_t = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return np.array([[1.0, 0.0, -s_t], [0.0, cf, c_t * sf], [0.0, -sf, cf * c_t]])


@FAST
@given(angle, tilt, angle, rate, rate, rate)
def test_body_rates_are_eq_4_then_frd(phi, theta, psi, dphi, dtheta, dpsi):
    pqr_flu = _eq4(phi, theta) @ [dphi, dtheta, dpsi]
    np.testing.assert_allclose(body_rates_frd(phi, theta, psi, dphi, dtheta, dpsi), T @ pqr_flu, atol=1e-12)
    # the same relation written in the FRD angles (eq 4 is frame-agnostic for ZYX)
    roll, pitch, _ = frd_euler_from_flu(phi, theta, psi)
    np.testing.assert_allclose(
        body_rates_frd(phi, theta, psi, dphi, dtheta, dpsi), _eq4(roll, pitch) @ [dphi, -dtheta, -dpsi], atol=1e-12
    )


@pytest.mark.parametrize("psi", [0.0, 1.0, -2.5])
def test_body_rates_when_level(psi):
    assert body_rates_frd(0.0, 0.0, psi, 0.3, -0.7, 1.1) == (0.3, 0.7, -1.1)


def test_body_rates_are_the_angular_velocity_of_eq_2():
    """Independently of eq 4: the body angular velocity is vee(R^T R') of the moving eq-2 matrix."""
    rng = np.random.default_rng(11)
    h = 1e-6
    for _ in range(10):
        angles = rng.uniform([-math.pi, -1.3, -math.pi], [math.pi, 1.3, math.pi])
        rates = rng.uniform(-3.0, 3.0, 3)
        r_dot = (rotation_nwu_from_flu(*(angles + h * rates)) - rotation_nwu_from_flu(*(angles - h * rates))) / (2 * h)
        omega = rotation_nwu_from_flu(*angles).T @ r_dot
        pqr_flu = np.array([omega[2, 1], omega[0, 2], omega[1, 0]])
        np.testing.assert_allclose(body_rates_frd(*angles, *rates), T @ pqr_flu, atol=1e-8)


@FAST
@given(angle, tilt, angle, rate, rate, rate)
def test_body_rate_round_trips(phi, theta, psi, dphi, dtheta, dpsi):
    back = euler_rates_from_body_frd(phi, theta, psi, *body_rates_frd(phi, theta, psi, dphi, dtheta, dpsi))
    np.testing.assert_allclose(back, (dphi, dtheta, dpsi), atol=1e-10)
    pqr = (dphi, dtheta, dpsi)  # read as FRD body rates this time
    again = body_rates_frd(phi, theta, psi, *euler_rates_from_body_frd(phi, theta, psi, *pqr))
    np.testing.assert_allclose(again, pqr, atol=1e-10)


# ------------------------------------------------------------------------ specific force


@pytest.mark.parametrize("psi", [0.0, 1.0, -3.0])
def test_specific_force_at_rest_level_and_in_free_fall(psi):
    assert specific_force_frd(0.0, 0.0, psi, 0.0, 0.0, 0.0, G) == pytest.approx((0.0, 0.0, -G), abs=1e-15)
    assert specific_force_frd(0.3, -0.2, psi, 0.0, 0.0, -G, G) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)


def test_specific_force_tilted():
    theta = 0.25
    # hovering at constant height tilted nose down: thrust g / cos(theta) and a = (g tan(theta), 0, 0) north
    f = specific_force_frd(0.0, theta, 0.0, G * math.tan(theta), 0.0, 0.0, G)
    assert f == pytest.approx((0.0, 0.0, -G / math.cos(theta)), abs=1e-12)
    # the same, heading west (psi = 90 deg): the vehicle accelerates west, +y in NWU
    f = specific_force_frd(0.0, theta, math.pi / 2.0, 0.0, G * math.tan(theta), 0.0, G)
    assert f == pytest.approx((0.0, 0.0, -G / math.cos(theta)), abs=1e-12)
    # held at rest tilted: the nose-down vehicle feels -g sin(theta) along its nose
    assert specific_force_frd(0.0, theta, 0.0, 0.0, 0.0, 0.0, G) == pytest.approx(
        (-G * math.sin(theta), 0.0, -G * math.cos(theta)), abs=1e-12
    )
    # and rolled right wing down (phi > 0): -g sin(phi) on FRD y
    phi = 0.4
    assert specific_force_frd(phi, 0.0, 0.0, 0.0, 0.0, 0.0, G) == pytest.approx(
        (0.0, -G * math.sin(phi), -G * math.cos(phi)), abs=1e-12
    )


def test_specific_force_of_the_plant_is_the_thrust():
    """Whatever the attitude, the accelerometer of the undisturbed eq-12 plant reads -U1/m on FRD z only."""
    plant = sim.jit.plain("sim.dynamics")
    veh = Vehicle()
    rng = np.random.default_rng(5)
    for _ in range(10):
        angles = rng.uniform([-1.0, -1.0, -math.pi], [1.0, 1.0, math.pi])
        w = veh.hover_omega_rad_s * rng.uniform(0.7, 1.3, 4)
        x = plant.initial_state(position_m=(0.0, 0.0, 5.0), attitude_rad=tuple(angles))
        der = plant.state_derivative(x, *w, veh.to_array(), NONE.to_array(), 0.0)
        u1 = veh.thrust_coeff_n_s2 * float(np.sum(w * w))
        f = specific_force_frd(*angles, der[7], der[9], der[11], veh.gravity_m_s2)
        assert f == pytest.approx((0.0, 0.0, -u1 / veh.mass_kg), abs=1e-12)
