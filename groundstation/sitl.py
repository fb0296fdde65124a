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
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from fcu.control.params import DEFAULTS, ParamSet
from fcu.mavlink.links import UdpOutLink
from fcu.mavlink.server import MavlinkServer
from fcu.mavlink.telemetry import RATES_NORMAL, RATES_ONBOARD
from fcu.vehicle.modes import Flavor
from fcu.vehicle.simvehicle import SimVehicle
from sim import scenarios
from sim.scenarios import Scenario

from .client import LOCKSTEP_EPOCH_S, Client, GroundStationError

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
            port = self.client.local_port
            assert port is not None
            link = UdpOutLink("127.0.0.1", port, self.system_id, 1)
            if lockstep:
                link.read_budget = 1 << 20  # a step handles everything sent before it
            self.server = self._server = MavlinkServer(
                self.vehicle, [(link, _rates(rates))], self.flavor,
                system_id=self.system_id, home_lla=home_lla,
                unix_clock=(lambda: LOCKSTEP_EPOCH_S + self.vehicle.t_s) if lockstep else time.time,
            )
            self._thread: threading.Thread | None = None
            if lockstep:
                self.server.send_heartbeat()  # the vehicle has booted: no simulated time passes
            else:
                SimVehicle().advance(0.01)  # the kernels loaded (or compiled) before the clock starts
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
        if self.client.get_param("SYS_FAILURE_EN") != 1:
            self.client.set_param("SYS_FAILURE_EN", 1)
        self.client.inject_failure(unit, kind, instance)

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


@contextmanager
def fleet(count: int, scenario: str | Scenario | None = None, **options) -> Iterator[Sequence[Sitl]]:
    """``count`` vehicles (system ids 1..count), each with its own client and ports."""
    if not 1 <= count <= 200:
        raise GroundStationError(f"fleet: count must be within 1-200, got {count!r}")
    vehicles: list[Sitl] = []
    try:
        for i in range(count):
            vehicles.append(Sitl(scenario, instance=i, **options))
        yield vehicles
    finally:
        for v in vehicles:
            v.close()
