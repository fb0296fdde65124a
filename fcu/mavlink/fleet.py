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
from collections.abc import Sequence

from ..vehicle.fleet import VehicleFleet
from ..vehicle.simvehicle import DT_S
from .clocked import ClockedLoop
from .links import Link
from .server import MavlinkServer


class FleetServer(ClockedLoop):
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
        self._init_loop()
        self._selector = selectors.DefaultSelector()
        for server in self.servers:
            for link in server.links:
                self._selector.register(link.fileno(), selectors.EVENT_READ, (server, link))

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
        10 ms chunks, sending streams and events as they fall due; each vehicle's packets of
        the step leave together at its end (:meth:`MavlinkServer.step`)."""
        with self.lock:
            for server in self.servers:
                server.hold_links()
            try:
                self.poll()
                remaining = int(round(seconds / DT_S))
                while remaining > 0:
                    n = min(remaining, self.fleet.ticks_to_slot_end())
                    self._fly(n)
                    remaining -= n
                    self.poll()
            finally:
                for server in self.servers:
                    server.release_links()

    # -- the wall-clock loop's hooks (fcu.mavlink.clocked) ------------------------------
    def _ticks_to_slot_end(self) -> int:
        return self.fleet.ticks_to_slot_end()

    def _wait(self, timeout_s: float) -> None:
        self._receive(timeout_s)

    def _set_speed(self, speed: float) -> None:
        for server in self.servers:
            server.speed = speed

    def heartbeat_floor(self, now: float) -> None:
        for server in self.servers:
            server.heartbeat_floor(now)

    def close(self) -> None:
        self._end_loop()
        self._selector.close()
        for server in self.servers:
            server.close()

    @property
    def links(self) -> list[Link]:
        return [link for server in self.servers for link in server.links]
