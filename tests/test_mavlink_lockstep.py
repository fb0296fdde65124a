"""MAVLink behaviour in lock-step (real sockets, simulated time driven by the test)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from fcu.vehicle.commander import Landed
from fcu.vehicle.modes import Flavor, Mode
from fcu.vehicle.simvehicle import SimVehicle
from sim.state import R, X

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
    """Two vehicles fly at once, side by side in one process, each to its own point; a
    command sent on one vehicle's link for the other system is ignored there."""
    a = Rig(system_id=1)
    b = Rig(system_id=2)
    rigs = (a, b)
    try:
        ack = a.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2)
        assert ack is None and not a.vehicle.commander.armed and a.link.stats.dropped_foreign >= 1
        # takeoff to 2 m (a) and 3.5 m (b) above home; then a goes 4 m north, b 3 m east
        for rig, alt in ((a, 2.0), (b, 3.5)):
            rig.gcs.mav.command_long_send(rig.system_id, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan,
                                          math.nan, math.nan, 488.0 + alt)
            rig.gcs.mav.command_long_send(rig.system_id, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)

        def both(seconds):
            for _ in range(int(round(seconds / 0.05))):
                for rig in rigs:
                    rig.step(0.05)

        both(0.1)
        assert a.vehicle.commander.armed and b.vehicle.commander.armed
        both(6.0)
        assert a.vehicle.position_m[2] == pytest.approx(2.0, abs=0.1)
        assert b.vehicle.position_m[2] == pytest.approx(3.5, abs=0.1)
        for rig, (dn, de) in ((a, (4.0, 0.0)), (b, (0.0, 3.0))):
            here = rig.server.ctx.lla(rig.vehicle.position_m)
            lat = int((here[0] + dn / 111_320.0) * 1e7)
            lon = int((here[1] + de / (111_320.0 * math.cos(math.radians(here[0])))) * 1e7)
            rig.gcs.mav.command_int_send(rig.system_id, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0,
                                         0, math.nan, lat, lon, math.nan)
        both(8.0)
        for rig, (n, e, alt) in ((a, (4.0, 0.0, 2.0)), (b, (0.0, 3.0, 3.5))):
            local = rig.gcs.last("LOCAL_POSITION_NED")
            assert (local.x, local.y, -local.z) == pytest.approx((n, e, alt), abs=0.1)
            acks = rig.gcs.take("COMMAND_ACK")
            assert [k.command for k in acks] == [M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_COMPONENT_ARM_DISARM,
                                                 M.MAV_CMD_DO_REPOSITION]
            assert all(k.result == M.MAV_RESULT_ACCEPTED for k in acks)
            rig.gcs.pump()
            assert {m.get_srcSystem() for m in rig.gcs.inbox} == {rig.system_id}  # nothing from the other one
            assert rig.link.stats.dropped_foreign == (1 if rig is a else 0)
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
    from fcu.serve import load_params_file
    from sim.errors import ConfigError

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
    for text, needle in (("MPC_XY_CRUISE 300\n", "outside its range"), ("NOPE 1\n", "line 1: unknown parameter"),
                         ("MPC_XY_CRUISE fast\n", "not a number"), ("a b c\n", "expected")):
        bad = tmp_path / "bad.params"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=needle):
            load_params_file(str(bad))


def test_offboard_needs_a_stream_but_not_two_setpoints_before_the_first_second(rig):
    from fcu.vehicle.commander import Setpoint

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
    arrivals = []
    end = time.monotonic() + 30.0
    while len(arrivals) < 3 and time.monotonic() < end:  # paused: nobody calls step()
        if rig.gcs.take("HEARTBEAT"):
            arrivals.append(time.monotonic())
        time.sleep(0.01)
    assert rig.vehicle.t_s == t_sim
    assert len(arrivals) == 3  # the floor keeps the link alive ...
    assert min(np.diff(arrivals)) > 0.9  # ... and never goes faster than 1 Hz (a load can only slow it)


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
    rig.vehicle.x[X.PX] += 3.0  # 3 m north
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
    ref_x = rig.vehicle.ref[R.X]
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
    x0 = rig.vehicle.ref[R.X]
    rig.step(0.2)
    assert rig.vehicle.ref[R.X] - x0 == pytest.approx(0.1, abs=1e-6)  # the feed-forward moved it on
    assert rig.vehicle.ref[R.VX] == pytest.approx(0.5, abs=1e-6)
    gcs.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_INT, 0b1101_1111_1000,
                                                2_000_000_000, 0, 2.5, 0, 0, 0, 0, 0, 0, 0, 0)
    rig.step(0.05)
    assert "out of range" in "".join(gcs.texts())  # (a long text comes in 50-character chunks)


# --- retries ----------------------------------------------------------------------------------------------------

def _said(rig) -> str:
    """Every STATUSTEXT since the last call, joined (long texts come in 50-character chunks)."""
    return "".join(rig.gcs.texts())


def _send_long(rig, command, *params, confirmation=0):
    p = list(params) + [0.0] * (7 - len(params))
    rig.gcs.mav.command_long_send(1, 1, command, confirmation, *p)
    rig.step(0.02)
    return [a for a in rig.gcs.take("COMMAND_ACK") if a.command == command]


