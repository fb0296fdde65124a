"""The one place where the inside frames meet MAVLink's: positions, attitudes, rates, forces, geodesy.

Inside (plant, controller, logs) there is one right-handed set of frames:

* world **north-west-up** (NWU): x north, y west, z up, gravity along -z;
* body **forward-left-up** (FLU);
* attitude: the Euler angles (phi, theta, psi) of the paper's eq 2, rotations about body
  x, y, z in ZYX order, ``R = Rz(psi) Ry(theta) Rx(phi)`` taking body FLU vectors to world
  NWU; their time derivatives (phi', theta', psi') are the angular state (assumption 5).
  Positive theta puts the nose down (and, by eq 6, accelerates the vehicle north); positive
  psi turns the nose counter-clockwise seen from above, from north towards west.

MAVLink speaks **north-east-down** (LOCAL_NED) and body **forward-right-down** (FRD), with
roll, pitch, yaw and the ATTITUDE_QUATERNION (w, x, y, z) describing the rotation body
FRD -> NED.

Why NED = (x, -y, -z): going from NWU to NED keeps north and flips the other two axes,
which is the rotation by pi about the north axis, ``T = diag(1, -1, -1)``. Flipping only
z would be a mirror, turning a right-handed frame into a left-handed one. The body frames
are related by the same rotation about the forward axis (FLU -> FRD: ``(x, -y, -z)``).
So the attitude matrix MAVLink wants is ``T R T``, and since conjugation by a rotation
about x leaves ``Rx(phi)`` alone and reverses ``Ry`` and ``Rz``,
``T Rz(psi) Ry(theta) Rx(phi) T = Rz(-psi) Ry(-theta) Rx(phi)``: the FRD Euler angles
are ``(roll, pitch, yaw) = (phi, -theta, -psi)``, in the same ZYX order. Vectors given in
the body frame (angular rates, specific force) change as ``(x, -y, -z)`` too.

Geodesy: as PX4 does it (``MapProjection``), so that local and global positions agree
with what PX4 tools compute: a local position (n, e, d) about a home point is mapped by
the azimuthal equidistant projection centred at home on a sphere of radius 6371 km. The
horizontal distance ``hypot(n, e)`` and the azimuth ``atan2(e, n)`` are those of the great
circle from home. On the WGS-84 ellipsoid this would differ by up to about 0.3 %
(east offsets at mid latitudes); GPS-grade agreement with PX4 matters more here than
geodesy. Altitude is flat-earth, as in PX4: ``alt = home_alt - d``. The projection is
undefined with home at a pole.

All functions are pure (math only) and take and return plain floats, SI units and
radians, except where a name says degrees. Those marked ``@jitable`` are called by the
compiled telemetry (:mod:`fcu.mavlink.statestreams`) too, compiled into it; from Python
they are the plain functions.
"""

from __future__ import annotations

import math

import numpy as np

from sim import dynamics
from sim.jit import jitable

#: ``angle`` (rad) wrapped into (-pi, pi]: the kernel's one definition, run here as the
#: plain Python it is written in (the same arithmetic, as fast from Python as the compiled
#: form, about 0.5 us a call; a ground-station process then never loads the compiled one,
#: which took tens of ms at its first call, in the middle of whatever it was doing)
wrap_pi = jitable(getattr(dynamics.wrap_pi, "py_func", dynamics.wrap_pi))  # (numba's jit off: the function itself)

__all__ = [
    "EARTH_RADIUS_M",
    "GeoFrame",
    "amsl_about",
    "attitude_frd",
    "body_rates_frd",
    "euler_from_quaternion_frd",
    "euler_rates_from_body_frd",
    "flipped_rows",
    "flu_euler_from_frd",
    "frd_euler_from_flu",
    "global_from_local_ned",
    "heading_ned_deg",
    "local_ned_about",
    "local_ned_from_global",
    "ned_from_nwu",
    "nwu_from_body_ned",
    "nwu_from_ned",
    "quaternion_frd",
    "rotation_nwu_from_flu",
    "specific_force_frd",
    "wrap_pi",
    "yaw_flu_from_ned",
]

