"""The ground side of missions (groundstation.missions) over real UDP sockets: against the emulator in
lock-step in both flavors (round trips of the three plan types, clear, a flight to its end with pause,
resume and a skipped item, refusals with their reason), against a scripted vehicle on the wall clock
(the client's timeouts and retries), and through a lossy relay to ``quadfcu serve``."""

from __future__ import annotations

import dataclasses
import math
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from fcu.mavlink.extensions import MissionAck, MissionCurrent
from groundstation.client import Client, CommandRefused, LinkTimeout
from groundstation.missions import (
    ALL,
    FENCE,
    MISSION,
    RALLY,
    MissionProgress,
    MissionRefused,
    Missions,
    TransferTimeout,
)
from groundstation.plans import HomePosition, MissionItem, Plan, numbered, read_plan, read_wpl
from groundstation.sitl import HOME_LLA, Sitl
from sim.errors import ConfigError

from .mavclient import free_udp_port, stop

M = mavutil.mavlink
DATA = Path(__file__).parent / "data"
FLAVORS = ["px4", "ardupilot"]
HOME_LAT, HOME_LON, HOME_AMSL = HOME_LLA
M_PER_DEG = 111_195.0


def at(north_m: float, east_m: float, alt_m: float, command: int = M.MAV_CMD_NAV_WAYPOINT) -> MissionItem:
    """An item at a point of the local frame around the emulator's home, ``alt_m`` above home."""
    lat = HOME_LAT + north_m / M_PER_DEG
    lon = HOME_LON + east_m / (M_PER_DEG * math.cos(math.radians(HOME_LAT)))
    return MissionItem.from_deg(command, lat, lon, alt_m, params=(0.0, 0.0, 0.0, math.nan))


def square_plan(side_m: float = 10.0, alt_m: float = 5.0) -> Plan:
    """Take off, three corners of a square, land where it is: about 20 s of flight."""
    land = MissionItem.from_deg(M.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, params=(0.0, 0.0, 0.0, math.nan))
    items = [at(0, 0, alt_m, M.MAV_CMD_NAV_TAKEOFF), at(side_m, 0, alt_m), at(side_m, side_m, alt_m),
             at(0, side_m, alt_m), land]
    return Plan(numbered(items), home=HomePosition(HOME_LAT, HOME_LON, HOME_AMSL))


def _speed(c: Client) -> float:
    p = c.telemetry.position
    return math.inf if p is None else math.hypot(p.north_m_s, p.east_m_s, p.down_m_s)


# ------------------------------------------------------------------------------ against the emulator, lock-step


@pytest.mark.parametrize("flavor", FLAVORS)
def test_a_plan_and_a_wpl_file_go_up_and_come_back_the_same(flavor):
    plan = read_plan(DATA / "sample.plan")
    assert len(plan.mission) == 15 and len(plan.fence) == 5 and len(plan.rally) == 2
    with Sitl(flavor=flavor) as sitl:
        c = sitl.client
        missions = Missions(c)
        missions.upload_plan(plan)
        assert sitl.vehicle.t_s == 0.0  # lock-step: the whole transfer took no simulated time
        back = missions.download_plan()
        assert back.mission == plan.mission and back.fence == plan.fence and back.rally == plan.rally
        assert back.home == HomePosition(HOME_LAT, HOME_LON, HOME_AMSL)
        assert back.firmware_type == c.autopilot
        raw = missions.download(MISSION)
        if flavor == "ardupilot":  # home at seq 0, as it is now; DO_JUMP targets one later
            assert len(raw) == 16 and raw[0].command == M.MAV_CMD_NAV_WAYPOINT
            assert (raw[0].lat_deg, raw[0].lon_deg, raw[0].z) == pytest.approx((HOME_LAT, HOME_LON, HOME_AMSL))
            assert raw[14].command == M.MAV_CMD_DO_JUMP and raw[14].param1 == 2
            assert missions.opaque_ids == {MISSION: 0, FENCE: 0, RALLY: 0}  # ArduPilot sends none
        else:
            assert len(raw) == 15 and raw[13].param1 == 1
            ids = dict(missions.opaque_ids)
            assert all(ids[k] for k in (MISSION, FENCE, RALLY)) and len(set(ids.values())) == 3
            progress = missions.refresh()  # MISSION_CURRENT carries the same ids in its extension
            assert (progress.mission_id, progress.fence_id, progress.rally_points_id) == (ids[0], ids[1], ids[2])
            assert missions.upload(plan.rally, RALLY) == ids[RALLY]  # the same plan keeps its id
        progress = missions.refresh()
        assert (progress.total, progress.state) == (15, "NOT_STARTED")
        # a QGC WPL 110 file (its home at item 0) replaces the mission only
        wpl = read_wpl(DATA / "sample.waypoints")
        missions.upload_plan(wpl, fence=False, rally=False)
        back = missions.download_plan()
        assert back.mission == wpl.mission and back.fence == plan.fence and back.rally == plan.rally


