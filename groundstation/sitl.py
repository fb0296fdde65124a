"""An emulator and a connected client in one process: the SITL harness for tests and the demo.

:class:`Sitl` starts a simulated vehicle (:class:`fcu.vehicle.simvehicle.SimVehicle`) with its MAVLink
server, and a :class:`groundstation.client.Client` listening on a free UDP port of the
loopback interface, which the vehicle sends to (as PX4 SITL sends to a ground station).
Every byte between them travels over real UDP sockets through pymavlink's codecs.

Telemetry streams at PX4's rates for a ground-station link (``rates="normal"``, as
QGroundControl sees them on 14550), or for an API link (``"onboard"``, as MAVSDK sees them on
14540), or a table of your own; a client can change any of them with SET_MESSAGE_INTERVAL.

Lock-step (the default): nothing runs by itself. The client's clock is the vehicle's
simulated time; :meth:`Client.advance` and every wait of the client fly the vehicle
forward, and before each advance the vehicle handles everything sent to it. A command's
answer therefore costs no simulated time, and two runs of the same script exchange the same
bytes (SYSTEM_TIME's UNIX time is derived from simulated time from a fixed epoch; no
wall-clock heartbeat thread runs).

``speed=K`` instead runs the vehicle in a thread at K times real time, the client on the
wall clock, as an external tool would see it.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, overload

from fcu.control.params import DEFAULTS, ParamSet
from fcu.frames import global_from_local_ned, yaw_flu_from_ned
from fcu.mavlink.fleet import FleetServer
from fcu.mavlink.links import UdpOutLink
from fcu.mavlink.server import MavlinkServer, warm_up
from fcu.mavlink.telemetry import RATES_NORMAL, RATES_ONBOARD
from fcu.serve import load_params_file
from fcu.vehicle.modes import Flavor
from fcu.vehicle.simvehicle import DT_S, SimVehicle
from fcu.vehicle.spawn import DEFAULT_SPACING_M, Spawn, grid
from sim import scenarios
from sim.heap import freeze_startup
from sim.scenarios import Scenario

from .client import LOCKSTEP_EPOCH_S, Client, GroundStationError, LinkTimeout

HOME_LLA = (47.397742, 8.545594, 488.0)


class Sitl:
    """One emulated vehicle and a client connected to it.

    >>> with Sitl(scenario="hover") as sitl:      # doctest: +SKIP
    ...     uav = sitl.client
    ...     uav.arm(); uav.takeoff(2.5)
    ...     uav.advance_until(lambda: uav.telemetry.position.altitude_m > 2.4, timeout_s=20)
    """

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        flavor: str | Flavor = Flavor.PX4,
        instance: int = 0,
        params: ParamSet = DEFAULTS,
        param_values: dict[str, float] | None = None,
        rates: str | dict[str, float] = "normal",
        speed: float | None = None,
        home_lla: tuple[float, float, float] = HOME_LLA,
    ) -> None:
        if isinstance(scenario, str):
            scenario = scenarios.get(scenario)
        if speed is not None and not (math.isfinite(speed) and speed > 0):
            raise GroundStationError(f"speed must be a number > 0, got {speed!r}")
        self.scenario = scenario
        self.flavor = Flavor(flavor)
        self.system_id = 1 + instance
        self.vehicle = SimVehicle(scenario, params=params) if scenario else SimVehicle(params=params)
        for name, value in (param_values or {}).items():
            self.vehicle.set_param(name, value)
        self.speed = speed
        lockstep = speed is None
        # the client listens first (the ground-station role), the vehicle sends to it
        self._server: MavlinkServer | None = None
        self.client = Client("udpin:127.0.0.1:0", clock=LockstepClock(self) if lockstep else None)
        try:
            self.server = self._server = _server_for(self.client, self.vehicle, self.system_id, self.flavor, rates,
                                                     home_lla, lockstep)
            self._thread: threading.Thread | None = None
            if lockstep:
                freeze_startup()  # (the full passes of the garbage collector: sim.heap)
                self.server.send_heartbeat()  # the vehicle has booted: no simulated time passes
            else:
                warm_up()  # the kernels loaded (or compiled) before the clock starts
                self.server.keep_alive()
                self._thread = threading.Thread(target=self.server.run, kwargs={"speed": speed},
                                                name="quadfcu vehicle", daemon=True)
                self._thread.start()
            self.client.wait_ready(timeout_s=5.0)
        except BaseException:
            self.close()
            raise

    @property
    def lockstep(self) -> bool:
        return self.speed is None

    def inject(self, unit: str, kind: str = "off", instance: int = 0) -> None:
        """Inject a failure over MAVLink (:meth:`Client.inject_failure`), allowing it first
        (SYS_FAILURE_EN 1) as a PX4 SITL test would."""
        _inject(self.client, unit, kind, instance)

    def close(self) -> None:
        if self._server is not None:
            self._server.stop()
            if self._thread is not None:
                self._thread.join(timeout=2.0)
        self.client.close()
        if self._server is not None:
            self._server.close()
            self._server = None

    def __enter__(self) -> Sitl:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _inject(client: Client, unit: str, kind: str, instance: int) -> None:
    if client.get_param("SYS_FAILURE_EN") != 1:
        client.set_param("SYS_FAILURE_EN", 1)
    client.inject_failure(unit, kind, instance)


def _server_for(client: Client, vehicle: SimVehicle, system_id: int, flavor: Flavor, rates: str | dict[str, float],
                home_lla: tuple[float, float, float], lockstep: bool) -> MavlinkServer:
    """The MAVLink server of ``vehicle``, sending to ``client``'s port from an ephemeral one."""
    port = client.local_port
    assert port is not None
    link = UdpOutLink("127.0.0.1", port, system_id, 1)
    if lockstep:
        link.read_budget = 1 << 20  # a step handles everything sent before it
    return MavlinkServer(vehicle, [(link, _rates(rates))], flavor, system_id=system_id, home_lla=home_lla,
                         unix_clock=(lambda: LOCKSTEP_EPOCH_S + vehicle.t_s) if lockstep else time.time)