def test_a_retried_command_with_nan_parameters_is_acknowledged_again_but_carried_out_once(rig):
    nan = math.nan
    _said(rig)
    first = _send_long(rig, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan, confirmation=0)
    retry = _send_long(rig, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan, confirmation=1)
    assert [a.result for a in first + retry] == [M.MAV_RESULT_ACCEPTED] * 2
    assert _said(rig).count("takeoff to 2.5 m at arming") == 1  # NaN != NaN: compared as bytes
    # a new command (confirmation 0 again), or one that differs, is carried out
    _send_long(rig, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan, confirmation=0)
    _send_long(rig, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, 488.0 + 3.0, confirmation=1)
    said = _said(rig)
    assert said.count("takeoff to 2.5 m at arming") == 1 and said.count("takeoff to 3.0 m at arming") == 1


def test_an_identical_command_int_within_half_a_second_counts_as_a_retry(rig):
    frame = M.MAV_FRAME_GLOBAL
    _said(rig)
    acks = [rig.command_int(M.MAV_CMD_NAV_TAKEOFF, frame, 0, 0, 0, math.nan) for _ in range(2)]
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED] * 2
    assert _said(rig).count("takeoff to 2.5 m at arming") == 1
    from fcu.mavlink.server import COMMAND_INT_RETRY_WINDOW_S

    rig.step(COMMAND_INT_RETRY_WINDOW_S + 0.05)  # later: a deliberate repeat, carried out
    assert rig.command_int(M.MAV_CMD_NAV_TAKEOFF, frame, 0, 0, 0, math.nan).result == M.MAV_RESULT_ACCEPTED
    assert rig.command_int(M.MAV_CMD_NAV_TAKEOFF, frame, 0, 0, 0, math.nan, z=488.0 + 3.0).result == 0
    said = _said(rig)
    assert said.count("takeoff to 2.5 m at arming") == 1 and said.count("takeoff to 3.0 m at arming") == 1


# --- DO_REPOSITION ---------------------------------------------------------------------------------------------

def test_reposition_yaw_is_in_radians_and_all_nan_pauses(rig):
    rig.take_off()
    ack = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.pi / 2)  # turn east in place
    assert ack.result == M.MAV_RESULT_ACCEPTED
    rig.step(4.0)
    assert rig.vehicle.attitude_rad[2] == pytest.approx(-math.pi / 2, abs=math.radians(1))  # east: -90 deg in NWU
    assert rig.gcs.last("GLOBAL_POSITION_INT").hdg == pytest.approx(9000, abs=100)
    assert math.degrees(rig.gcs.last("ATTITUDE").yaw) == pytest.approx(90.0, abs=1.0)
    x0, y0, _ = rig.vehicle.position_m
    assert math.hypot(x0, y0) < 0.1  # turned on the spot
    # fly 20 m north, then pause on the way: every field NaN brakes and holds where the vehicle stops
    here = rig.server.ctx.lla(rig.vehicle.position_m)
    north = int((here[0] + 20.0 / 111_320.0) * 1e7)
    assert rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan, x=north).result == 0
    assert rig.until(lambda: rig.vehicle.position_m[0] > 3.0, 10)
    ack = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert rig.vehicle.commander.mode is Mode.HOLD
    x_paused = rig.vehicle.position_m[0]
    rig.step(8.0)
    x, _, z = rig.vehicle.position_m
    # braked to a stop (from 4-5 m/s, still accelerating: about 9 m): neither flown back to where
    # the pause came nor on to the 20 m target
    assert x_paused + 3.0 < x < 15.0
    assert abs(rig.vehicle.velocity_m_s[0]) < 0.05 and z == pytest.approx(2.5, abs=0.1)
    rig.step(3.0)
    assert rig.vehicle.position_m[0] == pytest.approx(x, abs=0.05)  # and holds there


# --- bad packets are counted --------------------------------------------------------------------------------------

def test_truncated_wrong_crc_and_unknown_packets_are_counted(rig):
    import struct

    from pymavlink.generator.mavcrc import x25crc

    stats = rig.link.stats
    packet = rig.gcs.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        rig.gcs.mav)
    payload = b"\x01\x02\x03"
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, 0xCDE, 0x0A)  # id 0x0A0CDE: unknown
    unknown = header + payload + struct.pack("<H", x25crc(header[1:] + payload).crc)
    corrupt = bytearray(packet)
    corrupt[12] ^= 0xFF

    def after(data: bytes):
        before = (stats.bad, stats.unknown, stats.received)
        rig.send_raw(data)
        rig.step(0.02)
        return stats.bad - before[0], stats.unknown - before[1], stats.received - before[2]

    assert after(packet[:20]) == (1, 0, 0)  # truncated
    assert after(bytes(corrupt)) == (1, 0, 0)  # wrong CRC
    assert after(unknown) == (0, 1, 0)  # an id this dialect does not know
    # a good packet and the start of another in one datagram: one received, one bad
    good = rig.gcs.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0).pack(rig.gcs.mav)
    assert after(good + packet[:15]) == (1, 0, 1)
    assert not rig.vehicle.commander.armed  # nothing broken got through
    assert after(packet) == (0, 0, 1) and rig.vehicle.commander.armed  # the parser is clean for the next one


