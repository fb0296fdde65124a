"""The emulator over real UDP with a real pymavlink ground station."""

from __future__ import annotations

import math
import struct
import time

import pytest

from fcu.control.params import SPECS

from .mavclient import NAN, M, free_udp_port, px4_mode, served

AUTO, LOITER, TAKEOFF, LAND, OFFBOARD = 4, 3, 2, 6, 6
POS_ONLY = 0b1000_1111_1000  # use x, y, z and yaw (ignore velocity, acceleration, yaw rate)


def test_heartbeat_identity_and_streams():
    with served() as (gcs, _):
        hb = gcs.heartbeat()
        assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == M.MAV_STATE_STANDBY
        assert px4_mode(hb) == (AUTO, LOITER)
        wanted = {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "GPS_RAW_INT",
                  "SYS_STATUS", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "VFR_HUD", "SERVO_OUTPUT_RAW",
                  "POSITION_TARGET_LOCAL_NED", "SYSTEM_TIME"}
        seen = set()
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not wanted <= seen:
            msg = gcs.recv(timeout=0.5)
            if msg is not None:
                seen.add(msg.get_type())
        assert wanted <= seen, wanted - seen
        home = gcs.recv("HOME_POSITION", timeout=5)
        assert home is not None and home.latitude == pytest.approx(473977420, abs=2)
        imu = gcs.recv("HIGHRES_IMU", timeout=5)
        assert imu.zacc == pytest.approx(-9.81, abs=1e-3)  # specific force at rest: -g on z


def test_parameter_protocol():
    with served() as (gcs, _):
        gcs.mav.param_request_list_send(1, 1)
        values = {}
        while len(values) < len(SPECS):
            msg = gcs.recv("PARAM_VALUE", timeout=5)
            assert msg is not None, f"only {len(values)} of {len(SPECS)} parameters"
            assert msg.param_count == len(SPECS)
            values[msg.param_index] = msg
        assert sorted(values) == list(range(len(SPECS)))
        for i, spec in enumerate(SPECS):
            assert values[i].param_id == spec.name
        # an integer parameter, PX4's bytewise encoding
        cf = next(v for v in values.values() if v.param_id == "CF_ENABLE")
        assert cf.param_type == M.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", cf.param_value))[0] == 1
        alpha = next(v for v in values.values() if v.param_id == "ATT_R_ALPHA")
        assert alpha.param_type == M.MAV_PARAM_TYPE_REAL32 and alpha.param_value == pytest.approx(20.222, rel=1e-6)
        # read by name and by index
        gcs.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
        msg = gcs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_CRUISE")
        assert msg.param_value == 5.0
        gcs.mav.param_request_read_send(1, 1, b"", alpha.param_index)
        assert gcs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "ATT_R_ALPHA") is not None
        # set: accepted, echoed
        gcs.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 3.5, M.MAV_PARAM_TYPE_REAL32)
        msg = gcs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_CRUISE")
        assert msg.param_value == 3.5
        # out of range: refused, the echo keeps the old value, a STATUSTEXT says why
        gcs.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 500.0, M.MAV_PARAM_TYPE_REAL32)
        msg = gcs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_CRUISE")
        assert msg.param_value == 3.5
        assert gcs.wait_text("MPC_XY_CRUISE")
        # NaN: refused
        gcs.mav.param_set_send(1, 1, b"ATT_R_ALPHA", NAN, M.MAV_PARAM_TYPE_REAL32)
        msg = gcs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "ATT_R_ALPHA")
        assert msg.param_value == pytest.approx(20.222, rel=1e-6)
        # an integer set with the bytewise encoding
        raw = struct.unpack("<f", struct.pack("<i", 0))[0]
        gcs.mav.param_set_send(1, 1, b"DEC_YAW_MEAS", raw, M.MAV_PARAM_TYPE_INT32)
        gcs.mav.param_set_send(1, 1, b"DEC_YAW_MEAS", struct.unpack("<f", struct.pack("<i", 1))[0],
                               M.MAV_PARAM_TYPE_INT32)
        msg = gcs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "DEC_YAW_MEAS"
                       and struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 1)
        assert msg is not None


def _local(gcs):
    return gcs.recv("LOCAL_POSITION_NED", timeout=5)


