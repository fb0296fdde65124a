"""Many vehicles on one MAVLink connection: the ground side of a fleet.

A ground station's port (14550) hears every vehicle of a fleet (``quadfcu serve --count N``,
PX4 multi-vehicle SITL, several real vehicles on one radio): their messages arrive on one
socket, told apart by their system ids. A :class:`~groundstation.client.Client` opened on
the URL serves one of them (the first heartbeat's). :class:`SharedLink` opens the
connection once, reads it on one thread and hands each system's messages to a client of
its own (:meth:`SharedLink.client`), so that every vehicle is commanded, streamed to and
watched as if it were alone; it also says which systems it has heard
(:meth:`SharedLink.systems`) and waits for the ones named (:meth:`SharedLink.wait_systems`).

What the clients send goes out on the one connection: on a UDP ground port (``udpin``) to
the address the system sends from, on any other link to its one peer; each message names
its target system too.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Iterable
from typing import Any

from fcu.mavlink.wire import parse as parse_datagram

from .client import (
    GCS_COMPONENT_ID,
    GCS_SYSTEM_ID,
    Client,
    Clock,
    GroundStationError,
    LinkTimeout,
    M,
    open_link,
)


@dataclasses.dataclass
class SystemSeen:
    """A vehicle heard on the link: its first and latest heartbeat (the link's wall clock, s)."""

    system_id: int
    autopilot: int
    vehicle_type: int
    first_heartbeat_s: float
    last_heartbeat_s: float


def parse_systems(text: str) -> list[int]:
    """System ids as a command line gives them: ``1-4``, ``1,3,5``, ``2-3,7`` (1-255, each once,
    in the order given)."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        low, dash, high = part.partition("-")
        try:
            first, last = (int(low), int(high)) if dash else (int(part), int(part))
        except ValueError:
            raise GroundStationError(f"system ids {text!r}: {part!r} is not a number or a range like 1-4") from None
        if not (1 <= first <= last <= 255):
            raise GroundStationError(f"system ids {text!r}: {part!r} must be within 1-255, low to high")
        for system in range(first, last + 1):
            if system in out:
                raise GroundStationError(f"system ids {text!r}: system {system} is named twice")
            out.append(system)
    return out


def systems_text(systems: Iterable[int]) -> str:
    ids = sorted(systems)
    return ("systems " + ", ".join(map(str, ids))) if ids else "no vehicle"


class _Sender:
    """The connection's encoder for one system's client: each send under the link's lock
    (the reader thread and every client use one socket), on a UDP ground port to that
    system's address alone (so that a vehicle is not sent every other vehicle's setpoints)."""

    def __init__(self, link: SharedLink, system_id: int) -> None:
        self._link = link
        self._system_id = system_id

    def send(self, msg: Any) -> None:
        self._link.send(self._system_id, msg)

    def __getattr__(self, name: str) -> Any:  # the *_encode methods
        return getattr(self._link.conn.mav, name)


class _Channel:
    """One system's share of the link, with the interface a Client reads its link by."""

    def __init__(self, link: SharedLink, system_id: int, seed: Iterable[Any]) -> None:
        self.link = link
        self.system_id = system_id
        self.mav = _Sender(link, system_id)
        self.port = link.socket
        self._inbox: deque[Any] = deque(seed)
        self._ready = threading.Event()
        if self._inbox:
            self._ready.set()
        self.closed = False

    def put(self, msg: Any) -> None:
        self._inbox.append(msg)
        self._ready.set()

    def recv_msg(self) -> Any:
        try:
            return self._inbox.popleft()
        except IndexError:
            self._ready.clear()
            return self._inbox.popleft() if self._inbox else None  # one that came meanwhile

    def select(self, timeout: float) -> bool:
        return self._ready.wait(timeout)

    def close(self) -> None:
        self.closed = True
        self.link.release(self)


