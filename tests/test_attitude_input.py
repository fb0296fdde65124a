"""Attitude and body-rate setpoints (SET_ATTITUDE_TARGET) in lock-step over real UDP with
pymavlink's codec: the attitude stage flies the commanded roll, pitch and yaw, the rates
are integrated into the attitude flown, the thrust is read as each autopilot reads it, bad
input is refused with the field named (the ArduPilot flavor holds), ATTITUDE_TARGET says
what is tracked, and the offboard-loss failsafe applies."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.generator.mavcrc import x25crc

from fcu import frames
from fcu.vehicle.modes import Flavor, Mode

from .lockstep import M, Rig

OFFBOARD = 6
GUIDED = 4
IGN_RATES = 0b0000_0111
IGN_ATTITUDE = 0b1000_0000
IGN_THROTTLE = 0b0100_0000
THRUST_BODY_SET = 0b0010_0000
RATES = {"ATTITUDE_TARGET": 50.0}


def q_of(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0):
    return frames.quaternion_frd(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))


class Stream:
    """SET_ATTITUDE_TARGET at 50 Hz (simulated); what the vehicle did, every 20 ms."""

    def __init__(self, rig, flavor_mode=OFFBOARD):
        self.rig = rig
        self.mode = flavor_mode
        self.rows: list[tuple] = []  # t, x, y, z (NWU), roll, pitch, yaw (FRD, rad)

    def fly(self, seconds, mask, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust=0.5, engage=True,
            extra=b""):
        rig = self.rig
        for k in range(int(round(seconds / 0.02))):
            rig.gcs.mav.set_attitude_target_send(0, 1, 1, mask, q, *rates, thrust)
            rig.step(0.02)
            if engage and k == 4 and rig.vehicle.commander.mode is not Mode.OFFBOARD:
                ack = rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.mode, 0)
                assert ack.result == M.MAV_RESULT_ACCEPTED
            v = rig.vehicle
            self.rows.append((v.t_s, *v.position_m, *frames.frd_euler_from_flu(*v.attitude_rad)))
        return np.array(self.rows)


@pytest.fixture
def rig():
    r = Rig(rates=RATES)
    r.take_off(5.0 + 488.0)
    r.step(5.0)  # at rest at the takeoff height
    yield r
    r.close()


def test_attitude_with_hover_thrust_is_flown_and_tilts_the_vehicle_into_motion(rig):
    hover = rig.vehicle.params["MPC_THR_HOVER"]
    stream = Stream(rig)
    stream.fly(1.0, IGN_RATES, q_of(yaw_deg=0.0), thrust=hover)  # level, north: settle in offboard
    start = np.array(rig.vehicle.position_m)
    rows = stream.fly(3.0, IGN_RATES, q_of(roll_deg=8.0, yaw_deg=0.0), thrust=hover)
    late = rows[rows[:, 0] > rows[-1, 0] - 1.5]
    assert np.degrees(late[:, 4]).mean() == pytest.approx(8.0, abs=0.5)  # roll as commanded
    assert np.abs(np.degrees(late[:, 5])).max() < 0.5  # no pitch
    moved = np.array(rig.vehicle.position_m) - start
    # FRD roll right, nose north: the vehicle accelerates east (NWU -y), not north
    assert moved[1] < -1.0 and abs(moved[0]) < 0.3 * abs(moved[1])
    # pitch down (nose down) with a yaw of 90 deg (east): it flies east (NWU -y)
    stream.fly(4.0, IGN_RATES, q_of(yaw_deg=90.0), thrust=hover)  # (the yaw turns at MPC_YAWRAUTO_MAX)
    assert abs(frames.heading_ned_deg(rig.vehicle.attitude_rad[2]) - 90.0) < 3.0
    start = np.array(rig.vehicle.position_m)
    velocity_before = np.array(rig.vehicle.velocity_m_s)
    stream.fly(2.0, IGN_RATES, q_of(pitch_deg=-6.0, yaw_deg=90.0), thrust=hover)
    gained = np.array(rig.vehicle.velocity_m_s) - velocity_before
    assert gained[1] < -0.5 and abs(gained[0]) < 0.3 * abs(gained[1])
    # ATTITUDE_TARGET reports the attitude tracked and the thrust as sent
    target = rig.gcs.last("ATTITUDE_TARGET")
    _, pitch, yaw = frames.euler_from_quaternion_frd(target.q)
    assert math.degrees(pitch) == pytest.approx(-6.0, abs=0.5) and math.degrees(yaw) == pytest.approx(90.0, abs=1)
    assert target.thrust == pytest.approx(hover, abs=0.02)


def test_thrust_above_and_below_hover_climbs_and_sinks(rig):
    hover = rig.vehicle.params["MPC_THR_HOVER"]
    stream = Stream(rig)
    stream.fly(1.0, IGN_RATES, thrust=hover)
    z0 = rig.vehicle.position_m[2]
    stream.fly(1.0, IGN_RATES, thrust=hover)
    assert abs(rig.vehicle.position_m[2] - z0) < 0.15  # MPC_THR_HOVER hovers
    stream.fly(1.0, IGN_RATES, thrust=min(1.0, hover * 1.3))
    vz = rig.vehicle.velocity_m_s[2]
    assert vz > 1.5  # climbing: 0.3 g for about a second
    stream.fly(1.0, IGN_RATES, thrust=hover * 0.7)
    assert rig.vehicle.velocity_m_s[2] < vz - 2.0  # and slowing: -0.3 g
    # the thrust_body extension (FRD z, up negative) with its type_mask bit, as PX4 reads it
    vz = rig.vehicle.velocity_m_s[2]
    for _ in range(50):
        msg = M.MAVLink_set_attitude_target_message(0, 1, 1, IGN_RATES | THRUST_BODY_SET, q_of(), 0, 0, 0, 0.0)
        rig.send_raw(_with_thrust_body(rig, msg, (0.0, 0.0, -min(1.0, hover * 1.3))))
        rig.step(0.02)
    assert rig.vehicle.velocity_m_s[2] > vz + 1.0  # climbing again, by thrust_body (thrust itself is 0)


def _with_thrust_body(rig, msg, thrust_body):
    """``msg`` packed with its thrust_body extension (pymavlink's dialect lacks the field):
    the standard payload, the three floats after it, the frame's CRC over both."""
    base = msg.pack(rig.gcs.mav)
    body = bytes(base[10:10 + base[1]]).ljust(39, b"\0") + struct.pack("<fff", *thrust_body)
    frame = bytearray(b"\xfd" + bytes([len(body)]) + base[2:10] + body)
    crc = x25crc(bytes(frame[1:]))
    crc.accumulate(struct.pack("B", msg.crc_extra))
    return bytes(frame + struct.pack("<H", crc.crc))


def test_body_rates_are_integrated_into_the_attitude_flown(rig):
    stream = Stream(rig)
    hover = rig.vehicle.params["MPC_THR_HOVER"]
    stream.fly(1.0, IGN_ATTITUDE, rates=(0.0, 0.0, 0.0), thrust=hover)
    rows = stream.fly(3.0, IGN_ATTITUDE, rates=(0.0, 0.0, math.radians(30.0)), thrust=hover)  # 30 deg/s right
    late = rows[rows[:, 0] > rows[-1, 0] - 1.0]
    turned = math.degrees(math.remainder(late[-1, 6] - late[0, 6], 2 * math.pi))  # FRD yaw: right is positive
    assert turned / (late[-1, 0] - late[0, 0]) == pytest.approx(30.0, abs=1.5)
    assert np.abs(np.degrees(rows[:, 4])).max() < 1.0  # level while turning
    # a roll rate for 0.5 s, then none: the roll reached is held
    stream.fly(0.5, IGN_ATTITUDE, rates=(math.radians(10.0), 0.0, 0.0), thrust=hover)
    rows = stream.fly(1.5, IGN_ATTITUDE, rates=(0.0, 0.0, 0.0), thrust=hover)
    late = np.degrees(rows[rows[:, 0] > rows[-1, 0] - 1.0, 4])
    assert late.mean() == pytest.approx(5.0, abs=1.0) and late.max() - late.min() < 1.0


def test_bad_attitude_setpoints_are_refused_with_the_field_named(rig):
    stream = Stream(rig)
    hover = rig.vehicle.params["MPC_THR_HOVER"]
    stream.fly(1.0, IGN_RATES, thrust=hover)
    rig.gcs.texts()
    cases = [
        (IGN_RATES, (math.nan, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), hover, "q has a NaN"),
        (IGN_RATES, (0.9, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), hover, "q is not a unit quaternion"),
        (IGN_RATES, q_of(), (0.0, 0.0, 0.0), 1.5, "thrust 1.5 is outside 0..1"),
        (IGN_ATTITUDE, q_of(), (math.inf, 0.0, 0.0), hover, "body_roll_rate is NaN or infinite"),
    ]
    for mask, q, rates, thrust, needle in cases:
        rig.gcs.mav.set_attitude_target_send(0, 1, 1, mask, q, *rates, thrust)
        rig.step(0.02)
        assert needle in "".join(rig.gcs.texts()), needle
        assert np.isfinite(rig.vehicle.cs).all() and np.isfinite(rig.vehicle.rotor_speeds_rad_s).all()
    # none of them reached the controller: it still flies the last good setpoint, level
    rig.step(1.0)
    assert abs(math.degrees(rig.vehicle.attitude_rad[0])) < 0.5


def test_offboard_loss_applies_to_attitude_setpoints(rig):
    stream = Stream(rig)
    stream.fly(1.0, IGN_RATES, q_of(roll_deg=3.0), thrust=rig.vehicle.params["MPC_THR_HOVER"])
    assert rig.vehicle.commander.mode is Mode.OFFBOARD
    loss = rig.vehicle.params["COM_OF_LOSS_T"]
    t0 = rig.vehicle.t_s
    assert rig.until(lambda: rig.vehicle.commander.mode is not Mode.OFFBOARD, loss + 2.0)
    assert rig.vehicle.t_s - t0 == pytest.approx(loss, abs=0.2)
    # position control again: the vehicle levels and stops
    rig.step(6.0)
    assert abs(math.degrees(rig.vehicle.attitude_rad[0])) < 1.0 and math.hypot(*rig.vehicle.velocity_m_s) < 0.3


def test_ardupilot_guided_reads_thrust_as_a_climb_rate_and_holds_on_bad_input():
    rig = Rig(flavor=Flavor.ARDUPILOT, rates=RATES)
    try:
        rig.take_off(5.0)
        rig.step(5.0)
        stream = Stream(rig, GUIDED)
        stream.fly(2.0, IGN_RATES, thrust=0.5)  # 0.5: hold the height
        z0 = rig.vehicle.position_m[2]
        stream.fly(2.0, IGN_RATES, thrust=0.5)
        assert abs(rig.vehicle.position_m[2] - z0) < 0.1
        stream.fly(3.0, IGN_RATES, thrust=1.0)  # full climb: WPNAV_SPEED_UP (MPC_Z_VEL_MAX_UP)
        assert rig.vehicle.velocity_m_s[2] == pytest.approx(rig.vehicle.params["MPC_Z_VEL_MAX_UP"], abs=0.2)
        stream.fly(3.0, IGN_RATES, q_of(roll_deg=5.0), thrust=0.5)
        assert abs(rig.vehicle.velocity_m_s[2]) < 0.2 and math.degrees(rig.vehicle.attitude_rad[0]) > 4.0
        # GUID_OPTIONS bit 3: the thrust is a thrust
        rig.vehicle.set_param("GUID_OPTIONS", 8)
        stream.fly(1.5, IGN_RATES, thrust=min(1.0, rig.vehicle.params["MPC_THR_HOVER"] * 1.3))
        assert rig.vehicle.velocity_m_s[2] > 1.0
        rig.vehicle.set_param("GUID_OPTIONS", 0)
        stream.fly(3.0, IGN_RATES, thrust=0.5)
        # a partial rate mask and a non-unit quaternion: ArduCopter holds where it is
        rig.gcs.texts()
        rig.gcs.mav.set_attitude_target_send(0, 1, 1, IGN_ATTITUDE | 0b001, q_of(), 0.0, 0.1, 0.1, 0.5)
        rig.step(0.05)
        assert "holding" in "".join(rig.gcs.texts())
        held = rig.vehicle.position_m
        rig.step(4.0)
        assert math.dist(held, rig.vehicle.position_m) < 1.5 and math.hypot(*rig.vehicle.velocity_m_s) < 0.3
        rig.gcs.mav.set_attitude_target_send(0, 1, 1, IGN_RATES, (0.5, 0.0, 0.0, 0.0), 0, 0, 0, 0.5)
        rig.step(0.05)
        assert "not a unit quaternion" in "".join(rig.gcs.texts())
    finally:
        rig.close()