def _wait_mode(gcs, main, sub, timeout=15.0):
    return gcs.recv("HEARTBEAT", timeout, lambda m: m.get_srcSystem() == 1 and px4_mode(m) == (main, sub))


def test_takeoff_offboard_point_with_yaw_then_land():
    with served() as (gcs, _):
        gcs.gcs_heartbeat()
        start = gcs.recv("GLOBAL_POSITION_INT", timeout=5)
        # QGroundControl's order: takeoff first, then arm
        ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert _wait_mode(gcs, AUTO, TAKEOFF, 5) is not None
        hb = _wait_mode(gcs, AUTO, LOITER, 20)
        assert hb is not None and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == M.MAV_STATE_ACTIVE
        pos = _local(gcs)
        assert -pos.z == pytest.approx(2.5, abs=0.1)
        ext = gcs.recv("EXTENDED_SYS_STATE", 5)
        assert ext.landed_state == M.MAV_LANDED_STATE_IN_AIR
        # disarming in the air is refused without the force code
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack.result == M.MAV_RESULT_DENIED
        # offboard: stream setpoints first, then switch
        yaw_ned = math.radians(90.0)

        def setpoint():
            gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                                       5.0, 0.0, -2.5, 0, 0, 0, 0, 0, 0, yaw_ned, 0)

        for _ in range(5):
            setpoint()
            time.sleep(0.02)
        ack = gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 20
        pos = None
        while time.monotonic() < end:  # stream at 50 Hz of wall time (5 Hz simulated at speed 10)
            setpoint()
            msg = gcs.recv("LOCAL_POSITION_NED", 0.02)
            pos = msg or pos
            if pos is not None and abs(pos.x - 5.0) < 0.05 and abs(pos.vx) < 0.05:
                break
        assert pos is not None and pos.x == pytest.approx(5.0, abs=0.1) and pos.y == pytest.approx(0.0, abs=0.1)
        att = gcs.recv("ATTITUDE", 5)
        assert att.yaw == pytest.approx(yaw_ned, abs=math.radians(3))  # NED yaw: east
        glob = gcs.recv("GLOBAL_POSITION_INT", 5)
        assert glob.lat > start.lat + 4.0 / 111320 * 1e7  # 5 m north raised the latitude
        assert glob.hdg == pytest.approx(9000, abs=300)
        # land
        ack = gcs.command(M.MAV_CMD_NAV_LAND)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert _wait_mode(gcs, AUTO, LAND, 5) is not None
        hb = gcs.recv("HEARTBEAT", 40, lambda m: m.get_srcSystem() == 1
                      and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None, "not disarmed after landing"
        ext = gcs.recv("EXTENDED_SYS_STATE", 5)
        assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND
        assert gcs.wait_text("landing detected")


def test_offboard_loss_holds_position_and_says_so():
    with served() as (gcs, _):
        gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
        gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert _wait_mode(gcs, AUTO, LOITER, 20) is not None
        ack = gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD, 0)
        assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED  # no setpoints streaming
        for _ in range(30):
            gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                                       1.0, 0.0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.01)
            if _ == 3:
                ack = gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD, 0)
                assert ack.result == M.MAV_RESULT_ACCEPTED
        # stop streaming: after COM_OF_LOSS_T (1 s simulated) it holds and says so
        assert _wait_mode(gcs, AUTO, LOITER, 10) is not None
        assert gcs.wait_text("offboard setpoints lost")


def test_refusals_and_unsupported():
    with served() as (gcs, _):
        ack = gcs.command(M.MAV_CMD_DO_FENCE_ENABLE, 1)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
        ack = gcs.command(M.MAV_CMD_NAV_LAND)
        assert ack.result == M.MAV_RESULT_DENIED
        assert gcs.wait_text("land refused")
        ack = gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 250, 0)  # no such mode
        assert ack.result == M.MAV_RESULT_DENIED
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 435)  # AVAILABLE_MODES: not served
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ver = gcs.recv("AUTOPILOT_VERSION", 5)
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        # setpoints with NaN in a used field, or the force bit
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                                   NAN, 0.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert gcs.wait_text("NaN")
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 512,
                                                   0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert gcs.wait_text("force")
        # missions: an empty list at first (the protocol: tests/test_mission_protocol.py)
        gcs.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
        count = gcs.recv("MISSION_COUNT", 5)
        assert count.count == 0 and count.mission_type == M.MAV_MISSION_TYPE_FENCE
        # (a retried command: tests/test_mavlink_lockstep.py, on simulated time)
        # messages for another system are ignored
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=7, timeout=1.0)
        assert ack is None


