"""The lock-step fleet harness (``groundstation.sitl.SitlFleet``, the ``sitl_fleet``
fixture): many vehicles on one clock over real UDP sockets, each flying as it would alone."""

from __future__ import annotations

import math
import re
import socket
from pathlib import Path

import numpy as np
import pytest

from fcu.frames import local_ned_from_global
from fcu.vehicle.spawn import Spawn
from groundstation.client import GroundStationError, LinkTimeout, Setpoint
from groundstation.record import Recorder
from groundstation.sitl import Sitl, SitlFleet

DOC = Path(__file__).resolve().parents[1] / "docs" / "testing.md"


def _track(client, kind: str = "LOCAL_POSITION_NED") -> list[tuple]:
    """Every ``kind`` the client takes in from now on, as a tuple of its fields."""
    seen: list[tuple] = []
    client.subscribe(kind, lambda m: seen.append(tuple(m.to_dict().items())))
    return seen


def _script(client, altitude_m: float, t_goto_s: float, advance) -> None:
    """What the test flies with one vehicle: take off, a goto at ``t_goto_s``, then
    setpoints at 30 Hz (every 33.3 ms: between the 1 ms ticks) in OFFBOARD;
    ``advance(seconds)`` moves the clock (the fleet's or the one vehicle's)."""
    client.set_message_rate("LOCAL_POSITION_NED", 20)
    client.takeoff(altitude_m)
    client.arm()
    advance(t_goto_s)
    client.goto(2.0, 1.0, -altitude_m)
    advance(2.5)
    client.start_offboard(lambda t: Setpoint(2.0 - 0.5 * t, 1.0, -altitude_m), rate_hz=30)
    advance(1.5)


def test_a_vehicle_of_the_fleet_flies_as_it_would_alone():
    with SitlFleet(3, spacing_m=5.0) as fleet:
        member = fleet[1]
        local, glob = _track(member.client), _track(member.client, "GLOBAL_POSITION_INT")
        fleet[0].client.arm()  # a neighbour busy with its own flight meanwhile, its stream at 50 Hz
        fleet[0].client.start_offboard(Setpoint(0.0, 0.0, -3.0), rate_hz=50)
        _script(member.client, 2.0, 3.0, fleet.advance)
        fleet.advance(0.5)
        assert fleet[0].vehicle.position_m[2] > 2.5 and fleet[2].vehicle.position_m[2] < 0.05
        fleet_x = member.vehicle.x.copy()
        t_fleet = fleet.t_s
    with Sitl(instance=1, home_lla=member.home_lla) as sitl:
        alone_local, alone_glob = _track(sitl.client), _track(sitl.client, "GLOBAL_POSITION_INT")
        _script(sitl.client, 2.0, 3.0, sitl.client.advance)
        sitl.client.advance(0.5)
        assert sitl.vehicle.t_s == pytest.approx(t_fleet)
        assert np.array_equal(sitl.vehicle.x, fleet_x)  # the true state, bit for bit
    assert len(local) > 100 and local == alone_local  # the position telemetry, field for field
    assert glob == alone_glob
    assert max(dict(m)["x"] for m in local) > 1.7  # it flew the goto
    assert dict(local[-1])["x"] < 1.6  # and followed the setpoints back


def _recorded_run(tmp_path) -> list[bytes]:
    """Three vehicles (one streaming setpoints), every message both ways recorded per client."""
    with SitlFleet(3) as fleet:
        recorders = []
        for member in fleet:
            recorders.append(Recorder(tmp_path / f"vehicle-{member.system_id}"))
            member.client.attach(recorders[-1])
            member.client.set_message_rate("ATTITUDE", 50)
        fleet[0].client.takeoff(2.0)
        fleet[0].client.arm()
        fleet[1].client.arm()
        fleet[1].client.start_offboard(Setpoint(0.5, -0.5, -1.0, yaw_rad=0.4), rate_hz=25)
        fleet[2].client.advance(2.0)  # any client's clock flies them all
        fleet.advance_until(lambda: fleet[0].client.telemetry.position.altitude_m > 1.9, 10.0, "the climb")
        fleet.advance(1.0)
        for rec in recorders:
            rec.close()
        return [rec.tlog_path.read_bytes() for rec in recorders]


def test_two_fleet_runs_exchange_the_same_bytes(tmp_path):
    first = _recorded_run(tmp_path / "a")
    second = _recorded_run(tmp_path / "b")
    assert all(len(tlog) > 10_000 for tlog in first)
    assert first == second  # both directions, time stamps included, every vehicle


def test_one_clock_every_client_reads_everything_sent_to_it():
    with SitlFleet(12, rates="onboard") as fleet:  # about 420 messages/s per vehicle
        first, last = fleet[0].client, fleet[-1].client
        first.takeoff(2.0)
        first.arm()
        last.advance(1.0)  # the last vehicle's client moves the clock for all
        last.advance_until(lambda: first.telemetry.position.altitude_m > 1.5, 10.0, "the first vehicle's climb")
        fleet.advance(1.0)
        assert fleet.t_s == pytest.approx(fleet[5].client.clock.now()) and fleet.t_s > 2.0
        for member in fleet:
            client = member.client
            assert client.telemetry.attitude.time_s == pytest.approx(fleet.t_s, abs=0.011)  # none stale
            assert client.target_system == member.system_id
            stats = member.server.links[0].stats
            assert sum(client.counts.values()) == stats.sent  # every datagram read, none dropped
            assert stats.overflow == 0
        assert fleet[3].client.counts["ATTITUDE"] > 100 * (fleet.t_s - 0.5)  # 100 Hz streams kept up


