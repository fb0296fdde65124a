"""Many vehicles in one process: the batch-stepped fleet, lock-step and over real UDP
(``quadfcu serve --count N``, ``--spawn FILE``), each vehicle independent."""

from __future__ import annotations

import math
import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from fcu.control.controller import CONTROLLERS
from fcu.control.params import DEFAULTS
from fcu.frames import local_ned_from_global
from fcu.mavlink.fleet import FleetServer
from fcu.mavlink.links import UdpOutLink
from fcu.mavlink.server import MavlinkServer
from fcu.mavlink.telemetry import RATES_NORMAL
from fcu.vehicle.commander import Setpoint
from fcu.vehicle.fleet import VehicleFleet
from fcu.vehicle.modes import Mode
from fcu.vehicle.simvehicle import SimVehicle
from sim.state import X
from tests.mavclient import free_udp_port, stop


def _vehicles() -> list[SimVehicle]:
    """Three different vehicles: headings, a controller, a mass of their own."""
    return [
        SimVehicle(yaw_rad=0.0),
        SimVehicle(params=DEFAULTS.replace(CTL_TYPE=CONTROLLERS["px4"]), yaw_rad=1.0),
        SimVehicle(yaw_rad=-2.0),
    ]


def _take_off(vehicles: list[SimVehicle], altitudes: list[float]) -> None:
    for v, alt in zip(vehicles, altitudes):
        assert v.commander.arm(False).accepted
        assert v.commander.takeoff(alt).accepted


def test_a_lockstep_fleet_flies_each_vehicle_exactly_as_alone():
    solo, team = _vehicles(), _vehicles()
    fleet = VehicleFleet(team)
    for v in solo:
        v.advance(0.01)
    fleet.advance(0.01)
    _take_off(solo, [2.0, 3.0, 4.0])
    _take_off(team, [2.0, 3.0, 4.0])
    for _ in range(300):  # 3 s, in 10 ms steps and odd ones
        for v in solo:
            v.advance(0.01)
        fleet.advance(0.01)
    for v in solo:
        v.advance(0.007)
    fleet.advance(0.007)
    for a, b in zip(solo, team):
        assert a.ticks == b.ticks == fleet.ticks
        assert np.array_equal(a.x, b.x)
        assert np.array_equal(a.cs, b.cs)
        assert a.battery.remaining == b.battery.remaining
    heights = [float(b.x[X.PZ]) for b in team]
    assert heights[0] < heights[1] < heights[2]  # each flew its own climb
    assert len({round(float(b.x[X.PSI]), 3) for b in team}) == 3  # and kept its own heading


def test_a_staggered_fleet_spreads_the_commanders_and_answers_a_poke_at_the_next_tick():
    team = [SimVehicle() for _ in range(12)]
    fleet = VehicleFleet(team, stagger=True)
    assert [v.phase_ticks for v in team] == [i % 10 for i in range(12)]
    assert fleet.ticks_to_slot_end() == 1  # every tick starts some vehicle's slot
    _take_off(team, [2.0] * 12)
    fleet.advance(4.0)
    for v in team:  # all of them flew the climb (each on its own grid)
        assert abs(float(v.x[X.PZ]) - (v.vehicle.ground_z_m + 2.0)) < 0.1
        assert v.commander.mode is Mode.HOLD or v.commander.mode is Mode.TAKEOFF
    v = team[3]
    v.commander.offboard_setpoint(Setpoint(position_m=(0.0, 0.0, v.vehicle.ground_z_m + 2.0)))
    for _ in range(20):  # a setpoint stream, then OFFBOARD
        v.commander.offboard_setpoint(Setpoint(position_m=(0.0, 0.0, v.vehicle.ground_z_m + 2.0)))
        fleet.advance(0.05)
    assert v.commander.set_mode(Mode.OFFBOARD).accepted
    fleet.advance(0.05)
    while (fleet.ticks - v.phase_ticks) % 10 != 4:  # mid-slot for vehicle 3
        fleet.advance(0.001)
    t_sent = fleet.t_s
    v.commander.offboard_setpoint(Setpoint(position_m=(1.0, 0.0, v.vehicle.ground_z_m + 2.0)))
    fleet.advance(0.001)
    assert v.commander.setpoint_taken_s != pytest.approx(t_sent)  # not poked: it waits for its slot
    while (fleet.ticks - v.phase_ticks) % 10 != 4:
        fleet.advance(0.001)
    t_sent = fleet.t_s
    v.commander.offboard_setpoint(Setpoint(position_m=(1.0, 0.0, v.vehicle.ground_z_m + 2.0)))
    v.poke()
    fleet.advance(0.001)
    assert v.commander.setpoint_taken_s == pytest.approx(t_sent)  # poked: the next tick flies it