# --- geofence -------------------------------------------------------------------------------------------------

def test_geofence_refuses_takeoff_and_reposition_targets_outside_it(rig):
    rig.vehicle.set_param("GF_MAX_HOR_DIST", 5.0)
    rig.vehicle.set_param("GF_MAX_VER_DIST", 4.0)
    _said(rig)
    ack = rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 6.0)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "takeoff refused: 6.0 m is above the geofence (4 m above home)" in _said(rig)
    rig.take_off()  # 2.5 m: inside
    here = rig.server.ctx.lla(rig.vehicle.position_m)
    far = int((here[0] + 8.0 / 111_320.0) * 1e7)
    ack = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan, x=far)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "reposition refused: the target is outside the geofence (5 m from home)" in _said(rig)
    ack = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, -1, 0, 0, math.nan, z=5.0)
    assert ack.result == M.MAV_RESULT_DENIED and "above the geofence" in _said(rig)
    near = int((here[0] + 3.0 / 111_320.0) * 1e7)
    ack = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan, x=near)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert rig.until(lambda: abs(rig.vehicle.position_m[0] - 3.0) < 0.05, 10)


@pytest.mark.parametrize("axis", ["horizontal", "vertical"])
def test_flying_out_of_the_geofence_holds_at_the_boundary(rig, axis):
    """Velocity setpoints are not refused by the fence (they have no position); without breach
    prediction (GF_PREDICT 0) flying out of it switches to hold at the boundary, as PX4's
    GF_ACTION hold. (With prediction the vehicle stops before it: tests/test_geofence.py.)"""
    rig.take_off()
    rig.vehicle.set_param("GF_PREDICT", 0)
    gcs = rig.gcs
    vel_only = 0b1100_1100_0111
    if axis == "horizontal":
        rig.vehicle.set_param("GF_MAX_HOR_DIST", 5.0)
        velocity, limit, coord = (2.0, 0.0, 0.0), 5.0, 0
    else:
        rig.vehicle.set_param("GF_MAX_VER_DIST", 4.0)
        velocity, limit, coord = (0.0, 0.0, -1.0), 4.0, 2  # NED: up is -z
    _said(rig)
    worst = [0.0]

    def check():
        worst[0] = max(worst[0], rig.vehicle.position_m[coord])

    _offboard(rig, lambda: gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, vel_only, 0, 0, 0, *velocity, 0, 0, 0, 0, 0), 8.0, check)
    assert rig.vehicle.commander.mode is Mode.HOLD
    assert "geofence breached" in _said(rig)
    assert worst[0] < limit + 1.5  # the braking distance past the boundary (no breach prediction)
    rig.step(4.0)
    assert rig.vehicle.position_m[coord] == pytest.approx(limit, abs=0.01)
    assert rig.vehicle.commander.armed


def test_rtl_returns_below_the_vertical_geofence(rig):
    rig.take_off()
    rig.vehicle.set_param("GF_MAX_VER_DIST", 4.0)  # RTL_RETURN_ALT stays 60 m
    here = rig.server.ctx.lla(rig.vehicle.position_m)
    north = int((here[0] + 4.0 / 111_320.0) * 1e7)
    assert rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan, x=north).result == 0
    assert rig.until(lambda: abs(rig.vehicle.position_m[0] - 4.0) < 0.05, 10)
    assert rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    top = [0.0]
    assert rig.until(lambda: (top.__setitem__(0, max(top[0], rig.vehicle.position_m[2])),
                              not rig.vehicle.commander.armed)[1], 60)
    assert top[0] == pytest.approx(4.0, abs=0.15)
    assert math.hypot(*rig.vehicle.position_m[:2]) < 0.1


# --- setpoints ------------------------------------------------------------------------------------------------

def test_acceleration_only_setpoints_are_flown(rig):
    """Acceleration-only setpoints (PX4 accepts them) integrate into a velocity, from the
    velocity of the target flown before (0 in a hold); the vertical part (acceleration 0)
    holds the altitude."""
    rig.take_off()
    gcs = rig.gcs
    acc_only = 0b1000_0011_1111  # use afx, afy, afz and yaw
    accel = [1.0]

    def send():
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, acc_only, 0, 0, 0, 0, 0, 0,
                                                   accel[0], 0, 0, 0, 0)

    x0 = rig.vehicle.position_m[0]
    _offboard(rig, send, 2.2)  # offboard after 0.2 s, then 2 s at 1 m/s^2 north
    assert rig.vehicle.commander.mode is Mode.OFFBOARD
    assert rig.vehicle.velocity_m_s[0] == pytest.approx(2.0, abs=0.4)
    accel[0] = -1.0  # and 2 s of braking
    _offboard(rig, send, 2.0)
    accel[0] = 0.0
    _offboard(rig, send, 2.0)
    x, y, z = rig.vehicle.position_m
    assert x - x0 == pytest.approx(3.9, abs=0.4)  # 1.95 s of 1 m/s^2 (offboard from 0.25 s), 2 s of braking
    assert abs(rig.vehicle.velocity_m_s[0]) < 0.1 and abs(y) < 0.01 and z == pytest.approx(2.5, abs=0.01)