@pytest.mark.parametrize("flavor", FLAVORS)
def test_clear_one_type_then_all(flavor):
    with Sitl(flavor=flavor) as sitl:
        missions = Missions(sitl.client)
        plan = read_plan(DATA / "sample.plan")
        missions.upload_plan(plan)
        missions.clear(FENCE)
        assert missions.download(FENCE) == ()
        assert missions.download_plan().mission == plan.mission and missions.download(RALLY) != ()
        missions.upload(plan.fence, FENCE)
        missions.upload((), RALLY)  # an empty upload clears too
        assert missions.download(RALLY) == () and missions.download(FENCE) != ()
        missions.clear(ALL)
        back = missions.download_plan()
        assert back.mission == back.fence == back.rally == ()
        assert len(missions.download(MISSION)) == (1 if flavor == "ardupilot" else 0)  # ArduPilot keeps home
        assert missions.refresh().state == "NO_MISSION"


@pytest.mark.parametrize("by_mode", [False, True], ids=["commands", "modes"])
@pytest.mark.parametrize("flavor", FLAVORS)
def test_fly_a_mission_with_a_pause_and_a_skipped_item_to_its_end(flavor, by_mode):
    """Started disarmed (the mission begins at arming), paused after the first corner and resumed,
    the second corner skipped with set_current: the reached items and the states say so, and the
    vehicle lands at the end."""
    with Sitl(flavor=flavor) as sitl:
        c = sitl.client
        missions = Missions(c)
        missions.upload_plan(square_plan())
        states: list[str] = []
        missions.on_progress(lambda p: states.append(p.state) if not states or states[-1] != p.state else None)
        missions.start(by_mode=by_mode)
        assert c.telemetry.mode == ("MISSION" if flavor == "px4" else "AUTO")
        first = missions.progress.first_seq
        assert first == (1 if flavor == "ardupilot" else 0)
        c.arm()
        c.advance_until(lambda: first + 1 in missions.progress.reached, 60, "the first corner")
        missions.pause(by_mode=by_mode)
        c.advance(4.0)
        p = missions.progress
        assert p.state == "PAUSED" and p.seq == first + 2 and _speed(c) < 0.2  # holding, short of corner 2
        assert c.telemetry.mode == "LOITER"
        missions.resume(by_mode=by_mode)
        c.advance(0.5)
        assert missions.progress.state == "ACTIVE"
        missions.set_current(first + 3, by_command=by_mode)  # skip corner 2
        assert missions.progress.seq == first + 3
        done = missions.wait_finished(120)
        assert done.finished and done.state == "COMPLETE" and done.number == done.total == 5
        assert done.reached == (first, first + 1, first + 3, first + 4)
        assert states[:2] == ["NOT_STARTED", "ACTIVE"] or states[:1] == ["ACTIVE"]
        assert "PAUSED" in states and states[-1] == "COMPLETE"
        c.advance_until(lambda: not c.telemetry.armed, 30, "the disarm after landing")
        assert c.telemetry.position.altitude_m < 0.1
        assert missions.progress.finished  # still, until the next start
        missions.start(by_mode=by_mode)  # a finished mission starts again from its first item
        assert not missions.progress.finished and missions.progress.reached == ()


