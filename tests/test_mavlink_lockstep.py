"""MAVLink behaviour in lock-step (real sockets, simulated time driven by the test)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from fcu.commander import Landed
from fcu.modes import Flavor, Mode
from fcu.sitl import SimVehicle

from .lockstep import M, Rig

POS_YAW = 0b1000_1111_1000  # use x, y, z, yaw
VEL_YAW = 0b1000_1100_0111  # use vx, vy, vz, yaw


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def _offboard(rig, send, seconds, check=None):
    """Stream a setpoint at 20 Hz (simulated) for ``seconds``, offboard engaged after 0.2 s."""
    engaged = False
    for k in range(int(seconds / 0.05)):
        send()
        rig.step(0.05)
        if k == 4 and not engaged:
            ack = rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            engaged = True
        if check is not None:
            check()


def test_body_ned_forward_setpoint_at_heading_90_moves_east(rig):
    rig.take_off()
    gcs = rig.gcs
    # turn to heading 90 deg (east) first
    _offboard(rig, lambda: gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW, 0, 0, -2.5, 0, 0, 0, 0, 0, 0, math.radians(90), 0), 6.0)
    start = rig.vehicle.position_m
    # fly forward in the body frame at 1 m/s for 3 s
    _offboard(rig, lambda: gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, M.MAV_FRAME_BODY_NED, VEL_YAW, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, math.radians(90), 0), 3.0)
    end = rig.vehicle.position_m
    moved_north = end[0] - start[0]
    moved_west = end[1] - start[1]
    assert moved_west < -2.0  # east is -y in north-west-up
    assert abs(moved_north) < 0.2
    local = gcs.last("LOCAL_POSITION_NED")
    assert local.y > 2.0  # NED: east positive


@pytest.mark.parametrize("yaw_deg", [90.0, 180.0, -170.0])
def test_yaw_commands_take_the_short_way_and_hold_position(rig, yaw_deg):
    rig.take_off()
    gcs = rig.gcs
    if yaw_deg == -170.0:  # start from 170 deg: -170 is a 20 deg turn through 180
        _offboard(rig, lambda: gcs.mav.set_position_target_local_ned_send(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW, 0, 0, -2.5, 0, 0, 0, 0, 0, 0, math.radians(170), 0), 8.0)
    start_psi = rig.vehicle.attitude_rad[2]
    worst = [0.0]
    psis = []

    def check():
        x, y, z = rig.vehicle.position_m
        worst[0] = max(worst[0], math.sqrt(x * x + y * y + (z - 2.5) ** 2))
        psis.append(rig.vehicle.attitude_rad[2])

    _offboard(rig, lambda: gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW, 0, 0, -2.5, 0, 0, 0, 0, 0, 0, math.radians(yaw_deg), 0), 8.0,
        check)
    turned = np.degrees(np.array(psis) - start_psi)
    expected = {90.0: -90.0, 180.0: -180.0, -170.0: -20.0}[yaw_deg]  # NED yaw is -psi
    # monotonic the short way (or +-180 for 180 deg), no excursion the other way
    if yaw_deg == 180.0:
        assert abs(abs(turned[-1]) - 180.0) < 1.0
    else:
        assert turned[-1] == pytest.approx(expected, abs=1.0)
        assert np.all(np.sign(turned[np.abs(turned) > 1.0]) == np.sign(expected))
    assert worst[0] < 0.3
    att = rig.gcs.last("ATTITUDE")
    assert math.degrees(att.yaw) == pytest.approx(yaw_deg, abs=1.5) or abs(abs(math.degrees(att.yaw)) - 180) < 1.5


def test_landed_states_and_auto_disarm(rig):
    states = []

    def record():
        ext = rig.gcs.take("EXTENDED_SYS_STATE")
        for e in ext:
            if not states or states[-1] != e.landed_state:
                states.append(e.landed_state)

    rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    for _ in range(200):
        rig.step(0.05)
        record()
    rig.command(M.MAV_CMD_NAV_LAND)
    assert rig.until(lambda: (record(), not rig.vehicle.commander.armed)[1], 30)
    for _ in range(20):
        rig.step(0.05)
        record()
    assert states == [Landed.ON_GROUND, Landed.TAKEOFF, Landed.IN_AIR, Landed.LANDING, Landed.ON_GROUND]
    assert rig.vehicle.position_m[2] == 0.0


def test_armed_on_the_ground_without_takeoff_disarms_after_com_disarm_prflt(rig):
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.vehicle.commander.armed
    t_armed = rig.vehicle.t_s
    assert rig.until(lambda: not rig.vehicle.commander.armed, 15)
    assert rig.vehicle.t_s - t_armed == pytest.approx(10.0, abs=0.1)
    assert any("no takeoff" in t for t in rig.gcs.texts())


def test_takeoff_altitude_is_amsl_in_px4_and_relative_in_ardupilot():
    for flavor, param7, want in ((Flavor.PX4, 488.0 + 4.0, 4.0), (Flavor.ARDUPILOT, 3.0, 3.0)):
        rig = Rig(flavor)
        try:
            rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, param7)
            rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            end_mode = Mode.HOLD if flavor is Flavor.PX4 else Mode.OFFBOARD  # ArduCopter: GUIDED
            assert rig.until(lambda r=rig, m=end_mode: r.vehicle.commander.mode is m and r.vehicle.t_s > 1.0, 30)
            assert rig.vehicle.position_m[2] == pytest.approx(want, abs=0.1)
        finally:
            rig.close()


def test_ardupilot_flavor_modes_and_parameter_encoding():
    rig = Rig(Flavor.ARDUPILOT)
    try:
        hb = rig.gcs.last("HEARTBEAT")
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 5  # LOITER
        rig.take_off()
        for number, mode in ((4, Mode.OFFBOARD), (5, Mode.HOLD), (6, Mode.RTL), (9, Mode.LAND)):
            rig.gcs.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
            rig.step(0.05)
            assert rig.vehicle.commander.mode is mode, number
            assert rig.gcs.last("HEARTBEAT").custom_mode == number
            if number == 4:  # GUIDED without setpoints holds; a setpoint then flies, no loss failsafe
                rig.step(3.0)
                assert rig.vehicle.commander.mode is Mode.OFFBOARD
                assert rig.vehicle.position_m[2] == pytest.approx(2.5, abs=0.1)
                rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW,
                                                               2.0, 0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
                assert rig.until(lambda: abs(rig.vehicle.position_m[0] - 2.0) < 0.05, 10)
                assert rig.vehicle.commander.mode is Mode.OFFBOARD
        rig.gcs.mav.param_request_read_send(1, 1, b"CF_ENABLE", -1)
        rig.step(0.05)
        pv = [m for m in rig.gcs.take("PARAM_VALUE") if m.param_id == "CF_ENABLE"][-1]
        assert pv.param_type == M.MAV_PARAM_TYPE_INT32 and pv.param_value == 1.0  # C cast
    finally:
        rig.close()


def test_set_message_interval_changes_a_stream(rig):
    def count(kind, seconds):
        rig.gcs.take(kind)
        rig.step(seconds)
        return len(rig.gcs.take(kind))

    base = count("LOCAL_POSITION_NED", 2.0)
    assert base == pytest.approx(60, abs=2)  # 30 Hz on an onboard link
    ack = rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert count("LOCAL_POSITION_NED", 2.0) == pytest.approx(20, abs=1)
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1)
    assert count("LOCAL_POSITION_NED", 1.0) == 0
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0)
    assert count("LOCAL_POSITION_NED", 1.0) == pytest.approx(30, abs=1)


def test_reposition_and_return_to_launch(rig):
    rig.take_off()
    here = rig.server.ctx.lla(rig.vehicle.position_m)
    north_5m = here[0] + 5.0 / 111_320.0
    rig.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, math.nan,
                                 int(north_5m * 1e7), int(here[1] * 1e7), math.nan)
    rig.step(0.05)
    ack = [a for a in rig.gcs.take("COMMAND_ACK") if a.command == M.MAV_CMD_DO_REPOSITION][-1]
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert rig.until(lambda: abs(rig.vehicle.position_m[0] - 5.0) < 0.05, 20)
    rig.vehicle.set_param("RTL_RETURN_ALT", 4.0)
    ack = rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    top = [0.0]
    assert rig.until(lambda: (top.__setitem__(0, max(top[0], rig.vehicle.position_m[2])),
                              not rig.vehicle.commander.armed)[1], 60)
    x, y, z = rig.vehicle.position_m
    assert abs(x) < 0.1 and abs(y) < 0.1 and z == 0.0
    assert top[0] == pytest.approx(4.0, abs=0.15)


def test_two_instances_fly_without_cross_talk():
    a = Rig(system_id=1)
    b = Rig(system_id=2)
    try:
        # a command to system 2 sent on system 1's link is ignored there
        ack = a.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2)
        assert ack is None and not a.vehicle.commander.armed
        b.take_off()
        assert b.vehicle.position_m[2] == pytest.approx(2.5, abs=0.1)
        a.step(1.0)
        assert a.vehicle.position_m[2] == 0.0 and not a.vehicle.commander.armed
        assert b.gcs.last("HEARTBEAT").get_srcSystem() == 2
    finally:
        a.close()
        b.close()


def test_serial_link_through_a_pseudo_terminal():
    import tty

    from fcu.mavlink.links import SerialLink
    from fcu.mavlink.server import MavlinkServer
    from fcu.mavlink.telemetry import RATES_NORMAL

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    link = SerialLink(os.ttyname(slave), 57600, 1, 1)
    server = MavlinkServer(SimVehicle(), [(link, RATES_NORMAL)])
    client = M.MAVLink(None, srcSystem=255, srcComponent=190)
    client.robust_parsing = True
    try:
        server.step(1.5)
        os.set_blocking(master, False)
        data = b""
        try:
            while True:
                chunk = os.read(master, 65536)
                if not chunk:
                    break
                data += chunk
        except BlockingIOError:
            pass
        msgs = [m for m in client.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        assert any(m.get_type() == "HEARTBEAT" for m in msgs)
        # a command down the serial line
        cmd = client.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        os.write(master, cmd.pack(client))
        server.step(0.05)
        assert server.vehicle.commander.armed
    finally:
        server.close()
        os.close(master)
        os.close(slave)


def test_params_file_and_its_refusals(tmp_path):
    from fcu.params import load_params_file
    from sim.vehicle import ConfigError

    good = tmp_path / "good.params"
    good.write_text("# saved by a ground station\nMPC_XY_CRUISE 3.5\n1\t1\tMIS_TAKEOFF_ALT\t4.0\t9\n")
    params = load_params_file(str(good))
    assert params["MPC_XY_CRUISE"] == 3.5 and params["MIS_TAKEOFF_ALT"] == 4.0
    rig = Rig(vehicle=SimVehicle(params=params))
    try:
        rig.take_off()
        assert rig.vehicle.position_m[2] == pytest.approx(4.0, abs=0.1)
        assert rig.vehicle.params["MIX_W_MAX"] == pytest.approx(rig.vehicle.vehicle.omega_max_rad_s, rel=1e-6)
    finally:
        rig.close()
    for text, needle in (("MPC_XY_CRUISE 300\n", "outside its range"), ("NOPE 1\n", ":1: unknown parameter"),
                         ("MPC_XY_CRUISE fast\n", "not a number"), ("a b c\n", "expected")):
        bad = tmp_path / "bad.params"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=needle):
            load_params_file(str(bad))


def test_offboard_needs_a_stream_but_not_two_setpoints_before_the_first_second(rig):
    from fcu.commander import Setpoint

    cmd = rig.vehicle.commander
    rig.take_off()
    assert not cmd.set_mode(Mode.OFFBOARD).accepted  # nothing streamed
    cmd.offboard_setpoint(Setpoint(position_m=(0.0, 0.0, 2.5), yaw_rad=0.0))
    rig.step(0.6)
    assert not cmd.set_mode(Mode.OFFBOARD).accepted  # one setpoint, 0.6 s ago: not a stream
    rig.step(1.0)
    cmd.offboard_setpoint(Setpoint(position_m=(0.0, 0.0, 2.5), yaw_rad=0.0))
    rig.step(0.05)
    assert cmd.set_mode(Mode.OFFBOARD).accepted  # a stream that just began (MAVSDK's set, then start)


def test_heartbeat_floor_while_the_simulation_is_paused(rig):
    import time

    rig.server.keep_alive()
    rig.gcs.take("HEARTBEAT")
    t_sim = rig.vehicle.t_s
    time.sleep(2.6)  # paused: nobody calls step()
    beats = rig.gcs.take("HEARTBEAT")
    assert rig.vehicle.t_s == t_sim
    assert 2 <= len(beats) <= 3


def test_timesync_ping_and_long_statustext_chunks(rig):
    gcs = rig.gcs
    gcs.mav.timesync_send(0, 123456789)
    gcs.mav.ping_send(42, 7, 0, 0)
    rig.step(0.05)
    ts = [m for m in gcs.take("TIMESYNC") if m.ts1 == 123456789]
    assert ts and ts[-1].tc1 == pytest.approx(rig.vehicle.t_s * 1e9, abs=0.2e9)
    ping = gcs.take("PING")
    assert ping and ping[-1].seq == 7 and ping[-1].target_system == 255 and ping[-1].target_component == 190
    text = "x" * 50 + "y" * 50 + "z" * 7
    rig.server.statustext(M.MAV_SEVERITY_INFO, text)
    rig.step(0.02)
    chunks = [m for m in gcs.take("STATUSTEXT") if m.id != 0]
    assert [c.chunk_seq for c in chunks] == [0, 1, 2]
    assert len({c.id for c in chunks}) == 1
    assert "".join(c.text for c in chunks) == text


def test_home_is_known_before_arming_and_reset_at_arming(rig):
    first = rig.gcs.last("HOME_POSITION") or (rig.step(2.1), rig.gcs.last("HOME_POSITION"))[1]
    assert first is not None and first.x == pytest.approx(0.0, abs=1e-6)
    rig.take_off()
    rig.command(M.MAV_CMD_NAV_LAND)
    assert rig.until(lambda: not rig.vehicle.commander.armed, 30)
    # move on the ground by hand (as if carried) and arm again: home moves there
    rig.vehicle.x[6] += 3.0  # 3 m north
    rig.step(0.1)
    rig.gcs.take("HOME_POSITION")
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    rig.step(0.05)
    home = rig.gcs.last("HOME_POSITION")
    assert home is not None and home.x == pytest.approx(3.0, abs=1e-6)  # sent at once on change


def test_request_data_stream_in_the_ardupilot_flavor():
    rig = Rig(Flavor.ARDUPILOT)
    try:
        rig.gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 2, 1)  # ATTITUDE at 2 Hz
        rig.step(0.05)
        rig.gcs.take("ATTITUDE")
        rig.step(2.0)
        assert len(rig.gcs.take("ATTITUDE")) == pytest.approx(4, abs=1)
        rig.gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 2, 0)  # stop
        rig.step(0.05)
        rig.gcs.take("ATTITUDE")
        rig.step(1.0)
        assert rig.gcs.take("ATTITUDE") == []
    finally:
        rig.close()


def test_a_velocity_setpoint_pulls_the_reference_on_a_leash(rig):
    """Velocity-only setpoints integrate from where the vehicle is; against a strong wind
    the reference is held within MPC_XY_ERR_MAX of the vehicle instead of running away."""
    from sim.disturbance import Disturbance

    rig.take_off()
    gcs = rig.gcs
    vel_only = 0b1100_1100_0111  # use vx, vy, vz; ignore position, acceleration, yaw, yaw rate
    rig.vehicle.dp[:] = Disturbance(kind="wind", wind_m_s=(-3.0, 0.0, 0.0), drag_per_s=2.0).to_array()
    rig.vehicle.set_param("SAF_TILT_MAX", 0.2)  # a weak vehicle: it cannot lean into this wind
    _offboard(rig, lambda: gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, vel_only, 0, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0), 8.0)
    x = rig.vehicle.position_m[0]
    ref_x = rig.vehicle.ref[0]
    assert ref_x - x <= rig.vehicle.params["MPC_XY_ERR_MAX"] + 0.1  # (clamped every 10 ms)
    assert ref_x - x > 1.5  # the leash is what holds it


def test_global_int_setpoint_with_velocity_feed_forward(rig):
    rig.take_off()
    rig.vehicle.set_param("SHP_ENABLE", 0)
    gcs = rig.gcs
    here = rig.server.ctx.lla(rig.vehicle.position_m)
    mask = 0b1100_0000_0000 | 0b1_1100_0000  # position and velocity; no acceleration, yaw or yaw rate

    def send(dlat_m, vn):
        gcs.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
                                                    int((here[0] + dlat_m / 111_320.0) * 1e7), int(here[1] * 1e7),
                                                    2.5, vn, 0, 0, 0, 0, 0, 0, 0)

    for _ in range(6):
        send(0.0, 0.0)
        rig.step(0.05)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0).result == 0
    send(1.0, 0.5)  # 1 m north, moving north at 0.5 m/s
    rig.step(0.02)
    x0 = rig.vehicle.ref[0]
    rig.step(0.2)
    assert rig.vehicle.ref[0] - x0 == pytest.approx(0.1, abs=1e-6)  # the feed-forward moved it on
    assert rig.vehicle.ref[3] == pytest.approx(0.5, abs=1e-6)
    gcs.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_INT, 0b1101_1111_1000,
                                                2_000_000_000, 0, 2.5, 0, 0, 0, 0, 0, 0, 0, 0)
    rig.step(0.05)
    assert "out of range" in "".join(gcs.texts())  # (a long text comes in 50-character chunks)