def test_global_int_nan_check_follows_the_type_mask(rig):
    rig.take_off()
    gcs = rig.gcs
    here = rig.server.ctx.lla(rig.vehicle.position_m)
    pos_only = 0b1101_1111_1000  # position (velocity, acceleration, yaw rate ignored), yaw
    pos_vel = 0b1101_1100_0000

    def send(mask, vx):
        gcs.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
                                                    int((here[0] + 1.0 / 111_320.0) * 1e7), int(here[1] * 1e7),
                                                    2.5, vx, 0, 0, 0, 0, 0, 0, 0)
        rig.step(0.05)

    _said(rig)
    send(pos_vel, math.nan)  # NaN in a used field: refused
    assert "NaN or infinite" in _said(rig) and rig.vehicle.commander._offboard is None
    for _ in range(5):
        send(pos_only, math.nan)  # NaN in an ignored field: fine
    assert "NaN" not in _said(rig)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0).result == 0
    for _ in range(60):
        send(pos_only, math.nan)
    assert rig.vehicle.position_m[0] == pytest.approx(1.0, abs=0.05)


def test_setpoints_in_an_unsupported_frame_or_with_infinity_are_refused(rig):
    gcs = rig.gcs
    _said(rig)
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_GLOBAL, POS_YAW, 1, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0)
    rig.step(0.05)
    assert "setpoint refused: frame 0 is not supported" in _said(rig)
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW, math.inf, 0, -2, 0, 0, 0,
                                               0, 0, 0, 0, 0)
    rig.step(0.05)
    assert "setpoint refused: NaN or infinite value in a used field" in _said(rig)
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_YAW, 0, 0, 0, -math.inf, 0, 0,
                                               0, 0, 0, 0, 0)
    rig.step(0.05)
    assert "infinite" in _said(rig)
    assert rig.vehicle.commander._offboard is None  # none of them reached the commander


# --- refusals and events say why -------------------------------------------------------------------------------

def test_set_message_interval_denied_says_why(rig):
    _said(rig)
    for args, needle in (((M.MAVLINK_MSG_ID_HEARTBEAT, 100_000), "HEARTBEAT is always sent at 1 Hz"),
                         ((M.MAVLINK_MSG_ID_ATTITUDE, -5), "-5 us"),
                         ((M.MAVLINK_MSG_ID_ATTITUDE, math.nan), "nan us is not finite")):
        ack = rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, *args)
        assert ack.result == M.MAV_RESULT_DENIED, args
        said = _said(rig)
        assert "message interval refused" in said and needle in said, (args, said)
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000).result == M.MAV_RESULT_UNSUPPORTED


def test_controller_failsafe_is_critical_in_the_heartbeat_and_said_once(rig):
    from fcu.control.controller import CS

    rig.take_off()
    assert rig.gcs.last("HEARTBEAT").system_status == M.MAV_STATE_ACTIVE
    _said(rig)
    rig.vehicle.cs[CS.FAILSAFE] = 1.0  # as the controller latches it after FS_HOLD_T of invalid samples
    rig.step(1.5)
    hb = rig.gcs.last("HEARTBEAT")
    assert hb.system_status == M.MAV_STATE_CRITICAL
    assert not rig.gcs.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_AHRS
    rig.step(1.0)
    assert _said(rig).count("failsafe: invalid sensor samples") == 1


def test_auto_disarm_after_landing_announces_the_switch_to_hold(rig):
    rig.take_off()
    rig.command(M.MAV_CMD_NAV_LAND)
    rig.gcs.texts()
    assert rig.until(lambda: not rig.vehicle.commander.armed, 30)
    rig.step(0.1)
    texts = rig.gcs.texts()
    assert "disarmed: landed" in texts and "mode: hold" in texts
    assert texts.index("mode: hold") > texts.index("disarmed: landed")
    assert px4_mode_of(rig.gcs.last("HEARTBEAT")) == (4, 3)  # AUTO.LOITER


def px4_mode_of(hb) -> tuple[int, int]:
    return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF


def test_the_land_detector_needs_low_thrust(rig):
    """Hovering still 3 cm above the ground is not landed: the commanded thrust is the weight."""
    from fcu.control.controller import CS

    rig.take_off()
    gcs = rig.gcs
    v = rig.vehicle

    def send():
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW, 0, 0, -0.03, 0, 0, 0,
                                                   0, 0, 0, 0, 0)

    _offboard(rig, send, 6.0)  # down to 3 cm, shaped
    v.set_param("SHP_ENABLE", 0)  # then the setpoint as the reference: at rest, not descending
    for _ in range(60):
        send()
        rig.step(0.05)
    assert v.position_m[2] == pytest.approx(0.03, abs=0.01) and math.hypot(*v.velocity_m_s) < 0.05
    assert not v.on_ground and v.commander.armed
    assert rig.gcs.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert v.cs[CS.U1] > v.params["LND_THR_FRAC"] * v.params["VEH_MASS"] * v.params["VEH_G"]
    # and a landing is still detected (ground contact, low thrust, low speed)
    assert rig.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    assert rig.until(lambda: v.on_ground, 5)
    assert rig.until(lambda: not v.commander.armed, 5)


