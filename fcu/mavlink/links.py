"""MAVLink links: UDP (out and in) and serial, each with its own codec.

Each link owns a pymavlink codec (sequence numbers, signing state and counters are per
link, as in PX4). UDP datagrams are parsed from a clean parser state, so a truncated or
corrupted datagram can never spoil the next one; serial is a byte stream. Malformed
packets, wrong CRCs, bad signatures and unknown message ids are dropped and counted.

Link specifications (``--link``):

* ``udpout:HOST:PORT``  send to HOST:PORT from an ephemeral local port, receive what comes
  back (this is how PX4 SITL reaches QGroundControl on 14550 and MAVSDK on 14540);
* ``udpin:ADDR:PORT``   listen on ADDR:PORT, answer the last peer heard;
* ``serial:DEVICE:BAUD`` a serial port (or pseudo-terminal), through pyserial.
"""

from __future__ import annotations

import dataclasses
import socket
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from sim.errors import ConfigError

from . import wire

MAX_DATAGRAM = 65535


@dataclasses.dataclass
class LinkStats:
    received: int = 0
    sent: int = 0
    bad: int = 0  # malformed, truncated (a datagram ending inside a packet), bad CRC, bad or missing signature
    unknown: int = 0  # well-formed but an id this dialect does not know
    dropped_foreign: int = 0  # for another system


class _Writer:
    """The file-like object pymavlink's codec writes packed messages to."""

    def __init__(self, send: Callable[[bytes], None]) -> None:
        self._send = send

    def write(self, data: bytes) -> None:
        self._send(bytes(data))


class Link:
    """One MAVLink link. Subclasses provide the transport."""

    kind = "link"
    datagrams = True

    def __init__(self, name: str, system_id: int, component_id: int) -> None:
        self.name = name
        self.stats = LinkStats()
        self.codec = mavlink.MAVLink(_Writer(self._write), srcSystem=system_id, srcComponent=component_id)
        self.codec.robust_parsing = True

    # transport -------------------------------------------------------------------
    def fileno(self) -> int:
        raise NotImplementedError

    def _write(self, data: bytes) -> None:
        raise NotImplementedError

    def _read(self) -> list[bytes]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    @property
    def can_send(self) -> bool:
        return True

    # messages --------------------------------------------------------------------
    def send(self, msg: mavlink.MAVLink_message | wire.Packed) -> None:
        """Send a pymavlink message, or a payload packed once for every link (the streams:
        :mod:`fcu.mavlink.wire`), framed with this link's sequence number and signing."""
        if not self.can_send:
            return
        try:
            if type(msg) is wire.Packed:
                wire.send(self.codec, msg)
            else:
                self.codec.send(msg)
        except OSError:
            return  # a peer that went away; UDP is best effort
        self.stats.sent += 1

    def receive(self) -> list[mavlink.MAVLink_message]:
        """Every complete, valid message that arrived since the last call."""
        out: list[mavlink.MAVLink_message] = []
        for chunk in self._read():
            if self.datagrams:
                self._reset_parser()
            try:
                msgs = self.codec.parse_buffer(chunk) or []
            except Exception:  # pymavlink raises on some malformed input; never let it through
                self.stats.bad += 1
                self._reset_parser()
                continue
            for msg in msgs:
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    self.stats.bad += 1
                elif kind.startswith("UNKNOWN"):
                    self.stats.unknown += 1
                else:
                    self.stats.received += 1
                    out.append(msg)
            if self.datagrams and len(self.codec.buf) > self.codec.buf_index:
                # the datagram ended inside a packet (truncated): what is left can never complete
                self.stats.bad += 1
                self._reset_parser()
        return out

    def _reset_parser(self) -> None:
        c = self.codec
        c.buf = bytearray()
        c.buf_index = 0
        c.expected_length = mavlink.HEADER_LEN_V1 + 2
        c.have_prefix_error = False


