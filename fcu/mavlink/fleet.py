"""Many MAVLink vehicles served by one process on one clock (``quadfcu serve --count N``).

Each vehicle is its own :class:`~fcu.mavlink.server.MavlinkServer`: its own system id,
commander, parameters, links, streams and log. What they share is the clock and the
compiled loop: :class:`~fcu.vehicle.fleet.VehicleFleet` flies all of them with one call
per step. The per-vehicle Python runs on the 10 ms grid of simulated time (the
commander, the streams, the mission protocol's timers), and for a vehicle that received
a message at the next tick; in between, the loop only flies.

Waiting and receiving go through one selector over every link of every vehicle, so a
quiet fleet costs nothing per link and a message is handled within a millisecond.
"""

from __future__ import annotations

import selectors
import threading
import time
from collections.abc import Sequence

from ..vehicle.fleet import VehicleFleet
from ..vehicle.simvehicle import DT_S
from .links import Link
from .server import MavlinkServer


class FleetServer:
    """``servers`` (each with its own vehicle, all at the same tick) on one clock."""

    def __init__(self, servers: Sequence[MavlinkServer], stagger: bool = False, slot_ticks: int = 10) -> None:
        """``stagger``: spread the vehicles' work over the ticks of each slot; ``slot_ticks``:
        the commanders' period (:class:`~fcu.vehicle.fleet.VehicleFleet`). Streams, events
        and the log keep each vehicle's 10 ms grid."""
        if not servers:
            raise ValueError("a fleet needs at least one vehicle")
        ids = [s.system_id for s in servers]
        if len(set(ids)) != len(ids):
            raise ValueError(f"the vehicles of a fleet need distinct system ids, not {ids}")
        self.servers = list(servers)
        self.fleet = VehicleFleet([s.vehicle for s in self.servers], stagger, slot_ticks)
        # the vehicles whose 10 ms stream slots end at each tick of the clock's 10
        self._ending: list[list[MavlinkServer]] = [[] for _ in range(10)]
        for server in self.servers:
            self._ending[server.vehicle.phase_ticks % 10].append(server)
        if stagger:  # ten vehicles (a tick of the slot each) per stream offset, the offsets 10 ms apart
            for i, server in enumerate(self.servers):
                server.stream_phase_s = (i // 10 % 100) * 0.01
        self.lock = threading.RLock()  # lock-step callers and the keep-alive thread
        self._selector = selectors.DefaultSelector()
        for server in self.servers:
            for link in server.links:
                self._selector.register(link.fileno(), selectors.EVENT_READ, (server, link))
        self._stopping = False
        self._keepalive: threading.Thread | None = None

    @property
    def t_s(self) -> float:
        return self.fleet.t_s

    def __len__(self) -> int:
        return len(self.servers)

    # -- the loop ---------------------------------------------------------------------
    def _receive(self, timeout_s: float) -> list[MavlinkServer]:
        """Handle what arrived on any link, waiting up to ``timeout_s`` for something;
        returns the vehicles that received messages."""
        heard: list[MavlinkServer] = []
        for key, _ in self._selector.select(timeout_s):
            server, link = key.data
            if server.receive(link) and server not in heard:
                heard.append(server)
        for server in heard:
            server.service(1)
        return heard

    def poll(self) -> int:
        """Handle every message that has arrived (without waiting); returns how many
        vehicles heard something."""
        return len(self._receive(0.0))

    def _fly(self, ticks: int) -> None:
        """Fly ``ticks`` (up to where some vehicle's 10 ms slot ends), then the work of the
        vehicles whose slots ended: the mission protocol's timers, parameter lists, events,
        streams, the log."""
        fleet = self.fleet
        fleet.advance(ticks * DT_S)
        for server in self._ending[fleet.ticks % 10]:
            server.service()
            server.after_advance()

    def step(self, seconds: float) -> None:
        """Lock-step: handle messages, fly every vehicle ``seconds`` of simulated time in
        10 ms chunks, sending streams and events as they fall due."""
        with self.lock:
            self.poll()
            remaining = int(round(seconds / DT_S))
            while remaining > 0:
                n = min(remaining, self.fleet.ticks_to_slot_end())
                self._fly(n)
                remaining -= n
                self.poll()

    def run(self, speed: float = 1.0, duration_s: float | None = None, wall0: float | None = None) -> None:
        """Real time (speed 1) or scaled (speed K): the simulated clock follows the wall
        clock times ``speed``; messages are handled within a millisecond. ``wall0``: the
        ``time.monotonic()`` instant the clock starts from (now if None; later: waited for),
        so that fleets served by several processes keep one simulated time."""
        if wall0 is None:
            wall0 = time.monotonic()
        else:
            time.sleep(max(0.0, wall0 - time.monotonic()))
        sim0 = self.fleet.t_s
        for server in self.servers:
            server.speed = speed
        last_floor = wall0
        while not self._stopping:
            now = time.monotonic()
            goal = sim0 + speed * (now - wall0)
            if duration_s is not None and goal >= sim0 + duration_s:
                break
            while self.fleet.t_s + 0.5 * DT_S < goal and not self._stopping:
                ticks = max(1, min(self.fleet.ticks_to_slot_end(), int((goal - self.fleet.t_s) / DT_S)))
                self._fly(ticks)
                self.poll()
            if now - last_floor >= 0.1:  # the 1 Hz wall-clock heartbeat floor, looked at 10 times a second
                last_floor = now
                for server in self.servers:
                    server.heartbeat_floor(now)
            wait = max(0.0, min(0.001, (self.fleet.t_s + DT_S - goal) / speed))
            self._receive(wait)

    def keep_alive(self) -> None:
        """For lock-step use: a heartbeat on every vehicle's links whenever a wall-clock
        second passed without one (the simulation may be paused between ``step`` calls)."""
        if self._keepalive is not None:
            return

        def beat() -> None:
            while not self._stopping:
                with self.lock:
                    now = time.monotonic()
                    for server in self.servers:
                        server.heartbeat_floor(now)
                time.sleep(0.1)

        self._keepalive = threading.Thread(target=beat, name="fleet-heartbeat-floor", daemon=True)
        self._keepalive.start()

    def stop(self) -> None:
        self._stopping = True

    def close(self) -> None:
        self._stopping = True
        if self._keepalive is not None:
            self._keepalive.join(timeout=1.0)
        self._selector.close()
        for server in self.servers:
            server.close()

    @property
    def links(self) -> list[Link]:
        return [link for server in self.servers for link in server.links]