# --- arming --------------------------------------------------------------------------------------------------

def test_force_disarm_in_the_air_then_arming_refused_while_not_landed(rig):
    from fcu.mavlink.server import FORCE_MAGIC

    rig.take_off()
    _said(rig)
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_DENIED
    assert "disarming refused: not landed" in _said(rig)
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_MAGIC).result == M.MAV_RESULT_ACCEPTED
    assert not rig.vehicle.commander.armed and "disarmed (forced)" in _said(rig)
    assert not rig.gcs.last("HEARTBEAT").base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    rig.step(0.2)
    assert rig.vehicle.velocity_m_s[2] < -1.0  # motors cut: it falls
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED
    assert "arming refused: not landed" in _said(rig)


def test_px4_prearm_refusals_say_why():
    from fcu.mavlink.server import FORCE_MAGIC

    rig = Rig()
    try:
        # RTL selected on the ground
        assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 5).result == 0
        _said(rig)
        assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED
        assert "arming refused in rtl mode" in _said(rig)
        # LAND: cut the motors while landing, then try to arm on the ground
        assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3).result == 0
        rig.take_off()
        rig.command(M.MAV_CMD_NAV_LAND)
        rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_MAGIC)
        rig.step(2.0)
        assert rig.vehicle.on_ground and rig.vehicle.commander.mode is Mode.LAND
        _said(rig)
        assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED
        assert "arming refused in land mode" in _said(rig)
        # offboard entered with a stream that then stopped
        assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3).result == 0
        for _ in range(5):
            rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW,
                                                           0, 0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
            rig.step(0.05)
        assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0).result == 0
        rig.step(1.5)
        _said(rig)
        assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED
        assert "arming refused: no offboard setpoints" in _said(rig)
        assert not rig.vehicle.commander.armed
    finally:
        rig.close()


def test_takeoff_when_flying_and_reposition_when_not_are_refused(rig):
    _said(rig)
    ack = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan, z=500.0)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "reposition refused: not flying" in _said(rig)
    rig.take_off()
    ack = rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "takeoff refused: already flying" in _said(rig)


# --- requests ------------------------------------------------------------------------------------------------

def test_requests_not_served_are_unsupported_and_home_comes_after_the_ack(rig):
    for msg_id in (397, 435):  # COMPONENT_METADATA, AVAILABLE_MODES
        assert rig.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id).result == M.MAV_RESULT_UNSUPPORTED
    rig.step(0.05)
    rig.gcs.pump()
    rig.gcs.inbox.clear()
    rig.gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HOME_POSITION,
                                  0, 0, 0, 0, 0, 0)
    rig.step(0.02)
    rig.gcs.pump()
    kinds = [m.get_type() for m in rig.gcs.inbox]
    ack = next(m for m in rig.gcs.inbox if m.get_type() == "COMMAND_ACK")
    assert ack.command == M.MAV_CMD_REQUEST_MESSAGE and ack.result == M.MAV_RESULT_ACCEPTED
    assert "HOME_POSITION" in kinds[kinds.index("COMMAND_ACK"):]
    home = next(m for m in rig.gcs.inbox if m.get_type() == "HOME_POSITION")
    assert home.latitude == 473977420 and home.altitude == 488000


@pytest.mark.parametrize("flavor", [Flavor.PX4, Flavor.ARDUPILOT])
def test_autopilot_capabilities(flavor):
    rig = Rig(flavor)
    try:
        ack = rig.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ver = rig.gcs.last("AUTOPILOT_VERSION")
        assert ver is not None
        caps = ver.capabilities
        for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                    M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
                    M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY):
            assert caps & bit, bit
        bytewise = M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        c_cast = M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        assert (bool(caps & bytewise), bool(caps & c_cast)) == ((True, False) if flavor is Flavor.PX4
                                                                 else (False, True))
        sw = ver.flight_sw_version
        assert (sw >> 24, (sw >> 16) & 0xFF, sw & 0xFF) == ((1, 15, M.FIRMWARE_VERSION_TYPE_DEV) if flavor is Flavor.PX4
                                                             else (4, 5, M.FIRMWARE_VERSION_TYPE_OFFICIAL))
        assert caps & M.MAV_PROTOCOL_CAPABILITY_FTP == (0 if flavor is Flavor.PX4 else M.MAV_PROTOCOL_CAPABILITY_FTP)
    finally:
        rig.close()


def test_mission_request_list_is_answered_for_every_mission_type(rig):
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        rig.gcs.mav.mission_request_list_send(1, 1, mission_type)
        rig.step(0.02)
        (count,) = rig.gcs.take("MISSION_COUNT")
        assert count.count == 0 and count.mission_type == mission_type
        assert (count.target_system, count.target_component) == (255, 190)


# --- stream rates ----------------------------------------------------------------------------------------------

