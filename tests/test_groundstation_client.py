"""The ground-station library against the emulator, over real UDP sockets, in both flavors."""

from __future__ import annotations

import math
import socket

import pytest

from fcu.control.params import SPECS
from fcu.mavlink.telemetry import ARDUPILOT_GROUPS
from fcu.vehicle.ardupilot import ALIASES
from fcu.vehicle.failures import SIM_PARAMS
from groundstation.client import Client, CommandRefused, ConnectError, LinkTimeout, ParamError, Setpoint
from groundstation.record import Recorder
from groundstation.sitl import Sitl, fleet


def _altitude(c: Client) -> float:
    p = c.telemetry.position
    return -math.inf if p is None else p.altitude_m


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_fly_a_mission_by_hand_in_both_flavors(flavor):
    with Sitl(flavor=flavor, rates={"LOCAL_POSITION_NED": 10, "GLOBAL_POSITION_INT": 5, "HEARTBEAT": 1,
                                     "EXTENDED_SYS_STATE": 2, "HOME_POSITION": 0.5}) as sitl:
        c = sitl.client
        assert c.flavor == flavor and c.target_system == 1
        if flavor == "px4":
            c.takeoff(2.5)  # PX4: before arming, climbs at arming (as QGroundControl does it)
            c.arm()
        else:
            c.set_mode("GUIDED")
            c.arm()
            c.takeoff(2.5)
        c.advance_until(lambda: abs(_altitude(c) - 2.5) < 0.1 and c.telemetry.landed_state == "IN_AIR", 20,
                        "the climb to 2.5 m")
        c.goto(4.0, -3.0, -2.5)
        c.advance_until(lambda: math.dist((c.telemetry.position.north_m, c.telemetry.position.east_m),
                                          (4.0, -3.0)) < 0.1, 20, "arrival")
        assert abs(_altitude(c) - 2.5) < 0.15
        with pytest.raises(CommandRefused) as refused:
            c.disarm()  # in the air, without the force code
        assert refused.value.reason  # the vehicle's STATUSTEXT
        c.land()
        c.advance_until(lambda: not c.telemetry.armed, 60, "landing and auto-disarm")
        assert c.telemetry.landed_state == "ON_GROUND"
        assert _altitude(c) < 0.05


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_parameters_get_set_list_and_refusal(flavor):
    with Sitl(flavor=flavor) as sitl:
        c = sitl.client
        assert c.get_param("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
        assert c.set_param("MPC_XY_CRUISE", 3.0) == pytest.approx(3.0)
        assert sitl.vehicle.params["MPC_XY_CRUISE"] == pytest.approx(3.0)
        assert c.set_param("COM_RC_IN_MODE", 4) == 4  # an integer parameter, in the flavor's encoding
        with pytest.raises(ParamError, match="range"):
            c.set_param("MPC_XY_CRUISE", -5.0)
        everything = c.params()
        # Copter's names, SITL's failure parameters and the stream rates of the one link (SR0_)
        copter = ([alias.name for alias in ALIASES] + [p.name for p in SIM_PARAMS]
                  + [f"SR0_{group.name}" for group in ARDUPILOT_GROUPS] if flavor == "ardupilot" else [])
        assert sorted(everything) == sorted([spec.name for spec in SPECS] + copter)
        assert everything["MPC_XY_CRUISE"] == pytest.approx(3.0)
        assert everything["COM_RC_IN_MODE"] == 4
        with pytest.raises(ParamError):
            c.get_param("NO_SUCH_PARAM", timeout_s=0.05, retries=0)


def test_offboard_stream_follows_a_moving_setpoint():
    with Sitl(rates={"LOCAL_POSITION_NED": 20, "HEARTBEAT": 1}) as sitl:
        c = sitl.client
        c.arm()
        stream = c.start_offboard(lambda t: Setpoint(0.5 * t, 0.0, -1.0, (0.5, 0.0, 0.0), yaw_rad=0.0),
                                  rate_hz=20, duration_s=6.0)
        assert c.telemetry.mode == "OFFBOARD"
        c.advance_until(lambda: stream.done, 10, "the end of the stream")
        assert stream.sent == 121
        p = c.telemetry.position
        assert p.north_m == pytest.approx(3.0, abs=0.15) and p.altitude_m == pytest.approx(1.0, abs=0.1)
        # the stream stopped: the vehicle holds after COM_OF_LOSS_T and says so
        c.advance(2.0)
        assert c.telemetry.mode == "LOITER"
        assert any("offboard" in text.lower() for text in c.recent_texts(0.0))


def test_refused_command_carries_the_reason():
    with Sitl() as sitl:
        c = sitl.client
        with pytest.raises(CommandRefused) as refused:
            c.set_mode("OFFBOARD")  # no setpoints are streaming
        assert refused.value.result == 2 or refused.value.result == 1  # DENIED or TEMPORARILY_REJECTED
        assert "setpoint" in refused.value.reason.lower() or "offboard" in refused.value.reason.lower()
        assert "DO_SET_MODE" in str(refused.value)


def test_no_vehicle_gives_a_timeout_naming_the_url():
    with Client("udpin:127.0.0.1:0") as c:
        with pytest.raises(LinkTimeout, match=r"udpin:127\.0\.0\.1:0.*no heartbeat"):
            c.wait_heartbeat(timeout_s=0.3)


def test_a_taken_port_is_named():
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        with pytest.raises(ConnectError, match=f"UDP port {port} is already in use"):
            Client(f"udpin:127.0.0.1:{port}")
    finally:
        holder.close()


@pytest.mark.parametrize("url", ["udpin:localhost", "udpin:0.0.0.0:99999", "carrier-pigeon:1", ""])
def test_a_bad_url_is_refused_clearly(url):
    with pytest.raises(ConnectError, match=r"connection URL|expected"):
        Client(url)


def _scripted_flight(out_dir) -> bytes:
    with Sitl("hover") as sitl:
        c = sitl.client
        rec = Recorder(out_dir)
        c.attach(rec)
        c.set_message_rate("LOCAL_POSITION_NED", 50)
        c.arm()
        c.start_offboard(Setpoint(0.5, 0.5, -1.0, yaw_rad=0.3), rate_hz=25)
        c.advance(4.0)
        c.land()
        c.advance(3.0)
        rec.close()
    return rec.tlog_path.read_bytes()


def test_lockstep_runs_repeat_byte_for_byte(tmp_path):
    first = _scripted_flight(tmp_path / "a")
    second = _scripted_flight(tmp_path / "b")
    assert len(first) > 20_000
    assert first == second  # both directions, time stamps included


def test_fleet_of_two_without_cross_talk():
    with fleet(2) as (a, b):
        assert a.client.target_system == 1 and b.client.target_system == 2
        a.client.arm()
        a.client.takeoff(2.0)
        a.client.advance(6.0)
        assert a.vehicle.position_m[2] > 1.8
        assert b.vehicle.position_m[2] < 0.05 and not b.vehicle.armed


def test_speed_mode_runs_on_the_wall_clock():
    with Sitl(speed=4.0) as sitl:
        c = sitl.client
        assert not c.clock.lockstep
        c.takeoff(1.5)
        c.arm()
        c.advance_until(lambda: _altitude(c) > 1.4, 10.0, "the climb")  # wall seconds
        assert sitl.vehicle.t_s > 1.0


def test_reading_from_a_second_thread_beside_the_service_thread():
    """A wall-clock client reads in its own thread; pump() called from another at the same time
    takes the same lock (the poll that ends a read is for one thread at a time): no error, and
    every datagram is read by one of them."""
    import threading

    with Sitl(speed=4.0) as sitl:
        c = sitl.client
        errors: list[BaseException] = []
        read = [0]
        stop = threading.Event()

        def reader() -> None:
            try:
                while not stop.is_set():
                    read[0] += c.pump()
            except BaseException as exc:  # (what the test looks for)
                errors.append(exc)

        threads = [threading.Thread(target=reader) for _ in range(2)]
        for t in threads:
            t.start()
        try:
            c.takeoff(1.5)
            c.arm()
            c.advance_until(lambda: _altitude(c) > 1.4, 10.0, "the climb")  # wall seconds
        finally:
            stop.set()
            for t in threads:
                t.join(timeout=5.0)
        assert not errors
        assert read[0] > 0  # the readers beside the service thread did read some
        assert sum(c.counts.values()) > 100


class _NullModem:
    """Two pseudo-terminals wired back to back (what a USB-serial cable pair would be)."""

    def __init__(self) -> None:
        import os
        import tty

        self.a_master, a_slave = os.openpty()
        self.b_master, b_slave = os.openpty()
        self._slaves = (a_slave, b_slave)
        for fd in (self.a_master, a_slave, self.b_master, b_slave):
            tty.setraw(fd)
        for fd in (self.a_master, self.b_master):
            os.set_blocking(fd, False)
        self.a_name, self.b_name = os.ttyname(a_slave), os.ttyname(b_slave)

    def pump(self) -> None:
        import os

        for src, dst in ((self.a_master, self.b_master), (self.b_master, self.a_master)):
            while True:
                try:
                    data = os.read(src, 65536)
                except (BlockingIOError, OSError):
                    break
                if not data:
                    break
                os.write(dst, data)

    def close(self) -> None:
        import os

        for fd in (self.a_master, self.b_master, *self._slaves):
            os.close(fd)


def test_the_client_flies_over_a_serial_link():
    from fcu.mavlink.links import SerialLink
    from fcu.mavlink.server import MavlinkServer
    from fcu.mavlink.telemetry import RATES_NORMAL
    from fcu.vehicle.simvehicle import SimVehicle

    modem = _NullModem()
    server = MavlinkServer(SimVehicle(), [(SerialLink(modem.a_name, 57600, 1, 1), RATES_NORMAL)])

    class SerialLockstep:
        lockstep = True

        def now(self) -> float:
            return server.vehicle.t_s

        def sleep(self, seconds: float) -> None:
            modem.pump()
            server.step(seconds)
            modem.pump()

    client = Client(f"serial:{modem.b_name}:57600", clock=SerialLockstep())
    try:
        server.send_heartbeat()
        client.wait_ready(timeout_s=3.0)
        assert client.flavor == "px4"
        client.takeoff(2.0)
        client.arm()
        client.advance(8.0)
        assert server.vehicle.position_m[2] == pytest.approx(2.0, abs=0.1)
        assert client.get_param("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
    finally:
        client.close()
        server.close()
        modem.close()


def test_a_setpoint_framed_without_a_message_object_is_pymavlinks_packet(tmp_path):
    """send_setpoint frames its packet directly unless a recorder wants the message: the bytes
    on the wire are the same either way (the sequence number and the CRC over it apart)."""
    from pymavlink.dialects.v20 import common

    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.settimeout(2.0)

    def next_setpoint() -> bytes:
        while True:  # (the client's own heartbeats come too)
            data = ground.recv(65535)
            if data[7:10] == (84).to_bytes(3, "little"):
                return data

    client = Client(f"udpout:127.0.0.1:{ground.getsockname()[1]}")
    try:
        client.target_system = 3
        sp = Setpoint(1.5, -2.25, -3.0, velocity_ned_m_s=(0.5, 0.0, -0.25), yaw_rad=0.75)
        client.send_setpoint(sp)
        fast = next_setpoint()
        recorder = Recorder(str(tmp_path))
        client.attach(recorder)
        client.send_setpoint(sp)
        slow = next_setpoint()
        recorder.close()
    finally:
        client.close()
        ground.close()
    assert fast[:4] + fast[5:-2] == slow[:4] + slow[5:-2]  # header (but seq) and payload
    codec = common.MAVLink(None)
    decoded = [m for g in (fast, slow) for m in codec.parse_buffer(g) or []]
    assert [m.get_type() for m in decoded] == ["SET_POSITION_TARGET_LOCAL_NED"] * 2  # both CRCs good
    m = decoded[0]
    assert (m.x, m.y, m.z, m.vx, m.vz, m.yaw, m.target_system) == (1.5, -2.25, -3.0, 0.5, -0.25, 0.75, 3)


def _lazy_run(subscribe_all: bool) -> tuple:
    """A lock-step takeoff and offboard leg at the API link's rates; what the client knows after it."""
    with Sitl(rates="onboard") as sitl:
        c = sitl.client
        seen: list[str] = []
        before = sum(c.counts.values())  # (the heartbeats and answers of the start)
        if subscribe_all:  # a subscriber to every kind: each message decoded as it comes
            c.subscribe(None, lambda msg: seen.append(msg.get_type()))
        c.arm()
        c.start_offboard(Setpoint(1.0, -0.5, -2.0, yaw_rad=0.3), 20.0)
        c.advance(4.0)
        kept = set(c.latest._packets)  # the kinds whose latest is still undecoded
        quaternion = c.latest["ATTITUDE_QUATERNION"]  # decoded here when it was kept
        left = "ATTITUDE_QUATERNION" in c.latest._packets
        latest = {kind: bytes(msg.get_msgbuf()) for kind, msg in c.latest.items()}
        t = c.telemetry
        known = (t.position, t.attitude, t.global_position, t.gps, t.home, t.landed_state, t.battery, t.target,
                 t.mode, t.armed)
        return (latest, dict(c.counts), known, c.vehicle_time_s, len(seen) + before, kept, quaternion.get_type(),
                left)


def test_messages_nobody_handles_are_decoded_when_read():
    """The client keeps a message that no subscriber, recorder or handler of its own wants
    undecoded, as the latest of its kind, and decodes it when it is read: what the client
    then knows (every latest message, byte for byte, the counts, the telemetry, the vehicle's
    clock) is what it knows when every message is decoded as it comes (the same lock-step run,
    with a subscriber to every kind)."""
    eager, lazy = _lazy_run(True), _lazy_run(False)
    assert eager[4] == sum(eager[1].values()) > 1000  # the subscriber saw every message
    assert not eager[5] and {"ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "LOCAL_POSITION_NED"} <= lazy[5]
    assert lazy[6] == "ATTITUDE_QUATERNION" and lazy[7] is False  # decoded on reading, once
    assert lazy[:4] == eager[:4]
    assert lazy[2][0] is not None and lazy[2][1] is not None and lazy[2][9] is True


def test_a_vehicle_silent_when_the_trajectory_ends_is_a_lost_link_not_an_error(tmp_path):
    """fly_trajectory (``quadgcs fly``): the vehicle stops answering as the last setpoint goes
    (its MAVLink handling turned off, lock-step): the hold asked at the end gets no answer, and
    the outcome is a lost link, with a warning, not a LinkTimeout out of the flight."""
    from groundstation.flying import fly_trajectory
    from groundstation.trajectory import waypoints

    trajectory = waypoints([0.0, 2.0, 4.0], [(0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (1.0, 0.0, -1.0)], [0.0] * 3)
    warnings: list[str] = []
    with Sitl() as sitl:
        def deaf_at_the_end(t: float, total: float) -> None:
            if t >= total:
                sitl.server.handle = lambda link, msg: None  # hears nothing from now on

        outcome = fly_trajectory(sitl.client, trajectory, tmp_path, on_progress=deaf_at_the_end,
                                 on_warning=warnings.append)
    assert outcome.reason == "link lost" and not outcome.completed
    assert any("link lost at the end of the trajectory" in w and "DO_SET_MODE" in w for w in warnings), warnings


def test_links_on_any_free_port_each_get_a_port_of_their_own():
    """``udpin:HOST:0`` (the harness's clients, a fleet's): mavutil binds with SO_REUSEADDR, and
    Linux may give such a socket bound to port 0 a port that another one holds (a fleet's
    client then heard nothing: its heartbeats went to another client). Every link opened on
    port 0 at once has a port of its own."""
    from fcu.mavlink.links import UdpInLink
    from groundstation.client import open_link

    links, vehicle_links = [], []
    try:
        for _ in range(600):
            links.append(open_link("udpin:127.0.0.1:0"))
            vehicle_links.append(UdpInLink("127.0.0.1", 0, 1, 1))  # a vehicle's udpin link, the same way
        ports = [link.port.getsockname()[1] for link in links] + [link.local_port for link in vehicle_links]
        assert len(set(ports)) == len(ports)
    finally:
        for link in links + vehicle_links:
            link.close()