def test_fleet_arrays_refuse_vehicles_off_the_clock():
    a, b = SimVehicle(), SimVehicle()
    a.advance(0.01)
    with pytest.raises(ValueError, match="share one clock"):
        VehicleFleet([a, b])


class _Ground:
    """A ground station on one UDP socket hearing several vehicles, answering each at its address."""

    def __init__(self, port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.peers: dict[int, tuple[str, int]] = {}
        self.codec = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.codec.robust_parsing = True
        self.inbox: list = []

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            try:
                data, peer = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                if time.monotonic() >= end:
                    return
                continue
            self._take(data, peer)  # (what was read is kept, however late)
            if time.monotonic() >= end + 0.05:  # a steady stream: stop at the time asked
                return

    def drain(self) -> None:
        """Everything already queued on the socket (a lock-step sender's packets are there as
        soon as it has sent them), however long the reading takes."""
        self.sock.setblocking(False)
        try:
            while True:
                try:
                    data, peer = self.sock.recvfrom(65535)
                except BlockingIOError:
                    return
                self._take(data, peer)
        finally:
            self.sock.settimeout(0.05)

    def _take(self, data: bytes, peer) -> None:
        for msg in self.codec.parse_buffer(data) or []:
            if msg.get_type() != "BAD_DATA":
                self.peers.setdefault(msg.get_srcSystem(), peer)
                self.inbox.append(msg)

    def wait(self, kind: str, system: int, condition=lambda m: True, timeout: float = 10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for i, m in enumerate(self.inbox):
                if m.get_type() == kind and m.get_srcSystem() == system and condition(m):
                    del self.inbox[: i + 1]
                    return m
            self.inbox.clear()
            self.pump(0.1)
        return None

    def send(self, system: int, msg) -> None:
        self.sock.sendto(msg.pack(self.codec), self.peers[system])

    def close(self) -> None:
        self.sock.close()


def test_fleet_server_lockstep_vehicles_answer_on_their_own():
    ground = _Ground()
    servers = [MavlinkServer(SimVehicle(), [(UdpOutLink("127.0.0.1", ground.port, i, 1), RATES_NORMAL)],
                             system_id=i) for i in (1, 2, 3)]
    fleet = FleetServer(servers)
    try:
        for _ in range(30):
            fleet.step(0.1)
            ground.drain()
        assert set(ground.peers) == {1, 2, 3}
        assert len({ground.peers[i] for i in (1, 2, 3)}) == 3  # each from its own socket
        ground.send(2, M.MAVLink_command_long_message(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        ground.send(3, M.MAVLink_param_set_message(3, 1, b"MPC_XY_CRUISE", 7.5, M.MAV_PARAM_TYPE_REAL32))
        for _ in range(5):
            time.sleep(0.02)
            fleet.step(0.1)
        assert [s.vehicle.armed for s in servers] == [False, True, False]
        assert [s.vehicle.params["MPC_XY_CRUISE"] for s in servers] == [DEFAULTS["MPC_XY_CRUISE"]] * 2 + [7.5]
        ground.drain()
        acks = [m for m in ground.inbox if m.get_type() == "COMMAND_ACK"]
        assert [m.get_srcSystem() for m in acks] == [2]
    finally:
        fleet.close()
        ground.close()


def test_a_fleet_refuses_two_vehicles_with_one_system_id():
    servers = [MavlinkServer(SimVehicle(), [(UdpOutLink("127.0.0.1", 9, 1, 1), RATES_NORMAL)], system_id=1)
               for _ in range(2)]
    try:
        with pytest.raises(ValueError, match="distinct system ids"):
            FleetServer(servers)
    finally:
        for s in servers:
            s.close()


def _serve(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--speed", "4", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _ned_between(a, b) -> tuple[float, float]:
    n, e, _ = local_ned_from_global(b.lat * 1e-7, b.lon * 1e-7, 0.0, a.lat * 1e-7, a.lon * 1e-7, 0.0)
    return n, e


def test_serve_count_spawns_a_grid_of_independent_vehicles_over_udp():
    ground = _Ground()
    proc = _serve("--count", "4", "--spacing", "10", "--no-default-links", "--link", f"udpout:127.0.0.1:{ground.port}")
    try:
        beats = {s: ground.wait("HEARTBEAT", s, timeout=180.0 if s == 1 else 10.0) for s in (1, 2, 3, 4)}
        assert all(beats.values()), beats
        # a 2 x 2 grid 10 m apart: vehicle 2 east of 1, vehicle 3 north of 1
        pos = {s: ground.wait("GLOBAL_POSITION_INT", s) for s in (1, 2, 3, 4)}
        n, e = _ned_between(pos[1], pos[2])
        assert n == pytest.approx(0.0, abs=0.05) and e == pytest.approx(10.0, abs=0.05)
        n, e = _ned_between(pos[1], pos[3])
        assert n == pytest.approx(10.0, abs=0.05) and e == pytest.approx(0.0, abs=0.05)
        n, e = _ned_between(pos[1], pos[4])
        assert n == pytest.approx(10.0, abs=0.05) and e == pytest.approx(10.0, abs=0.05)
        for s in (1, 2, 3, 4):  # each vehicle's local frame starts where it spawned
            local = ground.wait("LOCAL_POSITION_NED", s)
            assert math.hypot(local.x, local.y) < 0.01
        # independent: one arms, one takes a parameter
        ground.send(2, M.MAVLink_command_long_message(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        assert ground.wait("COMMAND_ACK", 2, lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM) is not None
        ground.send(3, M.MAVLink_param_set_message(3, 1, b"MPC_XY_CRUISE", 7.5, M.MAV_PARAM_TYPE_REAL32))
        assert ground.wait("PARAM_VALUE", 3, lambda m: m.param_id == "MPC_XY_CRUISE").param_value == 7.5
        ground.send(4, M.MAVLink_param_request_read_message(4, 1, b"MPC_XY_CRUISE", -1))
        assert ground.wait("PARAM_VALUE", 4, lambda m: m.param_id == "MPC_XY_CRUISE").param_value == pytest.approx(
            DEFAULTS["MPC_XY_CRUISE"])
        armed = {s: bool(ground.wait("HEARTBEAT", s).base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) for s in (1, 2, 3, 4)}
        assert armed == {1: False, 2: True, 3: False, 4: False}
    finally:
        stop(proc)
        ground.close()


def test_serve_workers_share_a_fleet_between_processes_on_one_clock():
    """--workers 2: two processes, each a share of the vehicles, with the ports, the places
    and the simulated time one process would give them; each vehicle answers on its own."""
    ground = _Ground()
    instance = 140 + int(ground.port) % 25
    proc = _serve("--count", "4", "--workers", "2", "--instance", str(instance), "--gcs-port", str(ground.port),
                  "--api-port", str(free_udp_port()), "--api-mode", "normal", "--spacing", "10", "--speed", "1")
    systems = [instance + 1 + i for i in range(4)]
    try:
        for i, system in enumerate(systems):
            assert ground.wait("HEARTBEAT", system, timeout=180.0 if i == 0 else 10.0) is not None
            assert ground.peers[system][1] == 18570 + instance + i
        assert proc.stdout is not None
        banner = proc.stdout.readline()
        assert "4 vehicles" in banner and "2 worker processes" in banner, banner
        # the shares are vehicles 1-2 and 3-4: each has its place on the one grid
        pos = {s: ground.wait("GLOBAL_POSITION_INT", s) for s in systems}
        n, e = _ned_between(pos[systems[0]], pos[systems[3]])
        assert n == pytest.approx(10.0, abs=0.05) and e == pytest.approx(10.0, abs=0.05)
        # one simulated clock: the workers' clocks started at the same instant, so vehicles of
        # both say the same time since boot (at speed 1: as much as their loops keep up)
        offsets: dict[int, list[float]] = {}
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ground.inbox.clear()
            ground.pump(0.02)
            now = time.monotonic()
            for m in ground.inbox:
                if m.get_type() == "ATTITUDE":
                    offsets.setdefault(m.get_srcSystem(), []).append(now - m.time_boot_ms * 1e-3)
        assert set(offsets) == set(systems)
        started = [min(v) for v in offsets.values()]  # the least lag seen: when its clock started
        assert max(started) - min(started) < 0.15, offsets
        ground.send(systems[3], M.MAVLink_command_long_message(systems[3], 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                               1, 0, 0, 0, 0, 0, 0))
        ack = ground.wait("COMMAND_ACK", systems[3], lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        armed = {s: bool(ground.wait("HEARTBEAT", s).base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) for s in systems}
        assert armed == dict.fromkeys(systems[:3], False) | {systems[3]: True}
    finally:
        stop(proc)
        ground.close()
    assert proc.returncode == 0


def test_a_worker_that_cannot_start_stops_the_fleet_with_a_message():
    instance = 110 + free_udp_port() % 25
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 18570 + instance + 3))  # the second worker's last vehicle's
        done = subprocess.run([sys.executable, "-m", "fcu.cli", "serve", "--count", "4", "--workers", "2",
                               "--instance", str(instance), "--gcs-port", str(free_udp_port()),
                               "--api-port", str(free_udp_port()), "--duration", "30"],
                              capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert f"vehicle {instance + 4}: cannot bind local UDP port {18570 + instance + 3}" in done.stderr
    assert "Traceback" not in done.stderr
    assert "quadfcu serve:" not in done.stdout  # no banner: nothing was served


def test_serve_count_follows_px4s_port_plan():
    """Ground link to --gcs-port from 18570+N, API link to --api-port+i from 14580+N."""
    gcs = _Ground()
    instance = 170 + int(gcs.port) % 25  # away from the instances other tests or a PX4 SITL use
    api: list[_Ground] = []
    for _ in range(20):  # --api-port+i: two neighbouring free ports
        base = free_udp_port()
        try:
            api = [_Ground(base), _Ground(base + 1)]
            break
        except OSError:
            for g in api:
                g.close()
    assert len(api) == 2
    proc = _serve("--count", "2", "--instance", str(instance), "--gcs-port", str(gcs.port), "--api-port", str(base))
    try:
        for i, system in enumerate((instance + 1, instance + 2)):
            assert gcs.wait("HEARTBEAT", system, timeout=180.0) is not None
            assert gcs.peers[system][1] == 18570 + instance + i
            assert api[i].wait("HEARTBEAT", system, timeout=10.0) is not None
            assert api[i].peers[system][1] == 14580 + instance + i
            assert set(api[i].peers) == {system}  # a port for every vehicle
            # the API link runs PX4's onboard rates: ATTITUDE far faster than the ground link's 15 Hz
            api[i].inbox.clear()
            api[i].pump(1.0)
            fast = sum(1 for m in api[i].inbox if m.get_type() == "ATTITUDE")
            assert fast > 40
    finally:
        stop(proc)
        gcs.close()
        for g in api:
            g.close()


def test_api_ports_follow_px4_beyond_the_ninth_instance():
    from fcu.serve import api_port

    assert [api_port(i) for i in (0, 1, 8, 9, 10, 150)] == [14540, 14541, 14548, 14549, 14549, 14549]


def test_spawn_file_gives_each_vehicle_its_place_heading_flavor_and_parameters(tmp_path):
    (tmp_path / "slow.params").write_text("MPC_XY_CRUISE 2.5\n")
    spawn = tmp_path / "fleet.toml"
    spawn.write_text(
        '[[vehicle]]\nheading_deg = 90.0\n\n'
        '[[vehicle]]\nnorth_m = -5.0\neast_m = 20.0\nflavor = "ardupilot"\nparams = "slow.params"\n'
    )
    ground = _Ground()
    proc = _serve("--spawn", str(spawn), "--no-default-links", "--link", f"udpout:127.0.0.1:{ground.port}")
    try:
        one = ground.wait("HEARTBEAT", 1, timeout=180.0)
        two = ground.wait("HEARTBEAT", 2)
        assert one.autopilot == M.MAV_AUTOPILOT_PX4 and two.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        att = ground.wait("ATTITUDE", 1)
        assert att.yaw == pytest.approx(math.pi / 2, abs=1e-3)  # heading 90 deg: east
        assert ground.wait("ATTITUDE", 2).yaw == pytest.approx(0.0, abs=1e-3)
        n, e = _ned_between(ground.wait("GLOBAL_POSITION_INT", 1), ground.wait("GLOBAL_POSITION_INT", 2))
        assert n == pytest.approx(-5.0, abs=0.05) and e == pytest.approx(20.0, abs=0.05)
        for system, value in ((1, DEFAULTS["MPC_XY_CRUISE"]), (2, 2.5)):
            ground.send(system, M.MAVLink_param_request_read_message(system, 1, b"MPC_XY_CRUISE", -1))
            got = ground.wait("PARAM_VALUE", system, lambda m: m.param_id == "MPC_XY_CRUISE")
            assert got is not None and got.param_value == pytest.approx(value)
    finally:
        stop(proc)
        ground.close()


@pytest.mark.parametrize(("args", "text", "message"), [
    (["--count", "0"], None, "--count 0: must be within 1-200"),
    (["--count", "2", "--link", "serial:/dev/null:57600"], None, "one device cannot serve a fleet"),
    (["--spawn", "{spawn}"], '[[vehicle]]\nnorth = 1.0\n', "vehicle 1: unknown key 'north'"),
    (["--spawn", "{spawn}"], '[[vehicle]]\n[[vehicle]]\nflavor = "inav"\n', "vehicle 2: flavor 'inav' is not one of"),
    (["--spawn", "{spawn}"], '[[vehicle]]\neast_m = "far"\n', "east_m must be a finite number"),
    (["--spawn", "{spawn}"], 'speed = 3\n', "unknown table or key 'speed'"),
    (["--spawn", "{spawn}"], '[[vehicle]\n', "not TOML"),
    (["--spawn", "{spawn}", "--count", "3"], '[[vehicle]]\n', "the spawn file"),
    (["--count", "5", "--instance", "199"], None, "above 200"),
    (["--count", "2", "--workers", "3"], None, "--workers 3: more processes than the 2 vehicles"),
    (["--count", "2", "--workers", "two"], None, "--workers 'two': expected a number or 'auto'"),
])
def test_bad_fleet_options_are_refused_with_a_message(tmp_path, args, text, message):
    spawn = tmp_path / "spawn.toml"
    if text is not None:
        spawn.write_text(text)
    args = [a.replace("{spawn}", str(spawn)) for a in args]
    done = subprocess.run([sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link",
                           "udpout:127.0.0.1:9", *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr
    assert "Traceback" not in done.stderr


def test_fleet_commanders_at_50_hz_update_every_20_ms_and_streams_keep_10_ms():
    ground = _Ground()
    servers = [MavlinkServer(SimVehicle(), [(UdpOutLink("127.0.0.1", ground.port, i, 1), {"ATTITUDE": 100.0})],
                             system_id=i) for i in (1, 2)]
    fleet = FleetServer(servers, stagger=True, slot_ticks=20)
    updates = []
    for s in servers:
        cmd = s.vehicle.commander
        original = cmd.update

        def counted(st, original=original, system=s.system_id):
            updates.append((system, round(st.t_s * 1000)))
            return original(st)

        cmd.update = counted  # type: ignore[method-assign]
    try:
        fleet.step(1.0)
        ground.drain()  # (a lock-step step: its packets are all there; a wall-clock read could stop early under load)
        for system, phase in ((1, 0), (2, 1)):
            times = [t for s, t in updates if s == system]
            assert len(times) == 50  # 50 Hz
            assert all(t % 20 == phase for t in times)
            attitude = [m for m in ground.inbox if m.get_type() == "ATTITUDE" and m.get_srcSystem() == system]
            assert len(attitude) >= 95  # 100 Hz streams still go out every 10 ms
    finally:
        fleet.close()
        ground.close()


@pytest.mark.parametrize("count", [None, 3])
def test_serve_says_what_its_links_carried_at_exit(count):
    """At exit, each link's counts on stderr (a fleet: the totals of all its links), the
    messages sent being those that arrived."""
    ground = _Ground()
    fleet = ["--count", str(count), "--workers", "1", "--instance", str(60 + int(ground.port) % 40)] if count else []
    done = subprocess.run([sys.executable, "-m", "fcu.cli", "serve", "--speed", "4", "--duration", "2",
                           "--no-default-links", "--link", f"udpout:127.0.0.1:{ground.port}", *fleet],
                          capture_output=True, text=True, timeout=180)
    try:
        ground.pump(0.3)
        arrived = len(ground.inbox)
    finally:
        ground.close()
    assert done.returncode == 0, done.stderr
    pattern = (rf"quadfcu serve: systems \d+-\d+, {count} links: 0 received, (\d+) sent" if count else
               rf"quadfcu serve: udpout:127\.0\.0\.1:{ground.port}: 0 received, (\d+) sent")
    said = re.search(pattern, done.stderr)
    assert said is not None, done.stderr
    assert int(said.group(1)) == arrived > 0


def _stream_times(server, seconds: float) -> dict[str, list[int]]:
    """Step ``server`` (lock-step) and read back when each message type left: the simulated ms."""
    from pymavlink.dialects.v20 import ardupilotmega as apm

    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.setblocking(False)
    server.links[0].remote = ground.getsockname()
    codec = apm.MAVLink(None)
    times: dict[str, list[int]] = {}
    try:
        for _ in range(int(round(seconds / 0.01))):
            server.step(0.01)
            t_ms = int(round(server.vehicle.t_s * 1000))
            while True:
                try:
                    data = ground.recv(65535)
                except BlockingIOError:
                    break
                for msg in codec.parse_buffer(data) or []:
                    times.setdefault(msg.get_type(), []).append(t_ms)
    finally:
        ground.close()
    return times


@pytest.mark.parametrize("phase_s", [0.0, 0.37])
def test_a_vehicles_streams_keep_their_rates_at_its_offset_and_fall_due_together(phase_s):
    """A stream of interval I sends its first message at once (the first 10 ms slot), then every
    I from there, shifted once by the vehicle's offset modulo I; the heartbeat likewise each
    second. The rates are the stream table's."""
    from fcu.mavlink.links import UdpOutLink
    from fcu.mavlink.server import MavlinkServer
    from fcu.mavlink.telemetry import RATES_NORMAL
    from fcu.vehicle.simvehicle import SimVehicle

    server = MavlinkServer(SimVehicle(), [(UdpOutLink("127.0.0.1", 9, 1, 1), dict(RATES_NORMAL))], system_id=1)
    server.stream_phase_s = phase_s
    try:
        times = _stream_times(server, 4.0)
    finally:
        server.close()
    offset_ms = round(phase_s * 1000)
    assert times["HEARTBEAT"][:4] == [10, 1010 + offset_ms, 2010 + offset_ms, 3010 + offset_ms]
    for name in ("SYS_STATUS", "SYSTEM_TIME", "HIGHRES_IMU"):  # 1 Hz: with the heartbeat, one datagram
        assert times[name][:4] == times["HEARTBEAT"][:4], name
    assert times["GLOBAL_POSITION_INT"][:3] == [10, 210 + offset_ms % 200, 410 + offset_ms % 200]  # 5 Hz
    for name, hz in (("ATTITUDE", 15.0), ("GLOBAL_POSITION_INT", 5.0), ("SYS_STATUS", 1.0)):
        sent = times[name]
        assert abs(len(sent) - 4.0 * hz) <= 1, (name, len(sent))


def test_a_real_time_fleet_gives_ten_vehicles_each_stream_offset():
    from fcu.mavlink.fleet import FleetServer
    from fcu.mavlink.links import UdpOutLink
    from fcu.mavlink.server import MavlinkServer
    from fcu.mavlink.telemetry import RATES_NORMAL
    from fcu.vehicle.simvehicle import SimVehicle

    servers = [MavlinkServer(SimVehicle(), [(UdpOutLink("127.0.0.1", 9, 1 + i, 1), dict(RATES_NORMAL))],
                             system_id=1 + i) for i in range(25)]
    fleet = FleetServer(servers, stagger=True)
    lockstep = FleetServer([MavlinkServer(SimVehicle(), [(UdpOutLink("127.0.0.1", 9, 1, 1), {})], system_id=1)])
    try:
        offsets = [round(s.stream_phase_s * 1000) for s in fleet.servers]
        assert offsets == [0] * 10 + [10] * 10 + [20] * 5
        assert [s.vehicle.phase_ticks for s in fleet.servers[:10]] == list(range(10))  # a tick each
        assert lockstep.servers[0].stream_phase_s == 0.0  # lock-step: each vehicle as it flies alone
    finally:
        fleet.close()
        lockstep.close()