def test_default_stream_rates_are_px4s_and_no_stream_goes_past_100_hz():
    from fcu.mavlink.telemetry import RATES_NORMAL

    def count(rig, kind, seconds=2.0):
        rig.gcs.take(kind)
        rig.step(seconds)
        return len(rig.gcs.take(kind)) / seconds

    onboard, normal = Rig(), Rig(rates=RATES_NORMAL)
    try:
        assert count(onboard, "ATTITUDE") == pytest.approx(100, abs=1)
        # PX4's "unlimited": a fix each time the simulated receiver has a new one, at 8 Hz
        assert count(onboard, "GPS_RAW_INT") == pytest.approx(8, abs=0.5)
        assert count(onboard, "HIGHRES_IMU") == pytest.approx(50, abs=1)
        assert count(normal, "ATTITUDE") == pytest.approx(15, abs=1)
        assert count(normal, "GPS_RAW_INT") == pytest.approx(5, abs=1)
        ack = normal.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 1000)  # 1 kHz asked
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert count(normal, "VFR_HUD") == pytest.approx(100, abs=1)
        ack = normal.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT, 20_000)  # 50 Hz asked
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert count(normal, "GPS_RAW_INT") == pytest.approx(8, abs=0.5)  # no faster than its fixes
    finally:
        onboard.close()
        normal.close()


# --- review: docs against code ---------------------------------------------------------------------------------

def test_a_retried_arm_is_not_carried_out_again(rig):
    """Observable: the vehicle disarms itself (no takeoff within COM_DISARM_PRFLT) before the
    ground station, whose ACK was lost, retries; carried out again, the retry would re-arm it."""
    rig.vehicle.set_param("COM_DISARM_PRFLT", 1.0)
    assert [a.result for a in _send_long(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)] == [M.MAV_RESULT_ACCEPTED]
    assert rig.vehicle.armed
    assert rig.until(lambda: not rig.vehicle.armed, 1.5)
    retry = _send_long(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1)
    assert [a.result for a in retry] == [M.MAV_RESULT_ACCEPTED]  # acknowledged again with the first result
    rig.step(0.1)
    assert not rig.vehicle.armed
    assert not rig.gcs.last("HEARTBEAT").base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # confirmation 0 is a new command: carried out
    assert [a.result for a in _send_long(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)] == [M.MAV_RESULT_ACCEPTED]
    assert rig.vehicle.armed


def test_vfr_hud_throttle_follows_the_thrust_with_unlimited_rotors():
    from sim.vehicle import PAPER_VEHICLE

    assert not math.isfinite(PAPER_VEHICLE.omega_max_rad_s)
    rig = Rig(vehicle=SimVehicle(vehicle=PAPER_VEHICLE))
    try:
        rig.gcs.take("VFR_HUD")
        assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 5.0).result == 0
        assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        rig.step(8.0)
        climb = [m.throttle for m in rig.gcs.take("VFR_HUD")]
        rig.step(4.0)
        hover = [m.throttle for m in rig.gcs.take("VFR_HUD")][-10:]
    finally:
        rig.close()
    assert hover == [25] * 10  # hover thrust over the full scale of twice the hover speed: 1/4
    assert max(climb) > 28 and min(climb) < 22  # accelerating up, then braking the climb
    assert len(set(climb)) > 5


def test_set_message_interval_of_a_message_that_is_not_streamed_is_unsupported(rig):
    _said(rig)
    ack = rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 100_000)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    assert "not streamed" in _said(rig)
    rig.step(1.0)
    assert rig.gcs.take("AUTOPILOT_VERSION") == []
    ack = rig.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)  # still sent on request
    assert ack.result == M.MAV_RESULT_ACCEPTED and len(rig.gcs.take("AUTOPILOT_VERSION")) == 1
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 99_999, 100_000).result == M.MAV_RESULT_UNSUPPORTED


@pytest.mark.parametrize(("frame", "alt", "height_m"), [
    (M.MAV_FRAME_GLOBAL_INT, 488.0 + 4.0, 4.0),                # AMSL
    (M.MAV_FRAME_GLOBAL, 488.0 + 4.0, 4.0),
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3.0, 3.0),          # above home
    (M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, 3.5, 3.5),           # above the (flat) ground
    (M.MAV_FRAME_GLOBAL_TERRAIN_ALT, 3.5, 3.5),
])
def test_global_int_setpoint_altitude_follows_its_frame(rig, frame, alt, height_m):
    rig.take_off()
    here = rig.server.ctx.lla(rig.vehicle.position_m)
    mask = 0b1101_1111_1000  # position and yaw

    def send():
        rig.gcs.mav.set_position_target_global_int_send(0, 1, 1, frame, mask, int(here[0] * 1e7), int(here[1] * 1e7),
                                                        alt, 0, 0, 0, 0, 0, 0, 0, 0)

    _offboard(rig, send, 8.0)
    assert rig.vehicle.position_m[2] == pytest.approx(height_m, abs=0.05)


