"""The state streams compiled: one kernel call per slot packs all of them, one per link frames them.

ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and HIGHRES_IMU
are most of what a vehicle sends at PX4's API-link rates (ATTITUDE at 100 Hz, the others at
30-50 Hz), and each reads nothing but the plant's state, the estimate and the vehicle's
place on the globe. Built message by message in Python, each cost about 8 us in a flight:
the frame conversions, the packing, and above all the calls between. Here :func:`payloads`
works out every field of all five (:func:`fields`, the frames converted through the
``@jitable`` functions of :mod:`fcu.frames`, compiled in) and packs them as pymavlink
packs them (:func:`pack`, the layout read from pymavlink's classes by :func:`layout`) into
one buffer, which the builders of :mod:`fcu.mavlink.telemetry` cut into the five payloads.
For a link that does not sign, :func:`frame` makes the due ones into MAVLink 2 packets with
the link's next sequence numbers, as :func:`fcu.mavlink.wire.frame_with` frames any message
(the server sends them together: :meth:`fcu.mavlink.links.Link.send_frames`); a signing
link frames their payloads one by one through :mod:`fcu.mavlink.wire`.

Loaded through :func:`sim.jit.plain`, the same source runs as Python: the twin the
equality tests compare the compiled form with.
"""

from __future__ import annotations

import enum
import struct

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega

from sim import dynamics
from sim.jit import dependency, jit_for, jitable
from sim.state import N_S, N_X, X
from sim.vehicle import VP

from .. import frames
from ..control.closed_loop import DT_S

kernel = jit_for(globals())
dyn = dependency(globals(), dynamics)

#: the messages, in the order of their values and of their payloads in the buffer
NAMES = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HIGHRES_IMU")

#: the simulated magnetometer's reading (gauss, FRD, level and facing north) and temperature (degC)
MAG_GAUSS = (0.21, 0.0, 0.42)
TEMPERATURE_C = 25.0
#: HIGHRES_IMU's fields_updated: every field of it (bits 0-12)
_IMU_FIELDS = 0x1FFF


class G(enum.IntEnum):
    """The geometry the kernel reads besides the vehicle's arrays (world NWU, m; degrees)."""

    OX = 0  # the local frame's origin (MAVLink LOCAL_NED 0, 0, 0) in the inside frame
    OY = 1
    OZ = 2
    LAT = 3  # that origin on the globe: latitude, longitude (deg), altitude (m AMSL)
    LON = 4
    ALT = 5
    HOME_Z = 6  # the home's height (GLOBAL_POSITION_INT's relative altitude counts from it)


N_G = len(G)

# MAVLink 2's marker and header, read from pymavlink as fcu.mavlink.wire reads them (a kernel
# module does not import the edge's modules: editing those recompiles nothing; a test holds
# the two equal)
_STX_V2 = ardupilotmega.PROTOCOL_MARKER_V2
_HEADER_BYTES = ardupilotmega.HEADER_LEN_V2
#: the bytes of an unsigned MAVLink 2 packet besides its payload: the header and the CRC
PACKET_OVERHEAD = _HEADER_BYTES + 2

# where each message's values start in the values array (its constructor's fields in order,
# an array field one value per element); checked against pymavlink's classes below
_ATT, _AQ, _LPN, _GPI, _IMU, N_VALUES = 0, 7, 19, 26, 35, 51


@jitable
def time_boot_ms(t_s: float) -> int:
    """MAVLink's time_boot_ms of simulated time ``t_s`` (s): whole ms, wrapping at 2^32."""
    return int(t_s * 1000.0) & 0xFFFFFFFF


@jitable
def time_usec(t_s: float) -> int:
    """MAVLink's time_usec of simulated time ``t_s`` (s): whole microseconds."""
    return int(t_s * 1e6)


