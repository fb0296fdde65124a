"""A lock-step harness: a MAVLink server in this process, driven tick by tick, talking
over real UDP sockets (or a pseudo-terminal) to a real pymavlink codec."""

from __future__ import annotations

import math
import socket

from pymavlink.dialects.v20 import common as mavlink

from fcu.mavlink.links import UdpOutLink
from fcu.mavlink.server import MavlinkServer
from fcu.mavlink.telemetry import RATES_ONBOARD
from fcu.vehicle.modes import Flavor
from fcu.vehicle.simvehicle import SimVehicle

M = mavlink


class Gcs:
    """A ground station on a UDP socket: a real codec, real datagrams."""

    def __init__(self, system_id: int = 255, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.peer = None
        self.mav = M.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.inbox: list = []

    def write(self, data: bytes) -> None:  # the codec sends through here
        if self.peer is not None:
            self.sock.sendto(bytes(data), self.peer)

    def pump(self) -> None:
        while True:
            try:
                data, peer = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.peer = peer
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    self.inbox.append(msg)

    def take(self, kind: str) -> list:
        self.pump()
        out = [m for m in self.inbox if m.get_type() == kind]
        self.inbox = [m for m in self.inbox if m.get_type() != kind]
        return out

    def last(self, kind: str):
        got = self.take(kind)
        return got[-1] if got else None

    def texts(self) -> list[str]:
        return [m.text for m in self.take("STATUSTEXT")]

    def close(self) -> None:
        self.sock.close()


class Rig:
    """A vehicle and its server in lock-step, with one ground station."""

    def __init__(self, flavor: Flavor = Flavor.PX4, system_id: int = 1, vehicle: SimVehicle | None = None,
                 rates: dict[str, float] | None = None) -> None:
        self.gcs = Gcs()
        self.vehicle = vehicle or SimVehicle()
        self.link = UdpOutLink("127.0.0.1", self.gcs.port, system_id, 1)
        self.link.read_budget = 1 << 20  # lock-step: a step handles everything sent before it
        self.server = MavlinkServer(self.vehicle, [(self.link, RATES_ONBOARD if rates is None else rates)], flavor,
                                    system_id=system_id)
        self.system_id = system_id
        self.step(0.05)
        self.gcs.pump()

    def step(self, seconds: float) -> None:
        """Fly ``seconds``, reading the socket every 50 ms (a UDP socket buffer holds only a
        few hundred datagrams)."""
        remaining = int(round(seconds * 1000))
        while remaining > 0:
            n = min(remaining, 50)
            self.server.step(n / 1000.0)
            self.gcs.pump()
            remaining -= n

    def command(self, command: int, *params: float, target: int | None = None):
        p = list(params) + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(self.system_id if target is None else target, 1, command, 0, *p)
        self.step(0.02)
        acks = [a for a in self.gcs.take("COMMAND_ACK") if a.command == command]
        return acks[-1] if acks else None

    def command_int(self, command: int, frame: int, *params: float, x: int = 0x7FFFFFFF, y: int = 0x7FFFFFFF,
                    z: float = math.nan):
        """A COMMAND_INT (params 1-4; x, y in 1e-7 deg, INT32_MAX = keep; z); returns its ACK."""
        p = list(params) + [0.0] * (4 - len(params))
        self.gcs.mav.command_int_send(self.system_id, 1, frame, command, 0, 0, *p, x, y, z)
        self.step(0.02)
        acks = [a for a in self.gcs.take("COMMAND_ACK") if a.command == command]
        return acks[-1] if acks else None

    def send_raw(self, data: bytes) -> None:
        """One datagram of raw bytes to the vehicle's link."""
        self.gcs.pump()
        self.gcs.sock.sendto(data, self.gcs.peer)

    def until(self, condition, timeout_s: float, dt: float = 0.05) -> bool:
        t_end = self.vehicle.t_s + timeout_s
        while self.vehicle.t_s < t_end:
            self.step(dt)
            if condition():
                return True
        return False

    def take_off(self, alt: float = math.nan) -> None:
        self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt)
        ack = self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        from fcu.vehicle.modes import Mode

        # PX4 ends a takeoff in hold, ArduCopter in GUIDED (our offboard)
        assert self.until(lambda: self.vehicle.commander.mode in (Mode.HOLD, Mode.OFFBOARD)
                          and not self.vehicle.on_ground, 30)

    def close(self) -> None:
        self.server.close()
        self.gcs.close()