@pytest.mark.parametrize("flavor", FLAVORS)
def test_refusals_raise_the_result_and_the_vehicles_reason(flavor):
    plan = read_plan(DATA / "sample.plan")
    with Sitl(flavor=flavor) as sitl:
        c = sitl.client
        missions = Missions(c)
        with pytest.raises(CommandRefused, match="no mission uploaded"):
            missions.start()
        missions.upload_plan(plan)
        bad = list(plan.mission)
        bad[3] = dataclasses.replace(bad[3], frame=M.MAV_FRAME_LOCAL_NED)
        with pytest.raises(MissionRefused) as refused:
            missions.upload_plan(dataclasses.replace(plan, mission=numbered(bad)))
        e = refused.value
        assert e.result == M.MAV_MISSION_UNSUPPORTED_FRAME and e.mission_type == MISSION
        seq = 4 if flavor == "ardupilot" else 3  # the vehicle's numbering: ArduPilot's home is item 0
        assert str(e).startswith("upload of the mission: UNSUPPORTED_FRAME (")
        assert f"mission item {seq} (NAV_WAYPOINT): frame LOCAL_NED is not supported" in e.reason
        assert "previous plan stays" in e.reason and e.reason.count("mission upload refused") == 1
        assert missions.download_plan().mission == plan.mission  # it does: the vehicle has the old one
        with pytest.raises(MissionRefused) as refused:
            missions.upload(numbered([at(0, 0, 5)] * 2001))
        assert refused.value.result == M.MAV_MISSION_NO_SPACE and "at most 2000" in refused.value.reason
        with pytest.raises(MissionRefused) as refused:
            missions.upload(numbered(plan.mission[:2], FENCE), FENCE)
        assert refused.value.result == M.MAV_MISSION_UNSUPPORTED and "NAV_TAKEOFF" in str(refused.value)
        with pytest.raises(MissionRefused, match=r"set current item 99 of the mission: refused \(mission: no item 99"):
            missions.set_current(99)
        with pytest.raises(CommandRefused, match=r"DENIED.*no item 99"):
            missions.set_current(99, by_command=True)
        with pytest.raises(CommandRefused, match=r"DO_PAUSE_CONTINUE: .*disarmed"):
            missions.pause()
        with pytest.raises(ConfigError, match=r"mission\[1\]: seq 5"):
            missions.upload([plan.mission[0], plan.mission[5]])  # not numbered: refused before sending


def test_a_start_without_a_mission_is_refused_in_mission_mode_too():
    """A mission cleared in flight leaves the vehicle in mission mode: MAV_CMD_MISSION_START is
    refused there too, as PX4 refuses it whenever its mission is not valid."""
    with Sitl() as sitl:
        missions = Missions(sitl.client)
        missions.upload_plan(square_plan())
        missions.start()
        missions.clear()
        assert missions.refresh().state == "NO_MISSION" and sitl.client.telemetry.mode == "MISSION"
        with pytest.raises(CommandRefused, match="no mission uploaded"):
            missions.start()


# ------------------------------------------------------------------------------ a scripted vehicle, wall clock


class ScriptedVehicle:
    """The vehicle's side of the mission protocol played by hand with pymavlink, so that a test
    decides which request is "lost" (not sent) and when."""

    def __init__(self, client_port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{client_port}", source_system=1,
                                               source_component=1, dialect="common")
        self.got: list[Any] = []  # every mission message from the ground, in order

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_STANDBY)
        # an old autopilot: no MAV_PROTOCOL_CAPABILITY_MISSION_INT, so a MISSION_REQUEST wants MISSION_ITEM
        self.conn.mav.autopilot_version_send(M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, 0, 0, 0, 0, [0] * 8, [0] * 8,
                                             [0] * 8, 0, 0, 0)

    def expect(self, kind: str, timeout: float = 2.0) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type().startswith("MISSION"):
                self.got.append(msg)
                if msg.get_type() == kind:
                    return msg
        raise AssertionError(f"no {kind} within {timeout} s; got {[m.get_type() for m in self.got]}")

    def quiet(self, seconds: float) -> list[str]:
        """What the ground sent (mission messages) while the vehicle said nothing for ``seconds``."""
        end, seen = time.monotonic() + seconds, []
        while (left := end - time.monotonic()) > 0:
            msg = self.conn.recv_match(blocking=True, timeout=left)
            if msg is not None and msg.get_type().startswith("MISSION"):
                self.got.append(msg)
                seen.append(f"{msg.get_type()} {getattr(msg, 'seq', '')}".strip())
        return seen

    def request(self, seq: int, legacy: bool = False) -> None:
        send = self.conn.mav.mission_request_send if legacy else self.conn.mav.mission_request_int_send
        send(255, 190, seq, MISSION)

    def close(self) -> None:
        self.conn.close()