def test_garbage_never_crashes_the_vehicle():
    import random
    import socket

    with served() as (gcs, proc):
        gcs.gcs_heartbeat()
        addr = next(iter(gcs.conn.clients))  # where the vehicle sends from
        rng = random.Random(5)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            good = gcs.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            packet = good.pack(gcs.mav)
            for i in range(300):
                kind = i % 4
                if kind == 0:
                    data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
                elif kind == 1:
                    data = packet[: rng.randrange(1, len(packet))]  # truncated
                elif kind == 2:
                    b = bytearray(packet)
                    b[rng.randrange(10, len(b))] ^= 0xFF  # bad CRC
                    data = bytes(b)
                else:
                    data = b"\xfd" + bytes(rng.randrange(256) for _ in range(40))
                s.sendto(data, addr)
        assert proc.poll() is None
        assert gcs.heartbeat(5) is not None
        hb = gcs.recv("HEARTBEAT", 3)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED  # no corrupted command got through
        # garbage fields in well-formed messages: refusals, not exceptions
        gcs.mav.param_set_send(1, 1, b"A" * 16, 1.0, M.MAV_PARAM_TYPE_REAL32)  # unterminated, unknown
        assert gcs.wait_text("unknown parameter")
        ack = gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1e30, NAN)
        assert ack.result == M.MAV_RESULT_DENIED
        assert proc.poll() is None


def test_signing_drops_unsigned_and_signs_what_it_sends(tmp_path):
    from pymavlink import mavutil

    from fcu.mavlink import signing

    key = signing.load_key("a shared secret")
    with served("--signing-key", "a shared secret") as (gcs, _):
        hb = gcs.heartbeat()
        assert hb.get_header().incompat_flags & M.MAVLINK_IFLAG_SIGNED  # what the vehicle sends is signed ...
        # ... unsigned commands are dropped
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.5)
        assert ack is None
        # a client with the key is obeyed
        gcs.conn.setup_signing(key, sign_outgoing=True)
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        # a client with another key is not
        gcs.conn.setup_signing(signing.load_key("wrong"), sign_outgoing=True)
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=1.5)
        assert ack is None
        # with the key, the client verifies what the vehicle signs
        gcs.conn.setup_signing(key, sign_outgoing=True)
        assert gcs.heartbeat(5) is not None
        assert gcs.mav.signing.goodsig_count > 0
    del mavutil


def test_log_writes_a_tlog_and_the_state(tmp_path):
    from pymavlink import mavutil

    with served("--log", str(tmp_path)) as (gcs, _):
        gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        time.sleep(0.5)
    tlogs = list(tmp_path.glob("*.tlog"))
    csvs = list(tmp_path.glob("*.csv"))
    assert len(tlogs) == 1 and len(csvs) == 1
    log = mavutil.mavlink_connection(str(tlogs[0]))
    kinds = set()
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "COMMAND_LONG", "COMMAND_ACK", "AUTOPILOT_VERSION"} <= kinds
    rows = csvs[0].read_text().splitlines()
    assert rows[0].startswith("t_s,") and len(rows) > 10


def test_instance_shifts_the_api_port():
    """The default links of --instance 3, built but never started (no test sends to the
    well-known ports 14550 / 14540+N, where a real ground station may listen)."""
    import argparse

    from fcu import serve

    parser = argparse.ArgumentParser()
    serve.add_arguments(parser)
    server = serve.build(parser.parse_args(["--instance", "3"]))
    try:
        assert server.system_id == 4
        assert sorted(link.remote for link in server.links) == [("127.0.0.1", 14543), ("127.0.0.1", 14550)]
    finally:
        server.close()