#: The earth's radius (m) of PX4's projection (CONSTANTS_RADIUS_OF_EARTH).
EARTH_RADIUS_M = 6371000.0


# ---------------------------------------------------------------- positions, velocities


@jitable
def ned_from_nwu(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A world NWU vector (position m, velocity m/s, ...) in NED: ``(x, -y, -z)``."""
    return float(x), -float(y), -float(z)


def nwu_from_ned(n: float, e: float, d: float) -> tuple[float, float, float]:
    """A NED vector in world NWU: ``(n, -e, -d)``."""
    return float(n), -float(e), -float(d)


def flipped_rows(a: np.ndarray) -> np.ndarray:
    """Many vectors at once, one per row of ``a`` (..., 3): ``(x, -y, -z)``, the rotation by pi
    about north (or forward). It is its own inverse, so it takes NWU to NED and back, FLU to
    FRD and back, and inside Euler angles (or their rates) ``(phi, theta, psi)`` to MAVLink's
    ``(roll, pitch, yaw)`` and back, unwrapped."""
    return np.asarray(a, dtype=float) * _FLIP


_FLIP = np.array([1.0, -1.0, -1.0])


def nwu_from_body_ned(forward: float, right: float, down: float, psi: float) -> tuple[float, float, float]:
    """A vector in MAVLink's BODY_NED frames (forward, right, down of a level vehicle with
    heading ``psi``, inside yaw in rad) in world NWU."""
    c, s = math.cos(psi), math.sin(psi)
    return forward * c + right * s, forward * s - right * c, -float(down)


def yaw_flu_from_ned(yaw_ned: float) -> float:
    """An NED yaw (or yaw rate) as the inside psi (or psi'): the sign flips (z down vs up)."""
    return -float(yaw_ned)


# ---------------------------------------------------------------- attitude


@jitable
def frd_euler_from_flu(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Inside Euler angles (rad) to MAVLink (roll, pitch, yaw) rad: ``(phi, -theta, -psi)``, yaw in (-pi, pi]."""
    return float(phi), -float(theta), wrap_pi(-psi)


def flu_euler_from_frd(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """MAVLink (roll, pitch, yaw) rad to inside (phi, theta, psi) rad, psi in (-pi, pi]."""
    return float(roll), -float(pitch), wrap_pi(-yaw)


@jitable
def _rotation_rows(phi: float, theta: float, psi: float) -> tuple[tuple[float, float, float], ...]:
    """The paper's eq 2: ``R = Rz(psi) Ry(theta) Rx(phi)``, body FLU vectors to world NWU, as
    three rows of Python floats."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    return (
        (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        (-st, ct * sf, ct * cf),
    )


def rotation_nwu_from_flu(phi: float, theta: float, psi: float) -> np.ndarray:
    """The paper's eq 2: ``R = Rz(psi) Ry(theta) Rx(phi)``, body FLU vectors to world NWU (3x3)."""
    return np.array(_rotation_rows(phi, theta, psi))


@jitable
def quaternion_frd(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of ATTITUDE_QUATERNION from FRD Euler angles (rad).

    Hamilton convention, rotation body FRD -> NED, ``q = q_z(yaw) q_y(pitch) q_x(roll)``.
    """
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quaternion_frd(q) -> tuple[float, float, float]:
    """FRD (roll, pitch, yaw) rad of a quaternion (w, x, y, z) body FRD -> NED; yaw in (-pi, pi].

    ``q`` need not be normalised; pitch is in [-pi/2, pi/2], roll in [-pi, pi].
    """
    w, x, y, z = (float(c) for c in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, wrap_pi(yaw)


@jitable
def heading_ned_deg(psi: float) -> float:
    """Compass heading in degrees, [0, 360) (north 0, east 90), of the inside yaw ``psi`` (rad)."""
    heading = math.degrees(-psi) % 360.0
    return 0.0 if heading >= 360.0 else heading  # a tiny negative angle rounds up to 360


# ---------------------------------------------------------------- rates, forces


@jitable
def attitude_frd(
    phi: float, theta: float, psi: float, dphi: float, dtheta: float, dpsi: float
) -> tuple[float, float, float, float, float, float]:
    """MAVLink's ATTITUDE of the inside attitude and its rates: roll, pitch, yaw (rad, FRD to
    NED, yaw in (-pi, pi]) and the body rates p, q, r (rad/s, FRD)."""
    roll, pitch, yaw = frd_euler_from_flu(phi, theta, psi)
    p, q, r = body_rates_frd(phi, theta, psi, dphi, dtheta, dpsi)
    return roll, pitch, yaw, p, q, r


@jitable
def body_rates_frd(
    phi: float, theta: float, psi: float, dphi: float, dtheta: float, dpsi: float
) -> tuple[float, float, float]:
    """Body angular rates (p, q, r) rad/s in FRD from the inside Euler angles (rad) and their rates (rad/s).

    The paper's eq 4 gives the FLU body rates
    ``p = phi' - S_theta psi'``, ``q = C_phi theta' + C_theta S_phi psi'``,
    ``r = -S_phi theta' + C_phi C_theta psi'``; FRD is then ``(p, -q, -r)``.
    ``psi`` does not enter (it is taken for a uniform signature).
    """
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    p = dphi - st * dpsi
    q = cf * dtheta + ct * sf * dpsi
    r = -sf * dtheta + cf * ct * dpsi
    return p, -q, -r


def euler_rates_from_body_frd(
    phi: float, theta: float, psi: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """The inverse of :func:`body_rates_frd`: inside Euler-angle rates (rad/s) from FRD body rates (rad/s).

    Singular at ``cos(theta) = 0`` (gimbal lock).
    """
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    q_flu, r_flu = -q, -r
    dpsi = (sf * q_flu + cf * r_flu) / ct
    dtheta = cf * q_flu - sf * r_flu
    dphi = p + st * dpsi
    return dphi, dtheta, dpsi


@jitable
def specific_force_frd(
    phi: float, theta: float, psi: float, ax: float, ay: float, az: float, g: float
) -> tuple[float, float, float]:
    """Accelerometer reading (m/s^2, body FRD) for the world NWU acceleration (ax, ay, az) m/s^2.

    ``f = R^T (a - g_vec)`` with ``g_vec = (0, 0, -g)`` and R of eq 2, then FLU -> FRD.
    At rest and level this is ``(0, 0, -g)``; in free fall it is zero.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rotation_rows(phi, theta, psi)
    vz = az + g
    return (float(r00 * ax + r10 * ay + r20 * vz), -float(r01 * ax + r11 * ay + r21 * vz),
            -float(r02 * ax + r12 * ay + r22 * vz))


# ---------------------------------------------------------------- geodesy (PX4's sphere)


@jitable
def global_from_local_ned(
    n: float, e: float, d: float, home_lat_deg: float, home_lon_deg: float, home_alt_m: float
) -> tuple[float, float, float]:
    """Latitude (deg), longitude (deg, in (-180, 180]) and altitude (m) of the local NED point (n, e, d) m.

    PX4's reprojection: the point at great-circle distance ``hypot(n, e)`` and azimuth
    ``atan2(e, n)`` from home on a sphere of radius :data:`EARTH_RADIUS_M`; the altitude is
    ``home_alt_m - d``.
    """
    alt = home_alt_m - d
    x_rad, y_rad = n / EARTH_RADIUS_M, e / EARTH_RADIUS_M
    c = math.hypot(x_rad, y_rad)
    if c == 0.0:
        return float(home_lat_deg), float(home_lon_deg), alt
    lat0 = math.radians(home_lat_deg)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(min(1.0, max(-1.0, cos_c * sin_lat0 + x_rad * sin_c * cos_lat0 / c)))
    dlon = math.atan2(y_rad * sin_c, c * cos_lat0 * cos_c - x_rad * sin_lat0 * sin_c)
    lon = math.degrees(wrap_pi(math.radians(home_lon_deg) + dlon))
    return math.degrees(lat), lon, alt


def local_ned_from_global(
    lat_deg: float, lon_deg: float, alt_m: float, home_lat_deg: float, home_lon_deg: float, home_alt_m: float
) -> tuple[float, float, float]:
    """Local NED position (n, e, d) m of a point given by latitude, longitude (deg) and altitude (m).

    PX4's projection, the inverse of :func:`global_from_local_ned`: the great-circle
    distance ``c`` (rad) from home scales the tangent-plane direction by ``c / sin c``.
    """
    lat0, lat = math.radians(home_lat_deg), math.radians(lat_deg)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    sin_lat, cos_lat = math.sin(lat), math.cos(lat)
    dlon = wrap_pi(math.radians(lon_deg - home_lon_deg))
    cos_dlon = math.cos(dlon)
    north = cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_dlon
    east = cos_lat * math.sin(dlon)
    # the angle from its sine and cosine: acos alone loses half the digits near home
    c = math.atan2(math.hypot(north, east), sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_dlon)
    k = c / math.sin(c) if c != 0.0 else 1.0
    return k * north * EARTH_RADIUS_M, k * east * EARTH_RADIUS_M, home_alt_m - alt_m


@jitable
def local_ned_about(x: float, y: float, z: float, ox: float, oy: float, oz: float) -> tuple[float, float, float]:
    """LOCAL_NED (m) of the inside position (x, y, z) about the local frame's origin (ox, oy, oz),
    both world NWU."""
    return ned_from_nwu(x - ox, y - oy, z - oz)


@jitable
def amsl_about(z_m: float, origin_z_m: float, origin_alt_m: float) -> float:
    """The altitude AMSL (m) of the inside height ``z_m``, the local frame's origin at height
    ``origin_z_m`` and altitude ``origin_alt_m`` (flat earth, as the projection)."""
    return origin_alt_m + (z_m - origin_z_m)


class GeoFrame:
    """The local frame of one vehicle on the globe: the inside frame (world NWU, SI units)
    with its MAVLink LOCAL_NED origin at ``origin_nwu`` and that origin at ``origin_lla``
    (latitude deg, longitude deg, altitude m AMSL). Everything that turns a global
    position into an inside one, or back, goes through one of these."""

    def __init__(self, origin_lla: tuple[float, float, float], origin_nwu: tuple[float, float, float],
                 ground_z_m: float | None = None) -> None:
        self.origin_lla = origin_lla
        self.origin_nwu = origin_nwu
        #: the height (inside frame) of the ground, flat everywhere: what terrain altitudes count from
        self.ground_z_m = origin_nwu[2] if ground_z_m is None else ground_z_m

    def ned(self, nwu: tuple[float, float, float]) -> tuple[float, float, float]:
        """LOCAL_NED of an inside position."""
        o = self.origin_nwu
        return local_ned_about(nwu[0], nwu[1], nwu[2], o[0], o[1], o[2])

    def nwu(self, ned: tuple[float, float, float]) -> tuple[float, float, float]:
        """The inside position of a LOCAL_NED one."""
        o = self.origin_nwu
        x, y, z = nwu_from_ned(*ned)
        return (x + o[0], y + o[1], z + o[2])

    def lla(self, nwu: tuple[float, float, float]) -> tuple[float, float, float]:
        """Latitude (deg), longitude (deg) and altitude (m AMSL) of an inside position."""
        return global_from_local_ned(*self.ned(nwu), *self.origin_lla)

    def nwu_from_lla(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """The inside position of a global one."""
        return self.nwu(local_ned_from_global(lat_deg, lon_deg, alt_amsl_m, *self.origin_lla))

    def z_from_amsl(self, alt_amsl_m: float) -> float:
        """The inside height of an altitude AMSL (flat earth, as the projection)."""
        return self.origin_nwu[2] + (alt_amsl_m - self.origin_lla[2])

    def amsl_from_z(self, z_m: float) -> float:
        return amsl_about(z_m, self.origin_nwu[2], self.origin_lla[2])