def _rates(rates: str | dict[str, float]) -> dict[str, float]:
    if isinstance(rates, dict):
        return dict(rates)
    table = {"normal": RATES_NORMAL, "onboard": RATES_ONBOARD}.get(rates)
    if table is None:
        raise GroundStationError(f"rates must be 'normal', 'onboard' or a dict of message: Hz, got {rates!r}")
    return dict(table)


class LockstepClock:
    """The client's clock is the vehicle's simulated time; sleeping flies the vehicle (the
    server first handles what arrived, then flies in 10 ms chunks)."""

    lockstep = True

    def __init__(self, sitl: Sitl) -> None:
        self.sitl = sitl

    def now(self) -> float:
        return self.sitl.vehicle.t_s

    def sleep(self, seconds: float) -> None:
        server = self.sitl._server
        if server is not None:
            server.step(seconds)


#: the most vehicles of one fleet (as ``quadfcu serve --count``)
MAX_FLEET = 200
#: the commander's rate (Hz) -> its period in 1 ms ticks (:class:`fcu.vehicle.fleet.VehicleFleet`)
_SLOT_TICKS = {100: 10, 50: 20}


class FleetClient(Client):
    """The client of one vehicle of a :class:`SitlFleet`: the fleet's clock reads its
    socket and sends its periodic messages after every step of the shared clock."""

    def service(self) -> None:
        """Take in what has arrived; send what is due (heartbeat, setpoint streams)."""
        self._service()

    def next_due_s(self) -> float:
        """The clock time of this client's next periodic message."""
        return self._due()