def test_instance_shifts_the_system_id():
    import subprocess
    import sys

    from .mavclient import Client, stop

    port = free_udp_port()
    api = Client(port)
    proc = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--instance", "3", "--speed", "5",
                             "--no-default-links", "--link", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        hb = api.heartbeat()
        assert hb is not None and hb.get_srcSystem() == 4
        ack = api.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, target_system=4)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        ack = api.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, target_system=1,
                          timeout=1.0)
        assert ack is None  # system 1 is another vehicle
    finally:
        stop(proc)
        api.close()


def test_serve_refuses_bad_options_with_a_clear_message():
    import subprocess
    import sys

    for args, needle in (
        (["--link", "udpout:127.0.0.1"], "--link"),
        (["--link", "tcp:1.2.3.4:5"], "unknown link kind"),
        (["--link", "udpout:127.0.0.1:99999"], "outside 1-65535"),
        (["--speed", "0"], "--speed"),
        (["--home", "95,0,0"], "--home"),
        (["--scenario", "nope"], "unknown scenario"),
        (["--link", "udpout:127.0.0.1:24999", "--signing-key", "/no/such/key"], "/no/such/key"),
        (["--link", "udpout:127.0.0.1:24999", "--params", "/no/such/file"], "--params"),
    ):
        proc = subprocess.run([sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", *args],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (args, proc.stderr)
        assert needle in proc.stderr, (args, proc.stderr)
        assert "Traceback" not in proc.stderr


def _build(*args: str):
    """``quadfcu serve``'s server, built in this process from its command line (not run)."""
    import argparse

    from fcu import serve

    parser = argparse.ArgumentParser()
    serve.add_arguments(parser)
    return serve.build(parser.parse_args(["--no-default-links", *args]))


def test_serve_scenario_flies_unshaped_unless_params_set_shaping(tmp_path):
    from fcu.control import shaping

    port = f"udpout:127.0.0.1:{free_udp_port()}"
    on = tmp_path / "shaping.params"
    on.write_text("SHP_ENABLE 1\nMPC_XY_CRUISE 3\n")
    for args, want in ((["--scenario", "paper-test2"], 0.0),
                       (["--scenario", "paper-test2", "--params", str(on)], 1.0),
                       ([], 1.0)):
        server = _build("--link", port, *args)
        try:
            assert server.vehicle.params["SHP_ENABLE"] == want, args
            assert server.vehicle.lim[shaping.LIM.SHAPING] == want  # what the shaper reads
        finally:
            server.close()


def test_a_custom_home_is_where_the_vehicle_spawns():
    from .lockstep import Gcs

    gcs = Gcs()
    server = _build("--link", f"udpout:127.0.0.1:{gcs.port}", "--home=-33.856800,151.215300,20.5")
    try:
        server.step(1.0)
        pos = gcs.last("GLOBAL_POSITION_INT")
        assert (pos.lat, pos.lon, pos.alt, pos.relative_alt) == (-338568000, 1512153000, 20500, 0)
        gps = gcs.last("GPS_RAW_INT")
        assert (gps.lat, gps.lon, gps.alt) == (-338568000, 1512153000, 20500)
        server.step(1.1)
        home = gcs.last("HOME_POSITION")
        assert (home.latitude, home.longitude, home.altitude) == (-338568000, 1512153000, 20500)
    finally:
        server.close()
        gcs.close()


def test_serve_params_file_end_to_end(tmp_path):
    path = tmp_path / "saved.params"
    path.write_text("# a saved set\n1\t1\tMIS_TAKEOFF_ALT\t3.5\t9\nCF_ENABLE 0\n")
    with served("--params", str(path)) as (gcs, _):
        gcs.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
        assert gcs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT").param_value == 3.5
        gcs.mav.param_request_read_send(1, 1, b"CF_ENABLE", -1)
        msg = gcs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "CF_ENABLE")
        assert struct.unpack("<i", struct.pack("<f", msg.param_value))[0] == 0
        # MAVSDK and QGroundControl take off to MIS_TAKEOFF_ALT: the loaded value is flown
        gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
        gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert _wait_mode(gcs, AUTO, LOITER, 20) is not None
        pos = gcs.recv("GLOBAL_POSITION_INT", 5)
        assert pos.relative_alt == pytest.approx(3500, abs=100)
