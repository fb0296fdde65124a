"""MAVLink links: UDP (out and in) and serial, each with its own codec.

Each link owns a pymavlink codec (sequence numbers, signing state and counters are per
link, as in PX4). UDP datagrams are parsed from a clean parser state, so a truncated or
corrupted datagram can never spoil the next one; serial is a byte stream. Malformed
packets, wrong CRCs, bad signatures and unknown message ids are dropped and counted.

A flood cannot starve the control loop: each :meth:`Link.receive` reads at most
:attr:`Link.read_budget` datagrams (``READ_BUDGET``; a serial link at most
``SERIAL_READ_BYTES`` bytes), and what a sender faster than the vehicle leaves waiting stays in
the kernel's receive buffer, which drops what does not fit. Linux counts those drops per socket
and hands the count over with each datagram (``SO_RXQ_OVFL`` ancillary data, read with
``recvmsg``): it becomes :attr:`LinkStats.overflow`, and its growth is reported as a STATUSTEXT
warning (on every link of the vehicle: :attr:`Link.on_overflow`) and a line on stderr, at once and then at most every
``OVERFLOW_REPORT_INTERVAL_S`` of wall time while it keeps growing. Nothing is queued in the
process, so memory stays bounded whatever arrives.

Link specifications (``--link``):

* ``udpout:HOST:PORT``  send to HOST:PORT from an ephemeral local port, receive what comes
  back (this is how PX4 SITL reaches QGroundControl on 14550 and MAVSDK on 14540);
* ``udpin:ADDR:PORT``   listen on ADDR:PORT, answer the last peer heard;
* ``serial:DEVICE:BAUD`` a serial port (or pseudo-terminal), through pyserial.
"""

from __future__ import annotations

import dataclasses
import select
import socket
import sys
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from sim.errors import ConfigError

from . import wire

MAX_DATAGRAM = 65535
#: datagrams one ``receive()`` reads from a UDP link at most (the rest wait for the next poll,
#: and what the kernel's buffer cannot hold is dropped and counted in ``LinkStats.overflow``):
#: about 2 ms of message handling at the most (commands and setpoints take 40-90 us each)
READ_BUDGET = 24
#: bytes one ``receive()`` reads from a serial link at most
SERIAL_READ_BYTES = 2048
#: the most bytes of held messages one UDP datagram carries (:meth:`Link.hold`): whole
#: packets up to one Ethernet frame's payload (1500 less the IP and UDP headers)
DATAGRAM_PACK_BYTES = 1472
#: a growing overflow count is reported at once, then at most this often (wall-clock seconds)
OVERFLOW_REPORT_INTERVAL_S = 10.0
#: Linux's SO_RXQ_OVFL (not every Python build names it); None where it does not exist
SO_RXQ_OVFL: int | None = getattr(socket, "SO_RXQ_OVFL", 40 if sys.platform.startswith("linux") else None)
_COUNT_MASK = 0xFFFFFFFF  # the kernel's drop counter is a wrapping 32-bit count