class SharedLink:
    """One connection (``url``, as :class:`Client` takes it) for every vehicle heard on it."""

    def __init__(self, url: str, *, system_id: int = GCS_SYSTEM_ID, component_id: int = GCS_COMPONENT_ID,
                 baud: int = 57600) -> None:
        self.url = url
        self.conn = open_link(url, system_id, component_id, baud)
        self._lock = threading.Lock()
        # a UDP ground port (udpin): each datagram's sender is known, and each system answered there
        self._udp_server = bool(getattr(self.conn, "udp_server", False))
        self._peers: dict[int, tuple[str, int]] = {}
        self._seen: dict[int, SystemSeen] = {}
        # each system's latest message of each kind, oldest first: what a new client starts from
        self._latest: dict[int, OrderedDict[str, Any]] = {}
        self._channels: dict[int, list[_Channel]] = {}
        self._heard = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._read_loop, name=f"mavlink {url}", daemon=True)
        self._thread.start()

    @property
    def socket(self) -> Any:
        return getattr(self.conn, "port", None)

    def __enter__(self) -> SharedLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._thread.join(timeout=1.0)
        self.conn.close()

    # -- reading -------------------------------------------------------------------------
    def _read_loop(self) -> None:
        while not self._closed:
            try:
                with self._lock:
                    messages = self._read()
            except (OSError, ValueError):
                if self._closed:
                    return
                time.sleep(0.01)
                continue
            if not messages:
                try:
                    self.conn.select(0.01)
                except (OSError, ValueError):
                    time.sleep(0.01)
                continue
            for msg, peer in messages:
                if msg.get_type() != "BAD_DATA":
                    self._dispatch(msg, peer)

    def _read(self) -> list[tuple[Any, tuple[str, int] | None]]:
        """What has arrived: one message (mavutil's reading), or on a UDP ground port one
        datagram's messages with the address it came from."""
        if not self._udp_server:
            msg = self.conn.recv_msg()
            return [] if msg is None else [(msg, None)]
        try:
            data, peer = self.conn.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return []
        # whole unsigned packets: decoded at once (bytes left over from a datagram before:
        # pymavlink's parser carries on from them, as the client's reading does)
        msgs = None if self.conn.mav.buf_len() else parse_datagram(self.conn.mav, data)
        if msgs is None:
            msgs = self.conn.mav.parse_buffer(data) or []
        return [(msg, peer) for msg in msgs]

    def send(self, system_id: int, msg: Any) -> None:
        """Send ``msg`` to vehicle ``system_id`` (on a UDP ground port: to its address)."""
        with self._lock:
            peer = self._peers.get(system_id)
            if not self._udp_server or peer is None:
                self.conn.mav.send(msg)
                return
            mav = self.conn.mav
            buf = msg.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(buf)
            try:
                self.conn.port.sendto(buf, peer)
            except OSError:
                pass  # as mavutil's write: a datagram that cannot go is lost

    def _dispatch(self, msg: Any, peer: tuple[str, int] | None) -> None:
        system = msg.get_srcSystem()
        kind = msg.get_type()
        with self._heard:
            if kind == "HEARTBEAT":
                if msg.type == M.MAV_TYPE_GCS or msg.autopilot == M.MAV_AUTOPILOT_INVALID:
                    return  # another ground station
                now = time.monotonic()
                seen = self._seen.get(system)
                if seen is None:
                    self._seen[system] = SystemSeen(system, msg.autopilot, msg.type, now, now)
                else:
                    seen.last_heartbeat_s = now
                self._heard.notify_all()
            elif system not in self._seen:
                return  # a vehicle is known by its heartbeat first
            if peer is not None:
                self._peers[system] = peer  # where it sends from (a restarted vehicle may move)
            latest = self._latest.setdefault(system, OrderedDict())
            latest[kind] = msg
            latest.move_to_end(kind)
            for channel in self._channels.get(system, ()):
                channel.put(msg)

    # -- the vehicles --------------------------------------------------------------------
    def systems(self) -> dict[int, SystemSeen]:
        """The vehicles heard so far (ground stations' heartbeats left out), by system id."""
        with self._heard:
            return {k: dataclasses.replace(v) for k, v in sorted(self._seen.items())}

    def wait_systems(self, wanted: Iterable[int] | None, timeout_s: float) -> list[int]:
        """Wait up to ``timeout_s`` for a heartbeat from each of ``wanted`` (None: from any
        vehicle); returns the systems waited for (None: the first heard).
        :class:`LinkTimeout` names the missing ones and those heard."""
        want = None if wanted is None else list(wanted)
        t_end = time.monotonic() + timeout_s

        def ready() -> bool:
            return bool(self._seen) if want is None else all(s in self._seen for s in want)

        with self._heard:
            while not ready():
                left = t_end - time.monotonic()
                if left <= 0:
                    break
                self._heard.wait(min(left, 0.1))
            heard = list(self._seen)
            first = min(self._seen.values(), key=lambda s: s.first_heartbeat_s).system_id if self._seen else None
        if want is None:
            if first is None:
                raise LinkTimeout(f"{self.url}: no heartbeat from a vehicle within {timeout_s:g} s "
                                  "(is it running, and sending to this address?)")
            return [first]
        missing = [s for s in want if s not in heard]
        if missing:
            raise LinkTimeout(f"{self.url}: no heartbeat from system{'s' if len(missing) > 1 else ''} "
                              f"{', '.join(map(str, missing))} within {timeout_s:g} s; heard: {systems_text(heard)}")
        return want

    def client(self, system_id: int, clock: Clock | None = None) -> Client:
        """A client of vehicle ``system_id`` on this link: it has at once the latest of each
        kind of message the system sent, and from then on all of them."""
        with self._heard:
            seed = list(self._latest.get(system_id, {}).values())
            channel = _Channel(self, system_id, seed)
            self._channels.setdefault(system_id, []).append(channel)
        return Client(f"{self.url} system {system_id}", clock=clock, target_system=system_id, connection=channel)

    def release(self, channel: _Channel) -> None:
        with self._heard:
            kept = [c for c in self._channels.get(channel.system_id, []) if c is not channel]
            self._channels[channel.system_id] = kept