@pytest.mark.parametrize("frame", [M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_MISSION])
def test_global_int_setpoint_in_a_frame_that_is_not_global_is_refused(rig, frame):
    rig.take_off()
    _said(rig)
    here = rig.server.ctx.lla(rig.vehicle.position_m)
    rig.gcs.mav.set_position_target_global_int_send(0, 1, 1, frame, 0b1101_1111_1000, int(here[0] * 1e7),
                                                    int(here[1] * 1e7), 4.0, 0, 0, 0, 0, 0, 0, 0, 0)
    rig.step(0.05)
    assert f"frame {frame} is not a global frame" in _said(rig)
    assert rig.vehicle.commander.target.position_m[2] == pytest.approx(2.5, abs=0.05)  # still the takeoff hold
    ack = rig.command_int(M.MAV_CMD_DO_REPOSITION, frame, -1, 0, 0, math.nan, x=int(here[0] * 1e7),
                          y=int(here[1] * 1e7), z=10.0)
    assert ack.result == M.MAV_RESULT_DENIED


def test_param_set_of_an_unknown_name_is_told_but_not_echoed(rig):
    _said(rig)
    rig.gcs.take("PARAM_VALUE")
    rig.gcs.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    rig.step(0.5)
    assert "unknown parameter 'NO_SUCH_PARAM'" in _said(rig)
    assert rig.gcs.take("PARAM_VALUE") == []  # no value to echo (PX4 sends none either)
    rig.gcs.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 4.0, M.MAV_PARAM_TYPE_REAL32)
    rig.step(0.05)
    assert [m.param_id for m in rig.gcs.take("PARAM_VALUE")] == ["MPC_XY_CRUISE"]  # a known one is echoed


@pytest.mark.parametrize("speed", [1.0, 20.0])
def test_the_state_csv_has_a_row_every_10_ms_of_simulated_time(tmp_path, speed):
    """The wall-clock loop advances one tick at a time when it is on time: rows still come at 100 Hz."""
    import csv

    from fcu.mavlink.flightlog import FlightLog

    rig = Rig()
    log = rig.server.log = FlightLog(tmp_path)
    try:
        t0 = rig.vehicle.t_s
        rig.server.run(speed=speed, duration_s=0.5)
        t1 = rig.vehicle.t_s
    finally:
        rig.close()
        log.close()
    (path,) = tmp_path.glob("*.csv")
    with path.open() as fh:
        times = [float(row["t_s"]) for row in csv.DictReader(fh)]
    assert len(times) == pytest.approx((t1 - t0) / 0.01, abs=2)
    steps = np.diff(times)
    assert steps.min() > 0.0099 and steps.max() < 0.0101


def test_ardupilot_flavor_shows_copters_names_in_its_units():
    rig = Rig(Flavor.ARDUPILOT)
    try:
        rig.gcs.mav.param_request_list_send(1, 1)
        rig.step(0.5)
        values = {m.param_id: m for m in rig.gcs.take("PARAM_VALUE")}
        count = values["WPNAV_SPEED"].param_count
        assert all(m.param_count == count for m in values.values()) and len(values) == count
        assert values["WPNAV_SPEED"].param_value == pytest.approx(500.0)  # MPC_XY_CRUISE 5 m/s, in cm/s
        assert values["WPNAV_RADIUS"].param_value == pytest.approx(200.0)  # NAV_ACC_RAD 2 m, in cm
        assert values["RTL_ALT"].param_value == pytest.approx(6000.0)
        assert values["FENCE_ACTION"].param_value == 4.0  # GF_ACTION 2 (hold) is Copter's brake
        assert values["FENCE_ENABLE"].param_type == M.MAV_PARAM_TYPE_INT32
        # setting Copter's name sets the declared parameter, and both are told
        rig.gcs.mav.param_set_send(1, 1, b"WPNAV_SPEED", 350.0, M.MAV_PARAM_TYPE_REAL32)
        rig.step(0.05)
        assert rig.vehicle.params["MPC_XY_CRUISE"] == pytest.approx(3.5)
        echoed = [m for m in rig.gcs.take("PARAM_VALUE") if m.param_id == "WPNAV_SPEED"]
        assert echoed and echoed[-1].param_value == pytest.approx(350.0)
        rig.gcs.mav.param_set_send(1, 1, b"FENCE_ACTION", 1.0, M.MAV_PARAM_TYPE_INT8)
        rig.step(0.05)
        assert rig.vehicle.params["GF_ACTION"] == 3  # Copter's RTL is GF_ACTION return
        rig.gcs.mav.param_set_send(1, 1, b"FENCE_ACTION", 3.0, M.MAV_PARAM_TYPE_INT8)  # SmartRTL: not flown
        rig.gcs.mav.param_set_send(1, 1, b"WPNAV_SPEED", 99_999.0, M.MAV_PARAM_TYPE_REAL32)  # out of range
        rig.step(0.05)
        text = "".join(rig.gcs.texts())
        assert "FENCE_ACTION 3 is not one of [0, 1, 2, 4]" in text and "MPC_XY_CRUISE" in text
        assert rig.vehicle.params["GF_ACTION"] == 3 and rig.vehicle.params["MPC_XY_CRUISE"] == pytest.approx(3.5)
        rig.gcs.mav.param_set_send(1, 1, b"FENCE_ENABLE", 0.0, M.MAV_PARAM_TYPE_INT8)
        rig.step(0.05)
        assert rig.vehicle.params["GF_ENABLE"] == 0
        # FENCE_TYPE is GF_TYPE's bitmask; the floor (8) is not built and refused
        rig.gcs.mav.param_set_send(1, 1, b"FENCE_TYPE", 3.0, M.MAV_PARAM_TYPE_INT8)
        rig.step(0.05)
        assert rig.vehicle.params["GF_TYPE"] == 3
        rig.gcs.texts()
        rig.gcs.mav.param_set_send(1, 1, b"FENCE_TYPE", 15.0, M.MAV_PARAM_TYPE_INT8)
        rig.step(0.05)
        assert "GF_TYPE" in "".join(rig.gcs.texts()) and rig.vehicle.params["GF_TYPE"] == 3
    finally:
        rig.close()
    px4 = Rig()
    try:
        px4.gcs.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
        px4.step(0.05)
        assert px4.gcs.take("PARAM_VALUE") == []  # PX4 has no such name
    finally:
        px4.close()