@jitable
def static_pressure_hpa(alt_amsl_m: float) -> float:
    """The standard atmosphere's static pressure (hPa) at ``alt_amsl_m``."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


@jitable
def imu(phi, theta, psi, dphi, dtheta, dpsi, vx, vy, vz, lx, ly, lz, g, alt_amsl_m):
    """What the IMU reads: the specific force (m/s^2, FRD: -g on z at rest) of the world NWU
    acceleration over the last tick (the velocity (vx, vy, vz) now, (lx, ly, lz) a tick
    before), the body rates (rad/s, FRD), and the static pressure (hPa) at the altitude, as
    ``(fx, fy, fz, p, q, r, pressure)``."""
    fx, fy, fz = frames.specific_force_frd(phi, theta, psi, (vx - lx) / DT_S, (vy - ly) / DT_S, (vz - lz) / DT_S, g)
    p, q, r = frames.body_rates_frd(phi, theta, psi, dphi, dtheta, dpsi)
    return fx, fy, fz, p, q, r, static_pressure_hpa(alt_amsl_m)


@jitable
def clip16(value: float) -> int:
    """``value`` rounded to the nearest integer (half to even, as Python's ``round``), within int16."""
    return max(-32768, min(32767, round(value)))


@jitable
def cdeg(value: float) -> int:
    """Degrees in MAVLink's 1e-7 degrees (``lat``, ``lon`` fields), rounded."""
    return round(value * 1e7)


@kernel
def fields(x, last_v, vp, work, t_s):
    """Every field of the five messages at simulated time ``t_s`` (s), from the plant state
    ``x`` (:class:`sim.state.X`), the velocity a tick ago ``last_v`` (world NWU), the vehicle
    array ``vp`` (gravity, the GPS fault) and ``work`` (:data:`N_WORK`): its first entries the
    geometry (:class:`G`), then the estimate (N_S: the truth, or with the GPS fault applied
    as :meth:`fcu.vehicle.simvehicle.SimVehicle.estimated_position_velocity` gives it), then
    the values (:data:`N_VALUES`, integers as exact floats)."""
    geo = work[:N_G]
    s = work[N_G : N_G + N_S]
    v = work[N_G + N_S :]
    boot_ms = float(time_boot_ms(t_s))
    usec = float(time_usec(t_s))
    phi, theta, psi = x[X.PHI], x[X.THETA], x[X.PSI]
    dphi, dtheta, dpsi = x[X.DPHI], x[X.DTHETA], x[X.DPSI]
    for i in range(N_S):
        s[i] = x[i]
    if vp[VP.GPS_FAULT] != 0.0:
        dyn.gps_fault(vp, s)
    roll, pitch, yaw, p, q, r = frames.attitude_frd(phi, theta, psi, dphi, dtheta, dpsi)
    # ATTITUDE
    v[_ATT] = boot_ms
    v[_ATT + 1], v[_ATT + 2], v[_ATT + 3] = roll, pitch, yaw
    v[_ATT + 4], v[_ATT + 5], v[_ATT + 6] = p, q, r
    # ATTITUDE_QUATERNION (no representation offset)
    w, qx, qy, qz = frames.quaternion_frd(roll, pitch, yaw)
    v[_AQ] = boot_ms
    v[_AQ + 1], v[_AQ + 2], v[_AQ + 3], v[_AQ + 4] = w, qx, qy, qz
    v[_AQ + 5], v[_AQ + 6], v[_AQ + 7] = p, q, r
    for i in range(4):
        v[_AQ + 8 + i] = 0.0
    # LOCAL_POSITION_NED: the estimate about the local frame's origin
    n, e, d = frames.local_ned_about(s[X.PX], s[X.PY], s[X.PZ], geo[G.OX], geo[G.OY], geo[G.OZ])
    vn, ve, vd = frames.ned_from_nwu(s[X.VX], s[X.VY], s[X.VZ])
    v[_LPN] = boot_ms
    v[_LPN + 1], v[_LPN + 2], v[_LPN + 3] = n, e, d
    v[_LPN + 4], v[_LPN + 5], v[_LPN + 6] = vn, ve, vd
    # GLOBAL_POSITION_INT: the estimate on the globe; the height above home and the heading true
    lat, lon, alt = frames.global_from_local_ned(n, e, d, geo[G.LAT], geo[G.LON], geo[G.ALT])
    v[_GPI] = boot_ms
    v[_GPI + 1] = float(cdeg(lat))
    v[_GPI + 2] = float(cdeg(lon))
    v[_GPI + 3] = float(round(alt * 1000))
    v[_GPI + 4] = float(round((x[X.PZ] - geo[G.HOME_Z]) * 1000))
    v[_GPI + 5], v[_GPI + 6], v[_GPI + 7] = float(clip16(vn * 100)), float(clip16(ve * 100)), float(clip16(vd * 100))
    v[_GPI + 8] = float(round(frames.heading_ned_deg(psi) * 100.0) % 36000)
    # HIGHRES_IMU: the true state's accelerometer and gyro, the barometer at its altitude
    alt_amsl = frames.amsl_about(x[X.PZ], geo[G.OZ], geo[G.ALT])
    fx, fy, fz, p, q, r, pressure = imu(phi, theta, psi, dphi, dtheta, dpsi, x[X.VX], x[X.VY], x[X.VZ],
                                        last_v[0], last_v[1], last_v[2], vp[VP.G], alt_amsl)
    v[_IMU] = usec
    v[_IMU + 1], v[_IMU + 2], v[_IMU + 3] = fx, fy, fz
    v[_IMU + 4], v[_IMU + 5], v[_IMU + 6] = p, q, r
    v[_IMU + 7], v[_IMU + 8], v[_IMU + 9] = MAG_GAUSS[0], MAG_GAUSS[1], MAG_GAUSS[2]
    v[_IMU + 10], v[_IMU + 11], v[_IMU + 12], v[_IMU + 13] = pressure, 0.0, alt_amsl, TEMPERATURE_C
    v[_IMU + 14], v[_IMU + 15] = _IMU_FIELDS, 0.0


@kernel
def pack(v, rows, out):
    """Each row of ``rows`` (value index, byte offset, size in bytes, 1 for a float) packs that
    value of ``v`` into ``out`` at that offset, little-endian, as ``struct`` packs it: a float
    as float32 or float64, an integer (an exact float) as its two's complement."""
    for j in range(rows.shape[0]):
        value = v[rows[j, 0]]
        at = rows[j, 1]
        size = rows[j, 2]
        if rows[j, 3]:
            if size == 4:
                out[at : at + 4].view(np.float32)[0] = value
            else:
                out[at : at + 8].view(np.float64)[0] = value
        else:
            iv = np.int64(value)
            for b in range(size):
                out[at + b] = (iv >> (8 * b)) & 0xFF


@kernel
def payloads(x, last_v, vp, work, t_s, out):
    """:func:`fields`, then :func:`pack`: the five payloads, untruncated, into ``out``
    (:data:`PAYLOAD_BYTES`)."""
    fields(x, last_v, vp, work, t_s)
    pack(work[N_G + N_S :], ROWS, out)


@kernel
def crc_mcrf4xx(data, start, end, crc):
    """MAVLink's CRC-16/MCRF4XX of ``data[start:end]``, continued from ``crc``."""
    for i in range(start, end):
        tmp = (int(data[i]) ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@kernel
def frame(payload, mask, seq, system, component, out):
    """The payloads (:func:`payloads`) of the messages in ``mask`` (bit k: ``NAMES[k]``) as
    unsigned MAVLink 2 packets into ``out``, in the order of NAMES, sequence numbers from
    ``seq``, as :func:`fcu.mavlink.wire.frame_with` frames them (trailing zeros cut, one byte
    kept); returns how many bytes."""
    at = 0
    for k in range(N_KINDS):
        if not (mask >> k) & 1:
            continue
        start = FRAMING[k, 0]
        n = FRAMING[k, 1] - start
        while n > 1 and payload[start + n - 1] == 0:
            n -= 1
        msgid = FRAMING[k, 2]
        out[at] = _STX_V2
        out[at + 1] = n
        out[at + 2] = 0
        out[at + 3] = 0
        out[at + 4] = seq & 0xFF
        out[at + 5] = system
        out[at + 6] = component
        out[at + 7] = msgid & 0xFF
        out[at + 8] = (msgid >> 8) & 0xFF
        out[at + 9] = msgid >> 16
        for i in range(n):
            out[at + _HEADER_BYTES + i] = payload[start + i]
        end = at + _HEADER_BYTES + n
        out[end] = FRAMING[k, 3]  # the CRC extra, where the CRC goes: the CRC takes it last
        crc = crc_mcrf4xx(out, at + 1, end + 1, 0xFFFF)
        out[end] = crc & 0xFF
        out[end + 1] = crc >> 8
        at = end + 2
        seq += 1
    return at


def layout(classes) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The packing rows of ``classes`` (pymavlink message classes, their values one after the
    other in their constructors' order) and each payload's span (start, end) in the buffer."""
    rows: list[tuple[int, int, int, int]] = []
    spans: list[tuple[int, int]] = []
    base = offset = 0
    for cls in classes:
        # each constructor field's first value (an array's elements one value each)
        first: dict[str, int] = {}
        i = base
        for name in cls.fieldnames:
            first[name] = i
            i += max(1, cls.array_lengths[cls.ordered_fieldnames.index(name)])
        start = offset
        for j, name in enumerate(cls.ordered_fieldnames):
            letter = chr(cls.native_format[j + 1])  # (native_format[0]: "<")
            if letter not in "fdBbHhIiQq":
                raise ValueError(f"{cls.msgname}.{name}: the packer takes numbers, not {letter!r}")
            size = struct.calcsize("<" + letter)
            for k in range(max(1, cls.array_lengths[j])):
                rows.append((first[name] + k, offset, size, int(letter in "fd")))
                offset += size
        if offset - start != cls.unpacker.size:
            raise ValueError(f"{cls.msgname}: the layout gives {offset - start} bytes, pymavlink {cls.unpacker.size}")
        spans.append((start, offset))
        base = i
    return np.array(rows, dtype=np.int64), spans


CLASSES = tuple(getattr(ardupilotmega, f"MAVLink_{name.lower()}_message") for name in NAMES)
N_KINDS = len(NAMES)
#: the rows :func:`pack` packs the values by, and each payload's (start, end) in the buffer
ROWS, SPANS = layout(CLASSES)
PAYLOAD_BYTES = SPANS[-1][1]
#: what :func:`frame` needs of each message: its payload's span, its id and its CRC extra
FRAMING = np.array([(a, b, c.id, c.crc_extra) for (a, b), c in zip(SPANS, CLASSES)], dtype=np.int64)
#: the most bytes :func:`frame` writes (every message, nothing cut)
FRAMES_BYTES = PAYLOAD_BYTES + PACKET_OVERHEAD * N_KINDS
N_WORK = N_G + N_S + N_VALUES
# the values :func:`fields` writes where pymavlink's constructors take them
_counts = [sum(max(1, n) for n in c.array_lengths) for c in CLASSES]
if [_ATT, _AQ, _LPN, _GPI, _IMU, N_VALUES] != [sum(_counts[:k]) for k in range(len(_counts) + 1)]:
    raise ImportError(f"statestreams: the values' layout does not match pymavlink's messages ({_counts})")


def warm_up() -> None:
    """Compile (or load from the kernel cache) the state streams' kernels on scratch arrays,
    so that a vehicle's first streams on the wall clock do not wait for them (a cold cache
    takes seconds)."""
    out = np.zeros(PAYLOAD_BYTES, dtype=np.uint8)
    payloads(np.zeros(N_X), np.zeros(3), np.zeros(len(VP)), np.zeros(N_WORK), 0.0, out)
    frame(out, (1 << N_KINDS) - 1, 0, 1, 1, np.zeros(FRAMES_BYTES, dtype=np.uint8))