@contextmanager
def scripted() -> Iterator[tuple[ScriptedVehicle, Client]]:
    client = Client("udpin:127.0.0.1:0")
    assert client.local_port is not None
    vehicle = ScriptedVehicle(client.local_port)
    try:
        vehicle.heartbeat()
        client.wait_heartbeat(5.0)
        yield vehicle, client
    finally:
        vehicle.close()
        client.close()


class Background:
    """``work()`` in a thread; :meth:`result` its value or its exception."""

    def __init__(self, work: Callable[[], Any]) -> None:
        self.value: Any = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, args=(work,), daemon=True)
        self.thread.start()

    def _run(self, work: Callable[[], Any]) -> None:
        try:
            self.value = work()
        except BaseException as exc:  # handed to the test thread
            self.error = exc

    def result(self, timeout: float = 5.0) -> Any:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "still running"
        if self.error is not None:
            raise self.error
        return self.value


ITEMS = numbered([at(0, 0, 5, M.MAV_CMD_NAV_TAKEOFF), at(10, 0, 5), at(10, 10, 5), at(0, 10, 5)])


def test_a_dropped_request_is_recovered_by_the_clients_retry():
    """The request for item 0 and, later, the one for item 3 are lost (the vehicle does not send
    them): the client says MISSION_COUNT again, then item 2 again, and the vehicle, taking that for a
    duplicate, asks for item 3. A legacy MISSION_REQUEST is answered with MISSION_ITEM."""
    with scripted() as (vehicle, client):
        missions = Missions(client, timeout_s=0.3, item_timeout_s=0.1)
        upload = Background(lambda: missions.upload(ITEMS))
        vehicle.expect("MISSION_COUNT")  # lost: no request
        t0 = time.monotonic()
        assert vehicle.expect("MISSION_COUNT").count == 4  # the client's retry
        assert time.monotonic() - t0 > 0.2
        vehicle.conn.mav.mission_request_int_send(254, 190, 3, MISSION)  # to another ground station: not ours
        vehicle.request(0)
        assert vehicle.expect("MISSION_ITEM_INT").seq == 0
        vehicle.request(1, legacy=True)
        item = vehicle.expect("MISSION_ITEM")
        assert item.seq == 1 and (item.x, item.y) == pytest.approx((ITEMS[1].lat_deg, ITEMS[1].lon_deg), abs=1e-6)
        vehicle.request(2)
        assert vehicle.expect("MISSION_ITEM_INT").seq == 2
        repeat = vehicle.expect("MISSION_ITEM_INT", timeout=1.0)  # the request for 3 is lost
        assert repeat.seq == 2
        vehicle.request(3)
        last = vehicle.expect("MISSION_ITEM_INT")
        assert last.seq == 3 and (last.x, last.y, last.z) == (ITEMS[3].x, ITEMS[3].y, ITEMS[3].z)
        vehicle.conn.mav.send(MissionAck(255, 190, M.MAV_MISSION_ACCEPTED, MISSION, 77))
        assert upload.result() == 77
        assert [m.get_type() for m in vehicle.got].count("MISSION_COUNT") == 2


def test_progress_from_mission_current_and_item_reached():
    with scripted() as (vehicle, client):
        missions = Missions(client)
        seen: list[MissionProgress] = []
        missions.on_progress(seen.append)
        vehicle.conn.mav.send(MissionCurrent(3, 9, M.MISSION_STATE_ACTIVE, 1, 11, 0, 33))  # the ids: extensions
        vehicle.conn.mav.mission_item_reached_send(2)
        client.advance_until(lambda: len(seen) == 2, 2.0)
        assert seen[-1] == missions.progress == MissionProgress(
            seq=3, total=9, state="ACTIVE", in_mission_mode=True, reached=(2,), mission_id=11, rally_points_id=33)
        assert not missions.progress.finished and missions.progress.summary() == "item 3 (4/9), ACTIVE, last reached 2"
        # an autopilot that sends no MISSION_STATE (0): finished when the last item is reached (MAVSDK's rule)
        vehicle.conn.mav.mission_current_send(8, 9, 0, 0)
        client.advance_until(lambda: missions.progress.seq == 8, 2.0)
        assert missions.progress.state == "UNKNOWN" and missions.progress.in_mission_mode is None
        assert not missions.progress.finished
        vehicle.conn.mav.mission_item_reached_send(8)
        assert missions.wait_finished(2.0).reached == (2, 8)
        vehicle.conn.mav.send(MissionCurrent(8, 9, M.MISSION_STATE_PAUSED, 2))
        client.advance_until(lambda: missions.progress.state == "PAUSED", 2.0)
        assert not missions.progress.finished and missions.progress.in_mission_mode is False
        assert MissionProgress(seq=2, total=5, state="COMPLETE").finished