class FleetMember:
    """One vehicle of a :class:`SitlFleet`: its client, simulated vehicle and server."""

    def __init__(self, client: FleetClient, vehicle: SimVehicle, server: MavlinkServer, spawn: Spawn,
                 home_lla: tuple[float, float, float], flavor: Flavor) -> None:
        self.client = client
        self.vehicle = vehicle
        self.server = server
        self.spawn = spawn
        #: the vehicle's home, its spawn point on the globe (deg, deg, m AMSL), and the origin of its LOCAL_NED
        self.home_lla = home_lla
        self.flavor = flavor

    @property
    def system_id(self) -> int:
        return self.server.system_id

    def inject(self, unit: str, kind: str = "off", instance: int = 0) -> None:
        """:meth:`Sitl.inject` for this vehicle."""
        _inject(self.client, unit, kind, instance)

    def __repr__(self) -> str:
        return f"<FleetMember system {self.system_id} at N {self.spawn.north_m:g} m, E {self.spawn.east_m:g} m>"


class SitlFleet(Sequence[FleetMember]):
    """``count`` emulated vehicles on one simulated clock, each with its own client.

    The vehicles are flown by one lock-step :class:`fcu.mavlink.fleet.FleetServer` (one
    compiled call per step for all of them; each flies bit for bit as it would alone in a
    :class:`Sitl`). Vehicle ``i`` has system id ``1 + instance + i`` and its own
    :class:`FleetClient` on its own free loopback UDP port. They spawn on a grid
    ``spacing_m`` apart, rows to the north, columns to the east (as ``quadfcu serve
    --count``), or where ``spawns`` (:class:`fcu.vehicle.spawn.Spawn`) says; each vehicle's
    home, and the origin of its LOCAL_NED frame, is its own spawn point.

    One clock for all: advancing any client (:meth:`Client.advance`, a command's wait) or
    the fleet (:meth:`advance`, :meth:`advance_until`) flies every vehicle, and after each
    step every client takes in what arrived for it and sends what fell due, so no
    telemetry goes stale and no socket fills up.

    >>> with SitlFleet(3) as fleet:                              # doctest: +SKIP
    ...     for uav in fleet.clients:
    ...         uav.takeoff(2.0); uav.arm()
    ...     fleet.advance_until(lambda: all(c.telemetry.position.altitude_m > 1.9 for c in fleet.clients), 20)

    ``commander_hz``: 100 (as one vehicle's, the default) or 50 (PX4's position-control
    rate, as ``serve --count`` runs a fleet: cheaper, but no longer the flight of one
    vehicle alone). ``speed=K``: the fleet runs in a thread at K times real time and the
    clients on the wall clock, as external tools would see it.
    """

    def __init__(
        self,
        count: int | None = None,
        scenario: str | Scenario | None = None,
        *,
        spawns: Sequence[Spawn] | None = None,
        spacing_m: float = DEFAULT_SPACING_M,
        flavor: str | Flavor = Flavor.PX4,
        instance: int = 0,
        params: ParamSet = DEFAULTS,
        param_values: dict[str, float] | None = None,
        rates: str | dict[str, float] = "normal",
        speed: float | None = None,
        home_lla: tuple[float, float, float] = HOME_LLA,
        commander_hz: int = 100,
    ) -> None:
        points = _fleet_spawns(count, spawns, spacing_m)
        if not (isinstance(instance, int) and 0 <= instance and instance + len(points) - 1 <= MAX_FLEET):
            raise GroundStationError(f"fleet: instance {instance!r} with {len(points)} vehicles: the instances must "
                                     f"lie within 0-{MAX_FLEET} (system ids 1-{MAX_FLEET + 1})")
        if speed is not None and not (math.isfinite(speed) and speed > 0):
            raise GroundStationError(f"fleet: speed must be a number > 0, got {speed!r}")
        if commander_hz not in _SLOT_TICKS:
            raise GroundStationError(f"fleet: commander_hz must be 100 or 50, got {commander_hz!r}")
        _rates(rates)  # a bad table is refused before any port is taken
        self.speed = speed
        lockstep = speed is None
        self.members: list[FleetMember] = []
        self.server: FleetServer | None = None
        self._thread: threading.Thread | None = None
        clients: list[FleetClient] = []
        servers: list[MavlinkServer] = []
        try:
            for index, spawn in enumerate(points):
                vehicle_flavor = spawn.flavor or Flavor(flavor)
                vehicle = _spawned_vehicle(spawn, scenario, params, param_values)
                home = global_from_local_ned(spawn.north_m, spawn.east_m, 0.0, *home_lla)
                client = FleetClient("udpin:127.0.0.1:0", clock=FleetClock(self) if lockstep else None)
                clients.append(client)
                server = _server_for(client, vehicle, 1 + instance + index, vehicle_flavor, rates, home, lockstep)
                servers.append(server)
                self.members.append(FleetMember(client, vehicle, server, spawn, home, vehicle_flavor))
            self.server = FleetServer(servers, stagger=False, slot_ticks=_SLOT_TICKS[commander_hz])
            if lockstep:
                freeze_startup()
                for server in servers:
                    server.send_heartbeat()  # the vehicles have booted: no simulated time passes
            else:
                warm_up(params, fleet=True)  # the kernels loaded (or compiled) before the clock starts
                self._thread = threading.Thread(target=self.server.run, kwargs={"speed": speed},
                                                name="quadfcu fleet", daemon=True)
                self._thread.start()
            for client in clients:
                client.wait_ready(timeout_s=5.0)
        except BaseException:
            for client in clients:
                client.close()
            if self.server is None:
                for server in servers:
                    server.close()
            self.close()
            raise

    # -- the vehicles ------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.members)

    @overload
    def __getitem__(self, index: int) -> FleetMember: ...

    @overload
    def __getitem__(self, index: slice) -> list[FleetMember]: ...

    def __getitem__(self, index: int | slice) -> FleetMember | list[FleetMember]:
        return self.members[index]

    @property
    def clients(self) -> list[FleetClient]:
        return [m.client for m in self.members]

    @property
    def vehicles(self) -> list[SimVehicle]:
        return [m.vehicle for m in self.members]

    @property
    def lockstep(self) -> bool:
        return self.speed is None

    @property
    def t_s(self) -> float:
        """The fleet's simulated time (s)."""
        return self.members[0].vehicle.t_s if self.members else 0.0

    # -- the clock ---------------------------------------------------------------------
    def step(self, seconds: float) -> None:
        """Lock-step: fly every vehicle ``seconds`` (whole 1 ms ticks, at least the
        messages sent so far handled), stopping wherever some client has a periodic
        message due, and after each stop let every client take in what arrived and send
        what is due. The clock of every :class:`FleetClient` sleeps through this."""
        server = self.server
        if server is None or not self.lockstep:
            return
        clients = [m.client for m in self.members]
        ticks = server.fleet.ticks
        end = ticks + int(round(seconds / DT_S))  # rounded as MavlinkServer.step rounds
        while True:
            due = min(c.next_due_s() for c in clients)
            # a client's message falls due at the first tick at or after its time (as with
            # one vehicle); the socket read at least every 50 ms
            stop = min(end, ticks + _MAX_STEP_TICKS, max(ticks + 1, int(round(due / DT_S))))
            server.step((stop - ticks) * DT_S)
            for client in clients:
                client.service()
            ticks = server.fleet.ticks
            if ticks >= end:
                return

    def advance(self, seconds: float) -> None:
        """Fly the whole fleet ``seconds`` (simulated time in lock-step; wall clock with ``speed``)."""
        if not (math.isfinite(seconds) and seconds >= 0):
            raise GroundStationError(f"fleet advance: seconds must be a finite number >= 0, got {seconds!r}")
        self._run_until(self.t_s + seconds if self.lockstep else time.monotonic() + seconds, None)

    def advance_until(self, condition: Callable[[], bool], timeout_s: float, what: str = "the condition") -> None:
        """Fly the fleet until ``condition()`` holds (looked at every 10 ms);
        :class:`LinkTimeout` after ``timeout_s`` (simulated seconds in lock-step)."""
        start = self.t_s if self.lockstep else time.monotonic()
        if not self._run_until(start + timeout_s, condition):
            raise LinkTimeout(f"fleet of {len(self)}: {what} did not happen within {timeout_s:g} s")

    def _run_until(self, t_goal: float, condition: Callable[[], bool] | None) -> bool:
        if not self.lockstep:
            while True:
                if condition is not None and condition():
                    return True
                if time.monotonic() >= t_goal:
                    return condition is None
                time.sleep(0.01)
        self.step(0.0)  # the vehicles handle what was sent and answer, no time passing
        while True:
            if condition is not None and condition():
                return True
            now = self.t_s
            if now >= t_goal - 1e-9:
                return condition is None
            self.step(max(min(t_goal, now + (0.01 if condition is not None else 0.05)) - now, DT_S))

    # -- the end -----------------------------------------------------------------------
    def close(self) -> None:
        """Stop the fleet and free every port (the clients' and the vehicles')."""
        if self.server is not None:
            self.server.stop()
            if self._thread is not None:
                self._thread.join(timeout=2.0)
        for member in self.members:
            member.client.close()
        if self.server is not None:
            self.server.close()
            self.server = None
        self.members = []

    def __enter__(self) -> SitlFleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: a lock-step fleet's clients read their sockets at least this often (ticks): at normal