@dataclasses.dataclass
class LinkStats:
    received: int = 0
    sent: int = 0
    bad: int = 0  # malformed, truncated (a datagram ending inside a packet), bad CRC, bad or missing signature
    unknown: int = 0  # well-formed but an id this dialect does not know
    dropped_foreign: int = 0  # for another system
    overflow: int = 0  # datagrams the kernel dropped unread: its receive buffer was full (a sender too fast)

    def summary(self) -> str:
        return (f"{self.received} received, {self.sent} sent, {self.bad} bad, {self.unknown} unknown, "
                f"{self.dropped_foreign} for another system, {self.overflow} dropped on overflow")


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
    #: datagrams one receive() takes from a UDP link at most (READ_BUDGET); an instance may change it
    read_budget = READ_BUDGET
    #: the message types a UDP link's receive() gives as light records, where it reads the
    #: datagram's packets itself (:meth:`fcu.mavlink.wire.Frame.light`; a pymavlink message
    #: otherwise: signed, MAVLink 1, a serial line); an instance's owner sets it
    light: frozenset[str] = frozenset()

    def __init__(self, name: str, system_id: int, component_id: int) -> None:
        self.name = name
        self.stats = LinkStats()
        self._overflow_told = 0  # the overflow count last reported
        self._overflow_told_at = -float("inf")  # and when (time.monotonic())
        self._held: list[bytes] | None = None  # packets waiting for flush() (None: each written at once)
        #: where the overflow warning's text goes (a vehicle's server: to every link, as a
        #: STATUSTEXT goes); None: a STATUSTEXT on this link
        self.on_overflow: Callable[[str], None] | None = None
        self.codec = mavlink.MAVLink(_Writer(self._out), srcSystem=system_id, srcComponent=component_id)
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

    def _out(self, data: bytes) -> None:
        if self._held is None:
            self._write(data)
        else:
            self._held.append(data)

    def hold(self) -> None:
        """Keep the packets sent from now on until :meth:`flush`, which writes them together:
        on UDP whole packets packed into datagrams of up to ``DATAGRAM_PACK_BYTES`` (as
        ArduPilot's UDP links pack them; every MAVLink parser reads a datagram to its end),
        on serial one write. The server holds each link over a 10 ms slot's messages."""
        if self._held is None:
            self._held = []

    def flush(self) -> None:
        """Write what :meth:`hold` kept, and send at once again from here on."""
        held, self._held = self._held, None
        if not held:
            return
        try:
            if not self.datagrams or len(held) == 1:
                self._write(held[0] if len(held) == 1 else b"".join(held))
                return
            chunk: list[bytes] = []
            size = 0
            for packet in held:
                if chunk and size + len(packet) > DATAGRAM_PACK_BYTES:
                    self._write(b"".join(chunk))
                    chunk, size = [], 0
                chunk.append(packet)
                size += len(packet)
            self._write(b"".join(chunk))
        except OSError:
            pass  # a peer that went away; UDP is best effort

    # messages --------------------------------------------------------------------
    def send(self, msg: mavlink.MAVLink_message | wire.Packed) -> None:
        """Send a pymavlink message, or a payload packed once for every link (the streams:
        :mod:`fcu.mavlink.wire`), framed with this link's sequence number and signing."""
        if not self.can_send:
            return
        try:
            if type(msg) is wire.Packed:
                wire.send(self.codec, msg, self._out)  # (its bytes already: not through the codec's file)
            else:
                self.codec.send(msg)
        except OSError:
            return  # a peer that went away; UDP is best effort
        self.stats.sent += 1

    @property
    def takes_frames(self) -> bool:
        """Whether :meth:`send_frames` may send for it: it does not sign (a flight log
        attached records framed packets as it records the others)."""
        return not self.codec.signing.sign_outgoing

    def send_frames(self, data: bytes, count: int) -> None:
        """Send ``count`` whole unsigned packets framed by the caller, one after the other in
        ``data``, numbered from this link's next sequence number on (the compiled state
        streams: :mod:`fcu.mavlink.statestreams`); the sequence number and the counters move
        on as ``count`` sends would move them. Only where :attr:`takes_frames`."""
        if not self.can_send:
            return
        try:
            self._out(data)
        except OSError:
            return
        codec = self.codec
        codec.seq = (codec.seq + count) % 256
        codec.total_packets_sent += count
        codec.total_bytes_sent += len(data)
        self.stats.sent += count

    def receive(self) -> list[mavlink.MAVLink_message]:
        """Every complete, valid message that arrived since the last call."""
        out: list[mavlink.MAVLink_message] = []
        for chunk in self._read():
            if self.datagrams:
                msgs = wire.parse(self.codec, chunk, self.light)  # whole unsigned packets, without the byte parser
                if msgs is not None:
                    self.stats.received += len(msgs)
                    out.extend(msgs)
                    continue
                self._reset_parser()  # (a datagram is parsed from its start: nothing of another carries over)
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
        if self.stats.overflow != self._overflow_told:
            self._report_overflow(final=False)
        return out

    def _report_overflow(self, final: bool) -> None:
        """Say that the overflow count grew: a STATUSTEXT warning on this link and a line on
        stderr, the first time at once, then at most every OVERFLOW_REPORT_INTERVAL_S (``final``:
        the total at close, on stderr only, if it grew since the last report)."""
        now = time.monotonic()
        if not final and now - self._overflow_told_at < OVERFLOW_REPORT_INTERVAL_S:
            return
        total = self.stats.overflow
        grew = total - self._overflow_told
        if grew <= 0:
            return
        self._overflow_told, self._overflow_told_at = total, now
        if not final:
            text = f"link overflow: {total} datagrams dropped"  # within one STATUSTEXT (50 characters)
            if self.on_overflow is not None:
                self.on_overflow(text)
            else:
                self.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, text.encode(), 0, 0))
        try:
            print(f"{self.name}: {total} datagrams dropped unread ({grew} since the last report): the receive "
                  f"buffer was full, a sender is faster than the vehicle reads; {self.stats.summary()}",
                  file=sys.stderr, flush=True)
        except (OSError, ValueError):  # stderr closed or gone: the counter still says it
            pass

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
        if self.learn_peer and bind[1] != 0:  # (any free port: bound with SO_REUSEADDR, port 0 may be
            # given one another such socket holds, and the datagrams for one then go to the other)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.setblocking(False)
        self.sock.bind(bind)
        # asked whether more is queued after each datagram: a poll costs a third of the read
        # that fails with EAGAIN (and its exception) at the end of every batch
        self._more = select.poll()
        self._more.register(self.sock, select.POLLIN)
        # the kernel's drop count with each datagram (Linux); where it is refused, plain recvfrom
        self._ancillary = 0
        self._kernel_drops = 0
        if SO_RXQ_OVFL is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
                self._ancillary = socket.CMSG_SPACE(4)
            except OSError:
                pass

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
        """At most ``read_budget`` datagrams; the kernel's drop count (each datagram carries the
        socket's count when it was queued, once there is one) goes into ``stats.overflow``."""
        chunks: list[bytes] = []
        sock, ancillary, budget = self.sock, self._ancillary, self.read_budget
        drops = None
        more = self._more.poll
        while len(chunks) < budget:
            if chunks and not more(0):
                break
            try:
                if ancillary:
                    data, cmsgs, _flags, peer = sock.recvmsg(MAX_DATAGRAM, ancillary)
                    if cmsgs:
                        for level, kind, value in cmsgs:
                            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(value) >= 4:
                                drops = int.from_bytes(value[:4], sys.byteorder)
                else:
                    data, peer = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, ConnectionRefusedError):
                break
            if self.learn_peer:
                self.remote = peer
            chunks.append(data)
        if drops is not None and drops != self._kernel_drops:
            self.stats.overflow += (drops - self._kernel_drops) & _COUNT_MASK
            self._kernel_drops = drops
        return chunks

    def close(self) -> None:
        if self.stats.overflow != self._overflow_told:
            self._report_overflow(final=True)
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
        data = self.port.read(min(self.port.in_waiting or 1, SERIAL_READ_BYTES))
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