class _UdpLink(Link):
    """A UDP socket; ``learn_peer``: answer whoever spoke last (udpin)."""

    learn_peer = False

    def __init__(self, name: str, bind: tuple[str, int], system_id: int, component_id: int) -> None:
        super().__init__(name, system_id, component_id)
        self.remote: tuple[str, int] | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if self.learn_peer:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.setblocking(False)
        self.sock.bind(bind)

    @property
    def local_port(self) -> int:
        return int(self.sock.getsockname()[1])

    @property
    def can_send(self) -> bool:
        return self.remote is not None

    def fileno(self) -> int:
        return self.sock.fileno()

    def _write(self, data: bytes) -> None:
        if self.remote is None:
            return
        try:
            self.sock.sendto(data, self.remote)
        except (BlockingIOError, ConnectionRefusedError):
            pass

    def _read(self) -> list[bytes]:
        chunks: list[bytes] = []
        while True:
            try:
                data, peer = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, ConnectionRefusedError):
                return chunks
            if self.learn_peer:
                self.remote = peer
            chunks.append(data)

    def close(self) -> None:
        self.sock.close()


class UdpOutLink(_UdpLink):
    kind = "udpout"

    def __init__(self, host: str, port: int, system_id: int, component_id: int, local_port: int = 0) -> None:
        super().__init__(f"udpout:{host}:{port}", ("0.0.0.0", local_port), system_id, component_id)
        self.remote = (host, port)


class UdpInLink(_UdpLink):
    kind = "udpin"
    learn_peer = True

    def __init__(self, addr: str, port: int, system_id: int, component_id: int) -> None:
        super().__init__(f"udpin:{addr}:{port}", (addr, port), system_id, component_id)


class SerialLink(Link):
    kind = "serial"
    datagrams = False

    def __init__(self, device: str, baud: int, system_id: int, component_id: int) -> None:
        super().__init__(f"serial:{device}:{baud}", system_id, component_id)
        import serial

        try:
            self.port = serial.Serial(device, baud, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as exc:
            raise ConfigError(f"--link serial:{device}:{baud}: cannot open the port: {exc}") from None

    def fileno(self) -> int:
        return int(self.port.fileno())

    def _write(self, data: bytes) -> None:
        import serial

        try:
            self.port.write(data)
        except (serial.SerialTimeoutException, serial.SerialException):
            pass

    def _read(self) -> list[bytes]:
        data = self.port.read(self.port.in_waiting or 1)
        return [data] if data else []

    def close(self) -> None:
        self.port.close()


def parse_link(spec: str, system_id: int, component_id: int) -> Link:
    """A link from ``udpout:HOST:PORT``, ``udpin:ADDR:PORT`` or ``serial:DEVICE:BAUD``."""
    kind, sep, rest = spec.partition(":")
    where, sep2, number = rest.rpartition(":")
    if not sep or not sep2 or not where:
        raise ConfigError(f"--link {spec!r}: expected udpout:HOST:PORT, udpin:ADDR:PORT or serial:DEVICE:BAUD")
    try:
        value = int(number)
    except ValueError:
        raise ConfigError(f"--link {spec!r}: {number!r} is not a port or baud rate") from None
    if kind in ("udpout", "udpin") and not 0 < value < 65536:
        raise ConfigError(f"--link {spec!r}: port {value} is outside 1-65535")
    try:
        if kind == "udpout":
            return UdpOutLink(where, value, system_id, component_id)
        if kind == "udpin":
            return UdpInLink(where, value, system_id, component_id)
    except OSError as exc:
        raise ConfigError(f"--link {spec!r}: {exc.strerror or exc}") from None
    if kind == "serial":
        if value <= 0:
            raise ConfigError(f"--link {spec!r}: baud rate must be > 0")
        return SerialLink(where, value, system_id, component_id)
    raise ConfigError(f"--link {spec!r}: unknown link kind {kind!r} (udpout, udpin or serial)")