def test_retries_run_out_with_an_error_naming_the_item():
    with scripted() as (vehicle, client):
        missions = Missions(client, timeout_s=0.1, item_timeout_s=0.3, retries=2)
        upload = Background(lambda: missions.upload(ITEMS))
        assert vehicle.quiet(0.6).count("MISSION_COUNT") == 3  # a vehicle that never answers
        with pytest.raises(TransferTimeout, match="no request for item 0 after 3 MISSION_COUNT"):
            upload.result()
        # a vehicle that never receives item 1: it asks again every 0.1 s (its timeout, shorter than the client's)
        upload = Background(lambda: missions.upload(ITEMS))
        vehicle.expect("MISSION_COUNT")
        vehicle.request(0)
        vehicle.expect("MISSION_ITEM_INT")
        for _ in range(4):
            vehicle.request(1)
            upload.thread.join(0.1)
        with pytest.raises(TransferTimeout, match="item 1 asked for 4 times: the vehicle does not receive it; "
                                                  "cancelled") as timeout:
            upload.result()
        assert isinstance(timeout.value, LinkTimeout)
        cancel = vehicle.expect("MISSION_ACK")
        assert cancel.type == M.MAV_MISSION_OPERATION_CANCELLED and cancel.mission_type == MISSION
        # a download whose items stop coming
        download = Background(lambda: missions.download(FENCE))
        assert vehicle.expect("MISSION_REQUEST_LIST").mission_type == FENCE
        vehicle.conn.mav.mission_count_send(255, 190, 3, FENCE)
        assert vehicle.expect("MISSION_REQUEST_INT").seq == 0
        with pytest.raises(TransferTimeout, match="download of the fence: no item 0 of 3 after 3 requests"):
            download.result()
        assert vehicle.expect("MISSION_ACK").type == M.MAV_MISSION_OPERATION_CANCELLED


# ------------------------------------------------------------------------------ a lossy link to quadfcu serve


class LossyRelay:
    """UDP between a vehicle (sending to :attr:`port`) and a client listening on ``client_port``;
    a datagram is dropped when ``drop(direction, msg)`` says so ("down": from the vehicle)."""

    def __init__(self, client_port: int, drop: Callable[[str, Any], bool]) -> None:
        self.drop = drop
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self.client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_side.bind(("127.0.0.1", 0))
        self.port = self.vehicle_side.getsockname()[1]
        self.client = ("127.0.0.1", client_port)
        self.vehicle: tuple[str, int] | None = None
        self.dropped: list[str] = []
        self.parsers = {"down": M.MAVLink(None), "up": M.MAVLink(None)}
        self.stopping = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stopping:
            ready, _, _ = select.select([self.vehicle_side, self.client_side], [], [], 0.05)
            for sock in ready:
                data, sender = sock.recvfrom(65536)
                direction = "down" if sock is self.vehicle_side else "up"
                if direction == "down":
                    self.vehicle = sender
                messages = self.parsers[direction].parse_buffer(data) or []
                if any(self.drop(direction, m) for m in messages):
                    self.dropped.extend(f"{direction} {m.get_type()} {getattr(m, 'seq', '')}".strip() for m in messages)
                elif direction == "down":
                    self.client_side.sendto(data, self.client)
                elif self.vehicle is not None:
                    self.vehicle_side.sendto(data, self.vehicle)

    def close(self) -> None:
        self.stopping = True
        self.thread.join(1.0)
        self.vehicle_side.close()
        self.client_side.close()