def test_position_target_global_int_is_the_local_targets_point_on_the_globe(rig):
    rig.take_off(5.0 + 488.0)
    rig.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, 47.3978, 8.5457, 495.0)
    rig.step(1.0)
    local = rig.gcs.last("POSITION_TARGET_LOCAL_NED")
    glob = rig.gcs.last("POSITION_TARGET_GLOBAL_INT")
    assert local is not None and glob is not None and glob.time_boot_ms == local.time_boot_ms
    assert glob.coordinate_frame == M.MAV_FRAME_GLOBAL_INT
    lat, lon, alt = rig.server.ctx.lla(rig.server.ctx.nwu((local.x, local.y, local.z)))
    assert (glob.lat_int, glob.lon_int) == pytest.approx((lat * 1e7, lon * 1e7), abs=2)
    assert glob.alt == pytest.approx(alt, abs=0.01)
    assert (glob.vx, glob.vy, glob.vz, glob.yaw) == pytest.approx((local.vx, local.vy, local.vz, local.yaw), abs=1e-5)
    assert math.hypot(local.vx, local.vy) > 0.5  # on its way: a moving reference compared


def test_the_controller_is_a_parameter_a_ground_station_switches_while_disarmed():
    rig = Rig()
    try:
        rig.gcs.mav.param_set_send(1, 1, b"CTL_TYPE", _int_param(1), M.MAV_PARAM_TYPE_INT32)
        rig.step(0.05)
        assert rig.vehicle.params["CTL_TYPE"] == 1
        rig.take_off(3.0 + 488.0)  # flown by the PX4-style cascade
        rig.step(3.0)
        assert abs(rig.vehicle.position_m[2] - rig.vehicle.commander.home_m[2] - 3.0) < 0.1
        rig.gcs.texts()
        rig.gcs.mav.param_set_send(1, 1, b"CTL_TYPE", _int_param(0), M.MAV_PARAM_TYPE_INT32)
        rig.step(0.05)
        assert rig.vehicle.params["CTL_TYPE"] == 1  # armed: refused, said
        assert "CTL_TYPE (the controller) changes only while disarmed" in "".join(rig.gcs.texts())
    finally:
        rig.close()


def _int_param(value: int) -> float:
    """An INT32 parameter value in PX4's bytewise encoding."""
    import struct

    return struct.unpack("<f", struct.pack("<i", value))[0]


def _setpoint_flight(tmp_path, flavor: str, light: bool) -> bytes:
    """A lock-step flight steered by setpoint streams (offboard LOCAL_NED on PX4, GLOBAL_INT
    targets in GUIDED on ArduPilot; one with a NaN field, refused), every message both ways
    recorded with its time; ``light`` False: the vehicle's links decode every message into
    pymavlink's objects."""
    from groundstation.client import Setpoint
    from groundstation.record import Recorder
    from groundstation.sitl import Sitl

    with Sitl(flavor=flavor) as sitl:
        client = sitl.client
        if not light:
            for link in sitl.server.links:
                link.light = frozenset()
        recorder = Recorder(tmp_path)
        client.attach(recorder)
        client.arm()
        if flavor == "px4":
            stream = client.start_offboard(lambda t: Setpoint(0.5 * t, -0.2 * t, -1.5, (0.5, -0.2, 0.0), yaw_rad=0.3),
                                           50.0, duration_s=3.0)
            client.advance(1.0)
            client.send(client.mav.set_position_target_local_ned_encode(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0, math.nan, 0.0, -1.0, 0, 0, 0, 0, 0, 0, 0.0, 0.0))
            while not stream.done:
                client.advance(0.5)
        else:
            client.takeoff(2.0)
            client.advance(4.0)
            here = client.telemetry.global_position
            for k in range(40):
                client.goto_global(here.latitude_deg + 1e-6 * k, here.longitude_deg, here.altitude_amsl_m)
                client.advance(0.05)
        client.advance(1.0)
        recorder.close()
        return recorder.tlog_path.read_bytes()


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_setpoints_taken_as_light_records_fly_as_pymavlinks_messages(tmp_path, flavor):
    light = _setpoint_flight(tmp_path / "light", flavor, True)
    full = _setpoint_flight(tmp_path / "full", flavor, False)
    assert len(light) > 20_000
    assert light == full  # both directions, time stamps included