#: rates 50 vehicles send about 125 datagrams each 50 ms, far below a receive buffer
_MAX_STEP_TICKS = 50


class FleetClock:
    """The clock of every client of a :class:`SitlFleet`: the fleet's simulated time;
    sleeping flies the whole fleet (:meth:`SitlFleet.step`)."""

    lockstep = True

    def __init__(self, fleet: SitlFleet) -> None:
        self.fleet = fleet

    def now(self) -> float:
        return self.fleet.t_s

    def sleep(self, seconds: float) -> None:
        self.fleet.step(seconds)


def _fleet_spawns(count: int | None, spawns: Sequence[Spawn] | None, spacing_m: float) -> list[Spawn]:
    if spawns is not None:
        points = list(spawns)
        if not points:
            raise GroundStationError("fleet: spawns is empty; give at least one Spawn")
        if count is not None and count != len(points):
            raise GroundStationError(f"fleet: count {count!r} but {len(points)} spawns; give one or make them agree")
    elif count is None:
        raise GroundStationError("fleet: give count (vehicles on a grid) or spawns")
    else:
        points = []
    n = len(points) if spawns is not None else count
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_FLEET:
        raise GroundStationError(f"fleet: count must be a whole number within 1-{MAX_FLEET}, got {n!r}")
    if spawns is not None:
        bad = [i for i, p in enumerate(points) if not isinstance(p, Spawn)]
        if bad:
            raise GroundStationError(f"fleet: spawns[{bad[0]}] is a {type(points[bad[0]]).__name__}, not a "
                                     "fcu.vehicle.spawn.Spawn")
        return points
    if not (math.isfinite(spacing_m) and spacing_m >= 0.0):
        raise GroundStationError(f"fleet: spacing_m must be a number >= 0, got {spacing_m!r}")
    return grid(n, spacing_m)


def _spawned_vehicle(spawn: Spawn, scenario: str | Scenario | None, params: ParamSet,
                     param_values: dict[str, float] | None) -> SimVehicle:
    """A vehicle as ``spawn`` says (its scenario, parameter file and heading over the fleet's)."""
    chosen = spawn.scenario or scenario
    if isinstance(chosen, str):
        chosen = scenarios.get(chosen)
    base = load_params_file(spawn.params, params) if spawn.params else params
    if chosen is not None:
        vehicle = SimVehicle(chosen, params=base)
    else:
        vehicle = SimVehicle(params=base, yaw_rad=yaw_flu_from_ned(math.radians(spawn.heading_deg)))
    for name, value in (param_values or {}).items():
        vehicle.set_param(name, value)
    return vehicle


def fleet(count: int, scenario: str | Scenario | None = None, **options: Any) -> SitlFleet:
    """``count`` vehicles (system ids 1..count) on one clock, each with its own client and
    ports: a :class:`SitlFleet` (a context manager, a sequence of :class:`FleetMember`)."""
    return SitlFleet(count, scenario, **options)