@contextmanager
def relayed(drop: Callable[[str, Any], bool], speed: float = 5.0) -> Iterator[tuple[Client, LossyRelay]]:
    """``quadfcu serve`` sending to a lossy relay in front of a client (the wall clock)."""
    port = free_udp_port()
    client = Client(f"udpin:127.0.0.1:{port}")
    relay = LossyRelay(port, drop)
    vehicle = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link",
                                f"udpout:127.0.0.1:{relay.port}", "--speed", str(speed)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        client.wait_heartbeat(30.0)
        yield client, relay
    finally:
        stop(vehicle)
        relay.close()
        client.close()


def test_a_lossy_link_to_quadfcu_serve_loses_nothing():
    """Every sixth request and item lost, both ways (not the final MISSION_ACK: see the test below):
    the plan still goes up and comes back whole."""
    seen = {"up": 0, "down": 0}

    def every_sixth(direction: str, msg: Any) -> bool:
        if msg.get_type() not in ("MISSION_REQUEST_INT", "MISSION_ITEM_INT"):
            return False
        seen[direction] += 1
        return seen[direction] % 6 == 0

    plan = read_plan(DATA / "sample.plan")
    with relayed(every_sixth) as (client, relay):
        missions = Missions(client, item_timeout_s=0.1)
        missions.upload_plan(plan)
        back = missions.download_plan()
    assert back.mission == plan.mission and back.fence == plan.fence and back.rally == plan.rally
    dropped = " ".join(relay.dropped)  # every kind was lost at least once
    for lost in ("down MISSION_REQUEST_INT", "up MISSION_ITEM_INT", "up MISSION_REQUEST_INT", "down MISSION_ITEM_INT"):
        assert lost in dropped, relay.dropped


def test_a_lost_final_ack_is_sent_again_for_the_repeated_last_item():
    """The final MISSION_ACK is lost; the ground station sends the last item again and gets the
    same ACK again, as PX4 answers it."""
    dropped = []

    def first_ack(direction: str, msg: Any) -> bool:
        if direction == "down" and msg.get_type() == "MISSION_ACK" and not dropped:
            dropped.append(msg)
            return True
        return False

    with relayed(first_ack) as (client, _):
        Missions(client, item_timeout_s=0.1).upload(ITEMS)  # the client sends item 3 again; no answer comes


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_qgroundcontrols_sample_plan_uploads_and_flies(flavor):
    """The plan written from QGroundControl's documented schema (tests/data/sample.plan: takeoff,
    waypoints with hold, radius and yaw, a speed change, a photo, a survey with camera triggers,
    a DO_JUMP, RTL; an inclusion polygon and an exclusion circle; two rally points) is uploaded
    whole and flown to the end: every item done once or as its jump says, home again."""
    plan = read_plan(Path(__file__).parent / "data" / "sample.plan")
    with Sitl(flavor=flavor, rates="onboard") as sitl:
        uav = sitl.client
        missions = Missions(uav)
        missions.upload_plan(plan)
        reached: list[int] = []
        uav.subscribe("MISSION_ITEM_REACHED", lambda m: reached.append(m.seq))
        missions.start()
        if flavor == "ardupilot":
            uav.arm()
        uav.advance_until(lambda: not sitl.vehicle.armed and len(reached) > 3, 900, "the mission, the return, landing")
        first = 1 if flavor == "ardupilot" else 0
        mission = [seq - first for seq in reached]
        jump = next(it for it in plan.mission if it.command == mavutil.mavlink.MAV_CMD_DO_JUMP)
        target, repeats = int(jump.param1), int(jump.param2)
        rtl = len(plan.mission) - 1
        once = list(range(0, jump.seq + 1))
        again = list(range(target, jump.seq + 1)) * repeats
        assert mission == once + again + list(range(jump.seq + 1, rtl)), reached  # no reach for the final RTL
        # the return went to the closest of home and the rally points, and landed there
        places = [(0.0, 0.0)] + [sitl.server.ctx.nwu_from_lla(r.lat_deg, r.lon_deg, 488.0)[:2] for r in plan.rally]
        x, y, _ = sitl.vehicle.position_m
        assert min(math.hypot(x - px, y - py) for px, py in places) < 1.0, (x, y, places)
        text = " ".join(uav.recent_texts(0.0))
        assert "passed to the payload" in text and "geofence" not in text