def test_the_fleet_spawns_on_a_grid_with_each_vehicle_at_its_own_origin():
    with SitlFleet(4, spacing_m=10.0, home_lla=(47.4, 8.5, 500.0)) as fleet:
        assert [m.system_id for m in fleet] == [1, 2, 3, 4]
        assert len({c.local_port for c in fleet.clients}) == 4
        homes = [c.telemetry.home for c in fleet.clients]
        origin = homes[0]
        for home, (north, east) in zip(homes, [(0, 0), (0, 10), (10, 0), (10, 10)]):
            n, e, _ = local_ned_from_global(home.latitude_deg, home.longitude_deg, 0.0,
                                            origin.latitude_deg, origin.longitude_deg, 0.0)
            assert (n, e) == (pytest.approx(north, abs=0.02), pytest.approx(east, abs=0.02))
        for client in fleet.clients:  # each reports positions from where it spawned
            p = client.telemetry.position
            assert math.hypot(p.north_m, p.east_m) < 0.01


def test_spawns_give_place_heading_and_flavor_and_a_base_instance():
    spawns = [Spawn(), Spawn(north_m=-5.0, east_m=20.0, heading_deg=90.0, flavor="ardupilot")]
    with SitlFleet(spawns=spawns, instance=4, rates={"ATTITUDE": 10, "HEARTBEAT": 1,
                                                     "GLOBAL_POSITION_INT": 5}) as fleet:
        a, b = fleet.clients
        assert (a.target_system, b.target_system) == (5, 6)
        assert (a.flavor, b.flavor) == ("px4", "ardupilot")
        fleet.advance(0.3)
        assert b.telemetry.attitude.yaw_rad == pytest.approx(math.pi / 2, abs=1e-3)
        ga, gb = a.telemetry.global_position, b.telemetry.global_position
        n, e, _ = local_ned_from_global(gb.latitude_deg, gb.longitude_deg, 0.0, ga.latitude_deg, ga.longitude_deg, 0.0)
        assert n == pytest.approx(-5.0, abs=0.05) and e == pytest.approx(20.0, abs=0.05)


def test_close_frees_every_port_and_a_timeout_names_the_fleet():
    with SitlFleet(3) as fleet:
        ports = [c.local_port for c in fleet.clients]
        with pytest.raises(LinkTimeout, match=r"fleet of 3: the impossible did not happen within 0\.2 s"):
            fleet.advance_until(lambda: False, 0.2, "the impossible")
        assert fleet.t_s == pytest.approx(0.2)
    assert len(fleet) == 0
    for port in ports:
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", port))
        finally:
            probe.close()


@pytest.mark.parametrize(("args", "options", "message"), [
    ((0,), {}, "count must be a whole number within 1-200, got 0"),
    ((201,), {}, "count must be a whole number within 1-200, got 201"),
    ((), {}, "give count"),
    ((2,), {"spawns": [Spawn()]}, "count 2 but 1 spawns"),
    ((), {"spawns": []}, "spawns is empty"),
    ((), {"spawns": [(0.0, 3.0)]}, r"spawns\[0\] is a tuple"),
    ((3,), {"instance": 199}, "instance 199 with 3 vehicles"),
    ((2,), {"rates": "fast"}, "rates must be 'normal', 'onboard'"),
    ((2,), {"commander_hz": 400}, "commander_hz must be 100 or 50"),
    ((2,), {"spacing_m": -1.0}, "spacing_m must be a number >= 0"),
])
def test_bad_fleet_options_are_refused_with_a_message(args, options, message):
    with pytest.raises(GroundStationError, match=message):
        SitlFleet(*args, **options)


def test_the_fixture_gives_one_fleet_on_one_clock(sitl_fleet):
    fleet = sitl_fleet(3)
    assert isinstance(fleet, SitlFleet)
    a, b, c = fleet
    b.client.takeoff(1.5)
    b.client.arm()
    a.client.advance(6.0)
    assert b.vehicle.position_m[2] == pytest.approx(1.5, abs=0.1)
    assert c.client.telemetry.position.time_s == pytest.approx(fleet.t_s, abs=1.0)  # read along the way
    more = sitl_fleet(2)  # a second fleet of the test: the next system ids, its own clock
    assert [m.system_id for m in more] == [4, 5] and more.t_s == 0.0


def test_a_fleet_on_the_wall_clock():
    with SitlFleet(2, speed=5.0) as fleet:
        a, b = fleet.clients
        assert not a.clock.lockstep
        b.takeoff(1.5)
        b.arm()
        fleet.advance_until(lambda: b.telemetry.position.altitude_m > 1.4, 10.0, "the climb")  # wall seconds
        assert a.telemetry.position.altitude_m < 0.1 and fleet.t_s > 1.0


def test_the_docs_fleet_example_passes(sitl_fleet):
    """The example of docs/testing.md, run with this run's own sitl_fleet fixture."""
    blocks = re.findall(r"```python\n(# test_fleet_goto\.py\n.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 1, "docs/testing.md must hold exactly one '# test_fleet_goto.py' example"
    example: dict = {}
    exec(compile(blocks[0], str(DOC), "exec"), example)
    example["test_every_vehicle_flies_its_own_goto"](sitl_fleet)
