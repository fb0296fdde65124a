"""A MAVLink client for one vehicle: connect, command, stream setpoints, read telemetry.

It speaks to any autopilot of either dialect (PX4 or ArduPilot, told apart by the
heartbeat's ``autopilot`` field), not only to this project's emulator. pymavlink does the
transport (``mavutil``'s ``udpin:``/``udpout:``/``tcp:``/serial URLs, as MAVProxy and
pymavlink scripts write them) and all encoding and decoding; the mode tables are
pymavlink's too (``mavutil.px4_map`` and ``mavutil.mode_mapping_acm``), the ones MAVProxy uses.

Frames and units: positions and velocities in the vehicle's LOCAL_NED frame (north, east,
down; m, m/s), attitude as roll, pitch, yaw of the body forward-right-down frame (rad),
body rates in rad/s, geodetic positions in degrees and metres above mean sea level.
Every field name says its unit.

A vehicle that restarts under a connected client is noticed: its time since boot
(``time_boot_ms`` of its telemetry, SYSTEM_TIME's included) goes backwards. The client then
counts the reboot (:attr:`Client.reboots`), tells the listeners of :meth:`Client.on_reboot`,
drops the parameter values it had and reads the whole list again in the background
(:attr:`Client.params_refreshing`; :meth:`Client.cached_params` gives what has come).

Time comes from a :class:`Clock`. On the wall clock (:class:`WallClock`, the default) a
background thread reads the link and sends the periodic messages (the ground station's
heartbeat, setpoint streams). Driven by a lock-step clock (:mod:`groundstation.sitl`),
nothing runs by itself: :meth:`Client.advance` and every wait advance simulated time, and
before each advance the vehicle has handled everything sent to it, so runs repeat exactly.
"""

from __future__ import annotations

import dataclasses
import errno
import math
import os
import re
import select
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks its MAVLink 2 codec from this

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from fcu import frames  # the one frame-conversion module (pure math; no emulator)
from fcu.mavlink.wire import Frame, Kind  # MAVLink 2 packets, no message object each (pymavlink only)
from fcu.mavlink.wire import scan as scan_datagram
from fcu.mavlink.wire import send as send_packed

M = mavlink
_SETPOINT_LOCAL = Kind(M.MAVLink_set_position_target_local_ned_message)
DEFAULT_URL = "udpin:0.0.0.0:14550"
FORCE_MAGIC = 21196  # param2 of COMPONENT_ARM_DISARM that forces arming/disarming
LINK_TIMEOUT_S = 3.0  # no heartbeat for this long: the link is lost (QGroundControl's figure)
#: the vehicle's time since boot going back by more than this is a reboot (reordered UDP
#: datagrams step back by milliseconds, not by this)
REBOOT_BACKSTEP_S = 0.5
#: after a reboot the parameters are read again: the missing ones asked for again this often
#: (the client's clock), this many times at most
PARAM_REFRESH_RETRY_S = 1.0
PARAM_REFRESH_TRIES = 10
#: 2026-01-01T00:00:00Z: the UNIX time of t = 0 on a lock-step clock (logs and SYSTEM_TIME
#: then repeat exactly from run to run).
LOCKSTEP_EPOCH_S = 1767225600.0
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER, as QGroundControl and MAVSDK use

# SET_POSITION_TARGET type_mask bits (a set bit means "ignore this field")
IGNORE_POSITION = 0b0000_0000_0111
IGNORE_VELOCITY = 0b0000_0011_1000
IGNORE_ACCELERATION = 0b0001_1100_0000
IGNORE_YAW = 0b0100_0000_0000
IGNORE_YAW_RATE = 0b1000_0000_0000

_RESULT_NAMES = {k: v.name for k, v in M.enums["MAV_RESULT"].items()}
_COMMAND_NAMES = {k: v.name for k, v in M.enums["MAV_CMD"].items()}
_LANDED_NAMES = {k: v.name.removeprefix("MAV_LANDED_STATE_") for k, v in M.enums["MAV_LANDED_STATE"].items()}


# ------------------------------------------------------------------------------ errors


class GroundStationError(Exception):
    """Anything the ground station cannot do, with a message that says what and why."""


class ConnectError(GroundStationError):
    """The URL is malformed, or its port or device cannot be opened."""


class LinkTimeout(GroundStationError, TimeoutError):
    """Nothing (or not the awaited thing) arrived from the vehicle in time."""


class CommandRefused(GroundStationError):
    """The vehicle answered a command with DENIED, FAILED, UNSUPPORTED or TEMPORARILY_REJECTED."""

    def __init__(self, command: int, result: int, reason: str = "") -> None:
        self.command = command
        self.result = result
        self.reason = reason
        text = f"{command_name(command)}: {result_name(result)}"
        super().__init__(text + (f" ({reason})" if reason else ""))


class ParamError(GroundStationError):
    """A parameter is unknown to the vehicle or its new value was not taken."""


def command_name(command: int) -> str:
    return _COMMAND_NAMES.get(command, f"command {command}")


def result_name(result: int) -> str:
    return _RESULT_NAMES.get(result, f"result {result}").removeprefix("MAV_RESULT_")


# ------------------------------------------------------------------------------ clocks


class Clock(Protocol):
    """Where the client's time comes from (seconds; only differences matter)."""

    lockstep: bool

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass; 0 gives the other side the chance to answer."""
        ...


class WallClock:
    lockstep = False

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


# ------------------------------------------------------------------------------ telemetry


#: short names of MAVLink's FAILURE_UNIT (:meth:`Client.inject_failure`; the full names also do)
FAILURE_UNITS = {"gyro": "SENSOR_GYRO", "accel": "SENSOR_ACCEL", "mag": "SENSOR_MAG", "baro": "SENSOR_BARO",
                 "gps": "SENSOR_GPS", "battery": "SYSTEM_BATTERY", "motor": "SYSTEM_MOTOR",
                 "rc": "SYSTEM_RC_SIGNAL", "mavlink": "SYSTEM_MAVLINK_SIGNAL"}


@dataclasses.dataclass(frozen=True)
class Position:
    """LOCAL_POSITION_NED: position and velocity in the local north-east-down frame."""

    time_s: float  # the vehicle's time since boot
    north_m: float
    east_m: float
    down_m: float
    north_m_s: float
    east_m_s: float
    down_m_s: float

    @property
    def altitude_m(self) -> float:
        return -self.down_m


@dataclasses.dataclass(frozen=True)
class Attitude:
    """ATTITUDE: the body forward-right-down frame relative to north-east-down."""

    time_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float  # body rates (about the body axes), not Euler-angle rates
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float


@dataclasses.dataclass(frozen=True)
class GlobalPosition:
    time_s: float
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float
    relative_altitude_m: float


@dataclasses.dataclass(frozen=True)
class Home:
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float
    north_m: float  # home in the local frame
    east_m: float
    down_m: float


@dataclasses.dataclass(frozen=True)
class Gps:
    """GPS_RAW_INT: the fix (MAVLink's GPS_FIX_TYPE: 0-1 none, 3 3D) and the satellites seen."""

    fix_type: int
    satellites: int
    latitude_deg: float
    longitude_deg: float


@dataclasses.dataclass(frozen=True)
class Battery:
    voltage_v: float
    remaining: float | None  # fraction 0-1, None if the vehicle does not say


@dataclasses.dataclass
class Telemetry:
    """The latest of each kind of telemetry (None until it first arrives)."""

    mode: str = "UNKNOWN"
    armed: bool = False
    system_status: int = 0
    landed_state: str = "UNDEFINED"
    position: Position | None = None
    attitude: Attitude | None = None
    global_position: GlobalPosition | None = None
    home: Home | None = None
    battery: Battery | None = None
    gps: Gps | None = None
    target: Position | None = None  # POSITION_TARGET_LOCAL_NED: the setpoint the vehicle flies
    status_texts: deque = dataclasses.field(default_factory=lambda: deque(maxlen=50))


# ------------------------------------------------------------------------------ setpoints


@dataclasses.dataclass(frozen=True)
class Setpoint:
    """A LOCAL_NED position setpoint with optional feed-forward (None leaves a part out)."""

    north_m: float
    east_m: float
    down_m: float
    velocity_ned_m_s: tuple[float, float, float] | None = None
    acceleration_ned_m_s2: tuple[float, float, float] | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None

    def type_mask(self) -> int:
        mask = 0
        if self.velocity_ned_m_s is None:
            mask |= IGNORE_VELOCITY
        if self.acceleration_ned_m_s2 is None:
            mask |= IGNORE_ACCELERATION
        if self.yaw_rad is None:
            mask |= IGNORE_YAW
        if self.yaw_rate_rad_s is None:
            mask |= IGNORE_YAW_RATE
        return mask


#: What a stream sends: a fixed setpoint, or a function of the time since the stream began.
SetpointSource = Setpoint | Callable[[float], Setpoint]


class MessageStream:
    """A message built by ``build()`` and sent at a fixed rate until stopped (see
    :meth:`Client.stream_message`), by the client's own timing, also while it waits for an
    answer."""

    def __init__(self, client: Client, build: Callable[[], Any], rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise GroundStationError(f"message rate must be > 0 Hz, got {rate_hz!r}")
        self.client = client
        self.build = build
        self.period_s = 1.0 / rate_hz
        self.t0_s = client.clock.now()
        self.sent = 0
        self.stopped = False

    def next_due(self) -> float:
        return self.t0_s + self.sent * self.period_s

    def fire(self) -> None:
        self.client.send(self.build())
        self.sent += 1

    def stop(self) -> None:
        self.stopped = True


class SetpointStream:
    """Setpoints sent at a fixed rate until stopped (see :meth:`Client.stream_setpoints`)."""

    def __init__(self, client: Client, source: SetpointSource, rate_hz: float, duration_s: float | None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise GroundStationError(f"setpoint rate must be > 0 Hz, got {rate_hz!r}")
        self.client = client
        self.source = source
        self.period_s = 1.0 / rate_hz
        self.duration_s = duration_s
        self.t0_s = client.clock.now()
        self.sent = 0
        self.stopped = False
        self.last: Setpoint | None = None

    def restart(self) -> None:
        """Start the source's time again at 0 (now), sending at once."""
        self.t0_s = self.client.clock.now()
        self.sent = 0

    @property
    def elapsed_s(self) -> float:
        return self.client.clock.now() - self.t0_s

    @property
    def done(self) -> bool:
        """The stream sent its last setpoint (a stream with a duration), or was stopped."""
        return self.stopped

    def next_due(self) -> float:
        return self.t0_s + self.sent * self.period_s

    def fire(self) -> None:
        t = self.sent * self.period_s
        if self.duration_s is not None and t > self.duration_s + 1e-9:
            self.stopped = True
            return
        sp = self.source(t) if callable(self.source) else self.source
        self.client.send_setpoint(sp)
        self.last = sp
        self.sent += 1
        if self.duration_s is not None and t >= self.duration_s - 1e-9:
            self.stopped = True

    def stop(self) -> None:
        self.stopped = True


# ------------------------------------------------------------------------------ the client


_URL = re.compile(r"^(udpin|udpout|udp|tcp|serial):(.+)$")


def _normalise(url: str) -> str:
    """mavutil's form of a URL (MAVSDK's ``udpin://HOST:PORT`` is accepted too)."""
    url = url.strip().replace("://", ":", 1)
    m = _URL.match(url)
    if not m:
        if url.startswith("/dev/") or url.upper().startswith("COM"):
            url = "serial:" + url
            m = _URL.match(url)
        else:
            raise ConnectError(f"connection URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
                               "tcp:HOST:PORT or serial:DEVICE[:BAUD]")
    assert m is not None
    scheme, rest = m.group(1), m.group(2)
    if scheme == "serial":
        return "serial:" + rest
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConnectError(f"connection URL {url!r}: expected {scheme}:HOST:PORT with PORT a number 0-65535")
    return f"{'udpin' if scheme == 'udp' else scheme}:{host}:{port}"


def _probe_udp_port(host: str, port: int, url: str) -> int:
    """mavutil binds with SO_REUSEADDR, which would share a port already taken; bind once
    without it to find out. Port 0 (any free port): the one the probe is given, which no
    other socket holds (bound with SO_REUSEADDR, port 0 may be given a port another such
    socket holds, and the datagrams for one go to the other)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host, port))
        return int(probe.getsockname()[1])
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise ConnectError(
                f"{url}: UDP port {port} is already in use (is QGroundControl, MAVProxy or another ground "
                f"station running? close it or pass --connect udpin:0.0.0.0:OTHER_PORT)") from None
        raise ConnectError(f"{url}: cannot listen on {host}:{port}: {exc.strerror}") from None
    finally:
        probe.close()


def open_link(url: str, system_id: int = GCS_SYSTEM_ID, component_id: int = GCS_COMPONENT_ID,
              baud: int = 57600) -> Any:
    """The mavutil connection of a URL (see :class:`Client`); :class:`ConnectError` says
    why it cannot be opened (a malformed URL, a UDP port already taken, a missing device)."""
    device = _normalise(url)
    if device.startswith("serial:"):
        device, _, rate = device[7:].rpartition(":")
        if not device or not rate.isdigit() or int(rate) <= 0:
            device, rate = device or rate, str(baud)
        baud = int(rate)
    elif device.startswith("udpin:"):
        host, _, port = device[6:].rpartition(":")
        device = f"udpin:{host}:{_probe_udp_port(host, int(port), url)}"
    try:
        return mavutil.mavlink_connection(device, baud=baud, source_system=system_id,
                                          source_component=component_id, dialect="common", autoreconnect=False)
    except Exception as exc:  # pyserial's SerialException, OSError, ValueError
        raise ConnectError(f"{url}: cannot open: {exc}") from None


class Client:
    """One vehicle over one MAVLink link.

    >>> with Client("udpin:0.0.0.0:14550") as uav:   # doctest: +SKIP
    ...     uav.wait_heartbeat()
    ...     uav.arm(); uav.takeoff(2.5)
    """

    def __init__(
        self,
        url: str = DEFAULT_URL,
        *,
        clock: Clock | None = None,
        system_id: int = GCS_SYSTEM_ID,
        component_id: int = GCS_COMPONENT_ID,
        target_system: int | None = None,
        baud: int = 57600,
        connection: Any | None = None,
    ) -> None:
        self.url = url
        self.clock: Clock = clock or WallClock()
        # ``connection``: a link already open (mavutil's interface: recv_msg, select, mav, close),
        # one system's share of a connection that hears several (groundstation.fleet)
        self.conn = connection if connection is not None else open_link(url, system_id, component_id, baud)
        self.mav = self.conn.mav
        # setpoints framed without a message object, byte for byte pymavlink's (a MAVLink 2 codec)
        self._packs_setpoints = type(self.mav).__module__.startswith("pymavlink.dialects.v20.")
        self.target_system = target_system or 0  # 0 until a heartbeat says
        self.target_component = 1
        self.autopilot: int | None = None
        self.vehicle_type: int | None = None
        self._telemetry = Telemetry()
        self._pending: set[str] = set()  # kinds kept undecoded that telemetry has not taken yet
        self.latest = LatestMessages()
        self.counts: dict[str, int] = {}
        self._rate_window: deque[tuple[float, str]] = deque()
        self._subscribers: dict[str | None, list[Callable[[Any], None]]] = {}
        self._acks: list[Any] = []
        self._params: dict[str, tuple[float, int, int, int]] = {}  # name -> value, type, index, count
        self._streams: list[SetpointStream | MessageStream] = []
        self._next_heartbeat_s = self.clock.now()
        self._last_heartbeat_s: float | None = None
        self._last_heartbeat_wall = 0.0  # (time.monotonic of it)
        self._vehicle_time: tuple[float, float] | None = None  # (vehicle time_boot s, clock s) of the last stamp
        self._boot_s: float | None = None  # the autopilot's latest time since boot (reboot detection)
        self.reboots = 0  # reboots of the vehicle seen since connecting
        self._reboot_listeners: list[Callable[[float, float], None]] = []
        self._param_refresh: list[float] | None = None  # a re-read after a reboot: [next retry, tries left]
        self._link_ok = False
        self._link_listeners: list[Callable[[bool], None]] = []
        self._text_chunk: tuple[int, int] | None = None  # (id, chunk_seq) of the last STATUSTEXT chunk
        self._send_lock = threading.RLock()  # (held by the reading too: the poll below is not for two threads)
        # on UDP, whether a datagram is queued: asked before each read, a third of the cost of
        # the read that fails (EAGAIN, pymavlink's exception) where nothing came
        self._more_queued: Callable[[int], list] | None = None
        if isinstance(self.conn, mavutil.mavudp):
            poller = select.poll()
            poller.register(self.conn.port, select.POLLIN)
            self._more_queued = poller.poll
        self._state = threading.Condition()
        self._recorders: list[Any] = []
        self._closed = False
        self._thread: threading.Thread | None = None
        if not self.clock.lockstep:
            self._thread = threading.Thread(target=self._service_loop, name=f"mavlink {url}", daemon=True)
            self._thread.start()

    # -- context -------------------------------------------------------------------------
    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for rec in list(self._recorders):
            rec.close()
        self.conn.close()

    @property
    def local_port(self) -> int | None:
        """The UDP port this client listens on (useful with ``udpin:...:0``)."""
        sock = getattr(self.conn, "port", None)
        if isinstance(sock, socket.socket):
            return sock.getsockname()[1]
        return None

    @property
    def flavor(self) -> str:
        if self.autopilot == M.MAV_AUTOPILOT_PX4:
            return "px4"
        if self.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return "ardupilot"
        return "generic"

    # -- the link ------------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        with self._send_lock:
            self.mav.send(msg)
            for rec in self._recorders:
                rec.message(msg, self, outgoing=True)

    def send(self, msg: Any) -> None:
        """Send one message built with ``self.mav`` (its ``*_encode`` methods), as the client sends its
        own: under the send lock, and to the attached recorders."""
        self._send(msg)

    def pump(self) -> int:
        """Read and handle everything that has arrived; returns how many messages. On UDP each
        datagram is read whole (:func:`fcu.mavlink.wire.scan`, or pymavlink's parser for
        anything but whole unsigned MAVLink 2 packets) and its messages taken (:meth:`_take`:
        decoded only where something wants them), without mavutil's per-message bookkeeping
        (its message tables and loss counts: the client keeps its own, ``latest`` and ``counts``)."""
        with self._send_lock:
            return self._read_all()

    def _read_all(self) -> int:
        """:meth:`pump`, the send lock held."""
        n = 0
        conn = self.conn
        datagrams = isinstance(conn, mavutil.mavudp)
        more = self._more_queued
        while not self._closed:
            try:
                if datagrams:  # a whole datagram at a time (mavutil's reading: the peer heard is answered)
                    if more is not None and not more(0):  # (cheaper than the read that fails at the end)
                        break
                    data = conn.recv()
                    if not data:
                        break
                    if conn.first_byte:
                        conn.auto_mavlink_version(data)
                    # (bytes left over from a datagram before: pymavlink's parser carries on from them)
                    packets = None if conn.mav.buf_len() else scan_datagram(conn.mav, data)
                    if packets is not None:
                        n += self._take(packets)
                        continue
                    msgs = conn.mav.parse_buffer(data) or []
                else:
                    msg = conn.recv_msg()
                    if msg is None:
                        break
                    msgs = [msg]
            except (OSError, ValueError):
                break
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    continue
                n += 1
                self._handle(msg)
        if n:
            with self._state:
                self._state.notify_all()
        return n

    def _take(self, packets: list[Frame]) -> int:
        """The packets of one datagram: each decoded and handled at once when something wants
        every one of its kind (the client itself, a subscriber, a recorder); otherwise kept
        undecoded as the latest of its kind (:class:`LatestMessages`) and counted, and the
        vehicle's clock and boot followed from the last of them to carry a time since boot
        (as :meth:`_book` would follow them message by message). Returns how many messages."""
        subscribers = self._subscribers
        everything = bool(self._recorders) or bool(subscribers.get(None))
        now = self.clock.now()
        n = 0
        target = self.target_system
        kept = self.latest._packets
        counts = self.counts
        window = self._rate_window
        pending = self._pending
        # the last packets kept undecoded that have a time since boot: of any component (the
        # clock), of the vehicle's own (its boot)
        stamped: Frame | None = None
        own: Frame | None = None
        for packet in packets:
            kind = packet.name
            if everything or kind in _EAGER or subscribers.get(kind):
                if stamped is not None:  # (the clock followed in the packets' order)
                    self._book_stamps(stamped, own, now)
                    stamped = own = None
                try:
                    self._handle(packet.message())
                except ValueError:  # (fields that do not unpack: bad data, not a message)
                    continue
                n += 1
                target = self.target_system
                continue
            n += 1
            if target and packet.src_system != target:
                continue
            kept[kind] = packet
            counts[kind] = counts.get(kind, 0) + 1
            window.append((now, kind))
            if packet.has_boot_time:
                stamped = packet
                if target and packet.src_component == self.target_component:
                    own = packet
            if kind in _LATEST_HANDLERS:
                pending.add(kind)
        if stamped is not None:
            self._book_stamps(stamped, own, now)
        return n

    def _book_stamps(self, last: Frame, own: Frame | None, now: float) -> None:
        """The vehicle's clock followed from the ``last`` packet with a time since boot, and
        its boot from ``own``, the last of them from the vehicle's component (if any)."""
        boot_ms = last.time_boot_ms
        assert boot_ms is not None
        self._follow_clock(boot_ms, own.time_boot_ms if own is not None else None, now)

    def _follow_clock(self, boot_ms: int, own_ms: int | None, now: float) -> None:
        """The vehicle's clock at ``boot_ms`` now (a message's time since boot), and its boot
        checked against ``own_ms`` (one from the vehicle's own component; None: none came)."""
        self._vehicle_time = (boot_ms / 1000.0, now)
        if own_ms is not None:
            self._check_boot(own_ms / 1000.0)

    def _book(self, kind: str, component: int, boot_ms: int | None, now: float) -> None:
        """A message of ``kind`` from ``component`` came at ``now`` (the client's clock; its
        time since boot ``boot_ms``, None if it has none): counted, and the vehicle's clock and
        boot followed."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self._rate_window.append((now, kind))
        if boot_ms is not None:
            own = bool(self.target_system) and component == self.target_component
            self._follow_clock(boot_ms, boot_ms if own else None, now)

    @property
    def telemetry(self) -> Telemetry:
        """The latest of each kind of telemetry. A kind whose messages were kept undecoded is
        brought up to date from the latest of them when asked for."""
        pending = self._pending
        while pending:
            try:
                kind = pending.pop()
            except KeyError:  # (emptied by another thread meanwhile)
                break
            msg = self.latest.get(kind)
            if msg is not None:
                _LATEST_HANDLERS[kind](self, msg)
        return self._telemetry

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS or msg.autopilot == M.MAV_AUTOPILOT_INVALID:
                return  # another ground station
            if self.target_system == 0:
                self.target_system = src
                self.target_component = msg.get_srcComponent()
            if src != self.target_system:
                return
            self.autopilot = msg.autopilot
            self.vehicle_type = msg.type
            t = self._telemetry
            t.mode = mavutil.mode_string_v10(msg)
            t.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            t.system_status = msg.system_status
            self._last_heartbeat_s = self.clock.now()
            self._last_heartbeat_wall = time.monotonic()
            if not self._link_ok:
                self._set_link(True)
        elif self.target_system and src != self.target_system:
            return
        self.latest.put(kind, msg)
        self._book(kind, msg.get_srcComponent(), getattr(msg, "time_boot_ms", None), self.clock.now())
        handler = _LATEST_HANDLERS.get(kind) or _EAGER.get(kind)
        if handler is not None:
            self._pending.discard(kind)
            handler(self, msg)
        for rec in self._recorders:
            rec.message(msg, self, outgoing=False)
        for key in (kind, None):
            for callback in self._subscribers.get(key, ()):
                callback(msg)

    # per-message telemetry updates
    def _on_local_position_ned(self, m: Any) -> None:
        self._telemetry.position = Position(m.time_boot_ms / 1000.0, m.x, m.y, m.z, m.vx, m.vy, m.vz)

    def _on_attitude(self, m: Any) -> None:
        self._telemetry.attitude = Attitude(m.time_boot_ms / 1000.0, m.roll, m.pitch, m.yaw,
                                           m.rollspeed, m.pitchspeed, m.yawspeed)

    def _on_global_position_int(self, m: Any) -> None:
        self._telemetry.global_position = GlobalPosition(m.time_boot_ms / 1000.0, m.lat / 1e7, m.lon / 1e7,
                                                        m.alt / 1000.0, m.relative_alt / 1000.0)

    def _on_gps_raw_int(self, m: Any) -> None:
        self._telemetry.gps = Gps(int(m.fix_type), int(m.satellites_visible), m.lat / 1e7, m.lon / 1e7)

    def _on_home_position(self, m: Any) -> None:
        self._telemetry.home = Home(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0, m.x, m.y, m.z)

    def _on_extended_sys_state(self, m: Any) -> None:
        self._telemetry.landed_state = _LANDED_NAMES.get(m.landed_state, str(m.landed_state))

    def _on_sys_status(self, m: Any) -> None:
        remaining = None if m.battery_remaining < 0 else m.battery_remaining / 100.0
        self._telemetry.battery = Battery(m.voltage_battery / 1000.0, remaining)

    def _on_position_target_local_ned(self, m: Any) -> None:
        self._telemetry.target = Position(m.time_boot_ms / 1000.0, m.x, m.y, m.z, m.vx, m.vy, m.vz)

    def _on_statustext(self, m: Any) -> None:
        # MAVLink 2 splits a text longer than 50 characters into chunks with one id and a
        # chunk_seq: put them back together as one text
        chunk_id, seq = int(getattr(m, "id", 0) or 0), int(getattr(m, "chunk_seq", 0) or 0)
        texts = self._telemetry.status_texts
        if chunk_id and seq > 0 and texts and self._text_chunk == (chunk_id, seq - 1):
            t, severity, text = texts[-1]
            texts[-1] = (t, severity, text + m.text)
        else:
            texts.append((self.clock.now(), m.severity, m.text))
        self._text_chunk = (chunk_id, seq) if chunk_id else None

    def _check_boot(self, boot_s: float) -> None:
        """The autopilot's time since boot going backwards (by more than REBOOT_BACKSTEP_S) is a
        new boot: counted, told, and the parameters read again."""
        before = self._boot_s
        self._boot_s = boot_s
        if before is None or boot_s >= before - REBOOT_BACKSTEP_S:
            if before is not None and boot_s < before:
                self._boot_s = before  # a reordered datagram: keep the newest
            return
        self.reboots += 1
        self._telemetry.status_texts.append(
            (self.clock.now(), M.MAV_SEVERITY_NOTICE,
             f"vehicle rebooted: time since boot {before:.1f} s -> {boot_s:.1f} s; reading the parameters again"))
        self._params.clear()  # the old boot's values; a new one may have others
        self._param_refresh = [self.clock.now(), float(PARAM_REFRESH_TRIES)]
        self._refresh_params()
        for listener in list(self._reboot_listeners):
            listener(before, boot_s)

    def _refresh_params(self) -> None:
        """The parameter re-read after a reboot, one round: the whole list the first time and
        while nothing came, then the missing indices; done when the list is complete."""
        state = self._param_refresh
        if state is None:
            return
        now = self.clock.now()
        count = next(iter(self._params.values()))[3] if self._params else None
        if count is not None and len(self._params) >= count:
            self._param_refresh = None
            return
        if now + 1e-9 < state[0]:
            return
        if state[1] <= 0:
            self._param_refresh = None
            self._telemetry.status_texts.append(
                (now, M.MAV_SEVERITY_WARNING, f"parameters after the reboot: {len(self._params)} of "
                 f"{count if count is not None else '?'} read, giving up"))
            return
        state[0], state[1] = now + PARAM_REFRESH_RETRY_S, state[1] - 1
        if count is None:
            self._send(self.mav.param_request_list_encode(self.target_system, self.target_component))
            return
        have = {v[2] for v in self._params.values()}
        for index in range(count):
            if index not in have:
                self._send(self.mav.param_request_read_encode(self.target_system, self.target_component, b"", index))

    def _on_command_ack(self, m: Any) -> None:
        self._acks.append(m)

    def _on_param_value(self, m: Any) -> None:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        self._params[name.rstrip("\x00")] = (m.param_value, m.param_type, m.param_index, m.param_count)

    def _set_link(self, ok: bool) -> None:
        self._link_ok = ok
        for listener in self._link_listeners:
            listener(ok)

    # -- periodic work and waiting -------------------------------------------------------
    def _due(self) -> float:
        """The clock time of the next periodic message."""
        due = self._next_heartbeat_s
        if self._param_refresh is not None:
            due = min(due, self._param_refresh[0])
        for s in self._streams:
            due = min(due, s.next_due())
        return due

    def _run_due(self) -> None:
        now = self.clock.now()
        if now + 1e-9 >= self._next_heartbeat_s:
            self._send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                   M.MAV_STATE_ACTIVE, 3))
            self._next_heartbeat_s = now + 1.0
        for s in list(self._streams):
            while not s.stopped and now + 1e-9 >= s.next_due():
                s.fire()
            if s.stopped:
                self._streams.remove(s)
        if self._link_ok and self._last_heartbeat_s is not None and now - self._last_heartbeat_s > LINK_TIMEOUT_S \
                and (self.clock.lockstep or time.monotonic() - self._last_heartbeat_wall > LINK_TIMEOUT_S):
            # (and on the wall clock too: a vehicle run faster than real time that stalls a moment
            # stops its own clock, though the client's, run at its rate, goes on)
            self._set_link(False)
        if self._param_refresh is not None:
            self._refresh_params()

    def _service(self) -> None:
        with self._send_lock:
            self._read_all()
            self._run_due()

    def _service_loop(self) -> None:
        while not self._closed:
            try:
                self._service()
            except Exception as exc:  # keep the link alive; say what went wrong once per kind
                self._telemetry.status_texts.append((self.clock.now(), M.MAV_SEVERITY_ERROR, f"client: {exc!r}"))
            wait = max(0.0, min(0.005, self._due() - self.clock.now()))
            try:  # woken by the next message: an answer is read at once, not after the whole wait
                self.conn.select(wait)
            except (OSError, ValueError):  # closed meanwhile
                time.sleep(wait)

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` pass: in lock-step, fly them (periodic messages sent when due);
        on the wall clock, sleep."""
        if not (math.isfinite(seconds) and seconds >= 0):
            raise GroundStationError(f"advance: seconds must be a finite number >= 0, got {seconds!r}")
        self._run_until(self.clock.now() + seconds, None)

    def advance_until(self, condition: Callable[[], bool], timeout_s: float, what: str = "the condition") -> None:
        """Advance until ``condition()`` holds; :class:`LinkTimeout` after ``timeout_s``
        (simulated seconds in lock-step)."""
        if not self._run_until(self.clock.now() + timeout_s, condition):
            raise LinkTimeout(f"{self.url}: {what} did not happen within {timeout_s:g} s")

    wait_until = advance_until

    def _run_until(self, t_goal: float, condition: Callable[[], bool] | None) -> bool:
        clock = self.clock
        if clock.lockstep:
            clock.sleep(0.0)  # the vehicle handles what was sent and answers, no time passing
            self._service()
            while True:
                if condition is not None and condition():
                    return True
                now = clock.now()
                if now >= t_goal - 1e-9:
                    return condition is None
                # conditions are looked at every 10 ms; plain advances read the socket at
                # least every 50 ms (a UDP receive buffer holds a few hundred datagrams)
                step = min(t_goal, self._due(), now + (0.01 if condition is not None else 0.05)) - now
                clock.sleep(max(step, 0.001))
                self._service()
        while True:
            if condition is not None and condition():
                return True
            now = clock.now()
            if now >= t_goal:
                return condition is None
            with self._state:
                self._state.wait(timeout=min(0.01, t_goal - now))

    def unix_time(self) -> float:
        """UNIX time (s) for log stamps: the wall clock, or derived from lock-step time."""
        return LOCKSTEP_EPOCH_S + self.clock.now() if self.clock.lockstep else time.time()

    @property
    def vehicle_time_s(self) -> float:
        """The vehicle's time since boot, from its last time-stamped message and the
        client's clock since."""
        if self._vehicle_time is None:
            return 0.0
        t_vehicle, t_clock = self._vehicle_time
        return t_vehicle + (self.clock.now() - t_clock)

    @property
    def link_ok(self) -> bool:
        """A heartbeat arrived within the last LINK_TIMEOUT_S (of the client's clock, and of the
        wall clock unless in lock-step)."""
        return self._link_ok

    def on_link_change(self, listener: Callable[[bool], None]) -> None:
        """Call ``listener(True/False)`` when the link comes back or is lost."""
        self._link_listeners.append(listener)

    def on_reboot(self, listener: Callable[[float, float], None]) -> None:
        """Call ``listener(before_s, after_s)`` (the vehicle's time since boot before and after)
        when the vehicle is seen to have rebooted."""
        self._reboot_listeners.append(listener)

    @property
    def params_refreshing(self) -> bool:
        """The parameters are being read again after a reboot (not yet all of them)."""
        return self._param_refresh is not None

    def cached_params(self) -> dict[str, float]:
        """The parameter values the vehicle has sent since connecting (or since its last
        reboot), decoded, by name: what :meth:`get_param`, :meth:`set_param`, :meth:`params`
        and the re-read after a reboot brought."""
        return {name: self._decode(v[0], v[1]) for name, v in sorted(list(self._params.items()))}

    def subscribe(self, kind: str | None, callback: Callable[[Any], None]) -> Callable[[], None]:
        """Call ``callback(msg)`` for every message of type ``kind`` (None: every message)
        from the vehicle; returns a function that unsubscribes."""
        self._subscribers.setdefault(kind, []).append(callback)
        return lambda: self._subscribers.get(kind, []).remove(callback)

    def rates_hz(self, window_s: float = 2.0) -> dict[str, float]:
        """Messages per second of each type over the last ``window_s`` of the clock."""
        now = self.clock.now()
        while self._rate_window and now - self._rate_window[0][0] > window_s:
            self._rate_window.popleft()
        out: dict[str, float] = {}
        for _, kind in list(self._rate_window):  # a copy: the service thread appends meanwhile
            out[kind] = out.get(kind, 0.0) + 1.0 / window_s
        return out

    def recent_texts(self, since_s: float) -> list[str]:
        return [text for t, _, text in list(self.telemetry.status_texts) if t >= since_s]

    # -- connection ----------------------------------------------------------------------
    def wait_heartbeat(self, timeout_s: float = 10.0) -> None:
        """Wait for the vehicle's heartbeat; :class:`LinkTimeout` names the URL."""
        if not self._run_until(self.clock.now() + timeout_s, lambda: self.autopilot is not None):
            raise LinkTimeout(f"{self.url}: no heartbeat from a vehicle within {timeout_s:g} s "
                              "(is it running, and sending to this address?)")

    def wait_ready(self, timeout_s: float = 10.0) -> None:
        """The heartbeat, then the home, local and global positions (asked for with
        REQUEST_MESSAGE where not yet streamed), so that ``telemetry`` has them all."""
        self.wait_heartbeat(timeout_s)
        wanted = (("home", M.MAVLINK_MSG_ID_HOME_POSITION), ("position", M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
                  ("global_position", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT))
        for field, msg_id in wanted:
            if getattr(self.telemetry, field) is None:
                try:
                    self.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
                except CommandRefused:
                    continue  # an autopilot that does not serve it: it comes with its stream
        self.advance_until(lambda: all(getattr(self.telemetry, f) is not None for f, _ in wanted), timeout_s,
                           "home, local and global position")

    def _need_vehicle(self) -> None:
        if self.autopilot is None:
            self.wait_heartbeat()

    # -- commands ------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout_s: float = 1.0, retries: int = 3) -> int:
        """COMMAND_LONG, retried (with the confirmation count) until its COMMAND_ACK comes.
        Returns MAV_RESULT_ACCEPTED; raises :class:`CommandRefused` for any other result
        (with the vehicle's STATUSTEXT as the reason) and :class:`LinkTimeout` without an answer."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        return self._command(lambda c: self.mav.command_long_encode(self.target_system, self.target_component,
                                                                    command, c, *p), command, timeout_s, retries)

    def command_int(self, command: int, frame: int, params: Iterable[float], x: int, y: int, z: float,
                    timeout_s: float = 1.0, retries: int = 3) -> int:
        """COMMAND_INT (x, y in degrees * 1e7), otherwise as :meth:`command`."""
        p = [float(v) for v in params] + [0.0] * 4
        return self._command(lambda c: self.mav.command_int_encode(self.target_system, self.target_component,
                                                                   frame, command, 0, 0, *p[:4], x, y, z),
                             command, timeout_s, retries)

    def _command(self, encode: Callable[[int], Any], command: int, timeout_s: float, retries: int) -> int:
        self._need_vehicle()
        t_sent = self.clock.now()
        for attempt in range(retries + 1):
            self._acks.clear()
            self._send(encode(attempt))
            ack = None

            def answered() -> bool:
                nonlocal ack
                for a in self._acks:
                    if a.command == command and a.result != M.MAV_RESULT_IN_PROGRESS:
                        ack = a
                        return True
                return False

            if self._run_until(self.clock.now() + timeout_s, answered):
                assert ack is not None
                if ack.result == M.MAV_RESULT_ACCEPTED:
                    return ack.result
                reason = "; ".join(self.recent_texts(t_sent))
                if not reason and not self.clock.lockstep:  # a reason may trail its ACK
                    self._run_until(self.clock.now() + 0.1, lambda: bool(self.recent_texts(t_sent)))
                    reason = "; ".join(self.recent_texts(t_sent))
                raise CommandRefused(command, ack.result, reason)
        raise LinkTimeout(f"{self.url}: no COMMAND_ACK for {command_name(command)} after {retries + 1} tries "
                          f"of {timeout_s:g} s")

    def arm(self, force: bool = False, timeout_s: float = 3.0) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_MAGIC if force else 0)
        self.advance_until(lambda: self.telemetry.armed, timeout_s, "arming")

    def disarm(self, force: bool = False, timeout_s: float = 3.0) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_MAGIC if force else 0)
        self.advance_until(lambda: not self.telemetry.armed, timeout_s, "disarming")

    # modes: pymavlink's names (PX4: px4_map; ArduCopter: mode_mapping_acm)
    def mode_names(self) -> list[str]:
        self._need_vehicle()
        if self.flavor == "px4":
            return list(mavutil.px4_map)
        return list(mavutil.mode_mapping_acm.values())

    def set_mode(self, name: str, timeout_s: float = 3.0) -> None:
        """Change mode by the flavor's mode name (``OFFBOARD``, ``LOITER``, ``GUIDED``, ``LAND`` ...)."""
        self._need_vehicle()
        key = name.upper()
        if self.flavor == "px4":
            if key not in mavutil.px4_map:
                raise GroundStationError(f"unknown PX4 mode {name!r}; known: {', '.join(mavutil.px4_map)}")
            base, main, sub = mavutil.px4_map[key]
            self.command(M.MAV_CMD_DO_SET_MODE, base, main, sub)
        else:
            numbers = {v: k for k, v in mavutil.mode_mapping_acm.items()}
            if key not in numbers:
                raise GroundStationError(f"unknown ArduCopter mode {name!r}; known: {', '.join(numbers)}")
            self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, numbers[key])
        self.advance_until(lambda: self.telemetry.mode == key, timeout_s, f"mode {key}")

    @property
    def offboard_mode(self) -> str:
        """The mode that follows streamed setpoints: OFFBOARD (PX4) or GUIDED (ArduPilot)."""
        return "OFFBOARD" if self.flavor == "px4" else "GUIDED"

    @property
    def hold_mode(self) -> str:
        return "LOITER"

    def hold(self) -> None:
        self.set_mode(self.hold_mode)

    def takeoff(self, altitude_m: float | None = None) -> None:
        """Take off to ``altitude_m`` above home (None: the vehicle's default, PX4's
        MIS_TAKEOFF_ALT). Returns when the command is accepted, not at the altitude; PX4
        accepts it before arming and climbs at arming, ArduPilot wants GUIDED and armed."""
        self._need_vehicle()
        if altitude_m is not None and not (math.isfinite(altitude_m) and altitude_m > 0):
            raise GroundStationError(f"takeoff altitude must be a number > 0 m, got {altitude_m!r}")
        if self.flavor == "px4":
            alt = math.nan
            if altitude_m is not None:
                home = self.home()
                alt = home.altitude_amsl_m + altitude_m  # PX4: param7 is AMSL
            self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt)
        else:
            if self.telemetry.mode != "GUIDED":
                self.set_mode("GUIDED")
            self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.5 if altitude_m is None else altitude_m)

    def land(self) -> None:
        self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def return_to_launch(self) -> None:
        self.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def home(self, timeout_s: float = 3.0) -> Home:
        """The home position (asked for with REQUEST_MESSAGE if not yet known)."""
        if self.telemetry.home is None:
            self.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
            self.advance_until(lambda: self.telemetry.home is not None, timeout_s, "HOME_POSITION")
        assert self.telemetry.home is not None
        return self.telemetry.home

    def position(self, timeout_s: float = 3.0) -> Position:
        if self.telemetry.position is None:
            self.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
            self.advance_until(lambda: self.telemetry.position is not None, timeout_s, "LOCAL_POSITION_NED")
        assert self.telemetry.position is not None
        return self.telemetry.position

    def goto_global(self, latitude_deg: float, longitude_deg: float, altitude_amsl_m: float,
                    yaw_deg: float | None = None) -> None:
        """Fly to a geodetic point and hold there: DO_REPOSITION as QGroundControl sends it
        (PX4), or a GLOBAL_INT position target in GUIDED (ArduPilot)."""
        self._need_vehicle()
        if not (-90 <= latitude_deg <= 90 and -180 <= longitude_deg <= 180 and math.isfinite(altitude_amsl_m)):
            raise GroundStationError(f"goto: latitude/longitude/altitude out of range: "
                                     f"{latitude_deg!r}, {longitude_deg!r}, {altitude_amsl_m!r}")
        yaw = math.nan if yaw_deg is None else math.radians(yaw_deg)
        lat, lon = int(round(latitude_deg * 1e7)), int(round(longitude_deg * 1e7))
        if self.flavor == "px4":
            self.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL,
                             (-1.0, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, yaw), lat, lon, altitude_amsl_m)
        else:
            if self.telemetry.mode != "GUIDED":
                self.set_mode("GUIDED")
            mask = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW_RATE | (IGNORE_YAW if yaw_deg is None else 0)
            self._send(self.mav.set_position_target_global_int_encode(
                self._time_boot_ms(), self.target_system, self.target_component, M.MAV_FRAME_GLOBAL_INT, mask,
                lat, lon, altitude_amsl_m, 0, 0, 0, 0, 0, 0, 0.0 if yaw_deg is None else yaw, 0))

    def orbit(self, radius_m: float, speed_m_s: float = math.nan, yaw_behaviour: int | None = None,
              center_deg: tuple[float, float] | None = None, altitude_amsl_m: float = math.nan) -> None:
        """MAV_CMD_DO_ORBIT as PX4 (and MAVSDK's ``do_orbit``) takes it: ``radius_m`` > 0
        clockwise seen from above, < 0 counter-clockwise; NaN or None: the vehicle's default
        (or, while orbiting, the value in force); the centre ``(lat, lon)`` deg, None: where
        the vehicle is."""
        self._need_vehicle()
        if center_deg is None:
            x = y = 0x7FFFFFFF  # INT32_MAX: the current position
        else:
            lat, lon = center_deg
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise GroundStationError(f"orbit: centre {lat!r}, {lon!r} out of range")
            x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
        yaw = math.nan if yaw_behaviour is None else float(yaw_behaviour)
        self.command_int(M.MAV_CMD_DO_ORBIT, M.MAV_FRAME_GLOBAL, (radius_m, speed_m_s, yaw, math.nan), x, y,
                         altitude_amsl_m)

    def inject_failure(self, unit: str, kind: str = "off", instance: int = 0) -> None:
        """MAV_CMD_INJECT_FAILURE by names: ``unit`` gps, baro, mag, motor, rc, mavlink ...
        (or MAVLink's FAILURE_UNIT name), ``kind`` off, stuck, garbage, wrong, slow, delayed,
        intermittent, or ok to end it; ``instance`` the motor (1-4, 0 all). The vehicle must
        allow it (PX4: SYS_FAILURE_EN 1); a refusal raises :class:`CommandRefused`."""
        name = FAILURE_UNITS.get(unit.lower(), unit.upper())
        unit_value = getattr(M, f"FAILURE_UNIT_{name}", None)
        kind_value = getattr(M, f"FAILURE_TYPE_{kind.upper()}", None)
        if unit_value is None:
            raise GroundStationError(f"failure unit {unit!r} unknown; known: {', '.join(FAILURE_UNITS)} or "
                                     "a MAVLink FAILURE_UNIT name")
        if kind_value is None:
            raise GroundStationError(f"failure type {kind!r} unknown: off, stuck, garbage, wrong, slow, delayed, "
                                     "intermittent or ok")
        self.command(M.MAV_CMD_INJECT_FAILURE, unit_value, kind_value, instance)

    def follow_target(self, latitude_deg: float, longitude_deg: float, altitude_amsl_m: float,
                      velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """One FOLLOW_TARGET report (position and velocity), as a follow-me ground station
        streams it; the vehicle follows it in its follow mode (PX4 FOLLOWME, ArduPilot FOLLOW)."""
        values = (latitude_deg, longitude_deg, altitude_amsl_m, *velocity_ned_m_s)
        if not all(math.isfinite(v) for v in values) or not (-90 <= latitude_deg <= 90
                                                               and -180 <= longitude_deg <= 180):
            raise GroundStationError(f"follow target: position or velocity out of range: {values}")
        self._need_vehicle()
        self.send(self.mav.follow_target_encode(
            int(self.clock.now() * 1000) & 0xFFFFFFFFFFFFFFFF, 0b11, int(round(latitude_deg * 1e7)),
            int(round(longitude_deg * 1e7)), altitude_amsl_m, [float(v) for v in velocity_ned_m_s], [0.0] * 3,
            [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0))

    @property
    def follow_mode(self) -> str:
        return "FOLLOWME" if self.flavor == "px4" else "FOLLOW"

    def goto(self, north_m: float, east_m: float, down_m: float, yaw_deg: float | None = None) -> None:
        """Fly to a point of the local NED frame, converted to a geodetic one about the
        vehicle's present global and local positions."""
        for name, v in (("north_m", north_m), ("east_m", east_m), ("down_m", down_m)):
            if not math.isfinite(v):
                raise GroundStationError(f"goto: {name} must be a finite number, got {v!r}")
        here = self.position()
        if self.telemetry.global_position is None:
            self.advance_until(lambda: self.telemetry.global_position is not None, 3.0, "GLOBAL_POSITION_INT")
        g = self.telemetry.global_position
        assert g is not None
        lat, lon, alt = frames.global_from_local_ned(north_m - here.north_m, east_m - here.east_m,
                                                     down_m - here.down_m, g.latitude_deg, g.longitude_deg,
                                                     g.altitude_amsl_m)
        self.goto_global(lat, lon, alt, yaw_deg)

    # -- setpoints -----------------------------------------------------------------------
    def _time_boot_ms(self) -> int:
        return int(round(self.vehicle_time_s * 1000.0)) & 0xFFFFFFFF

    def send_setpoint(self, sp: Setpoint) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED in the LOCAL_NED frame."""
        v = sp.velocity_ned_m_s or (0.0, 0.0, 0.0)
        a = sp.acceleration_ned_m_s2 or (0.0, 0.0, 0.0)
        yaw = 0.0 if sp.yaw_rad is None else frames.wrap_pi(sp.yaw_rad)
        rate = 0.0 if sp.yaw_rate_rad_s is None else sp.yaw_rate_rad_s
        fields = (self._time_boot_ms(), self.target_system, self.target_component, M.MAV_FRAME_LOCAL_NED,
                  sp.type_mask(), sp.north_m, sp.east_m, sp.down_m, *v, *a, yaw, rate)
        if self._packs_setpoints and not self._recorders and self.mav.send_callback is None:
            with self._send_lock:  # (a recorder reads the message's fields: it gets pymavlink's)
                send_packed(self.mav, _SETPOINT_LOCAL(*fields))
            return
        self._send(self.mav.set_position_target_local_ned_encode(*fields))

    def stream_setpoints(self, source: SetpointSource, rate_hz: float = 50.0,
                         duration_s: float | None = None) -> SetpointStream:
        """Send setpoints at ``rate_hz`` from now on (the first at once): a fixed one, or
        ``source(t)`` with t the seconds since the stream began (up to ``duration_s``)."""
        self._need_vehicle()
        stream = SetpointStream(self, source, rate_hz, duration_s)
        with self._send_lock:
            self._streams.append(stream)
            stream.fire()
        return stream

    def stream_message(self, build: Callable[[], Any], rate_hz: float) -> MessageStream:
        """Send ``build()`` (a message made with ``self.mav``'s ``*_encode``) at ``rate_hz``
        from now on, the first at once: MANUAL_CONTROL from a joystick, for one. Stopped by
        ``stop()`` or :meth:`stop_streams`."""
        self._need_vehicle()
        stream = MessageStream(self, build, rate_hz)
        with self._send_lock:
            self._streams.append(stream)
            stream.fire()
        return stream

    def stop_streams(self) -> None:
        with self._send_lock:
            for s in self._streams:
                s.stop()
            self._streams.clear()

    def start_offboard(self, source: SetpointSource, rate_hz: float = 50.0,
                       duration_s: float | None = None) -> SetpointStream:
        """Stream setpoints and switch to the offboard mode, as MAVSDK's ``offboard.start``
        does: the first setpoint goes out before the mode change. The stream's time starts
        again at 0 when the vehicle has accepted the mode."""
        stream = self.stream_setpoints(source, rate_hz, duration_s)
        try:
            self.set_mode(self.offboard_mode)
        except GroundStationError:
            stream.stop()
            raise
        with self._send_lock:
            if stream.elapsed_s > 1e-9:
                stream.restart()
                stream.fire()
        return stream

    # -- parameters ----------------------------------------------------------------------
    def get_param(self, name: str, timeout_s: float = 1.0, retries: int = 3) -> float:
        """A parameter's value, decoded from the flavor's encoding (PX4: integers bytewise)."""
        self._need_vehicle()
        if len(name) > 16:
            raise ParamError(f"parameter {name!r}: ids have at most 16 characters")
        for _ in range(retries + 1):
            self._params.pop(name, None)
            self._send(self.mav.param_request_read_encode(self.target_system, self.target_component,
                                                          name.encode(), -1))
            if self._run_until(self.clock.now() + timeout_s, lambda: name in self._params):
                return self._decode(*self._params[name][:2])
        raise ParamError(f"{self.url}: parameter {name!r}: no answer (is it a parameter of this vehicle?)")

    def set_param(self, name: str, value: float, timeout_s: float = 1.0, retries: int = 3) -> float:
        """Set a parameter and return the value the vehicle echoes; :class:`ParamError`
        when the echo keeps another value (the vehicle refused it, with its reason)."""
        self._need_vehicle()
        if not math.isfinite(value):
            raise ParamError(f"parameter {name}: value must be finite, got {value!r}")
        if name not in self._params:
            self.get_param(name, timeout_s, retries)
        ptype = self._params[name][1]
        wire = self._encode(value, ptype)
        t_sent = self.clock.now()
        for _ in range(retries + 1):
            self._params.pop(name, None)
            self._send(self.mav.param_set_encode(self.target_system, self.target_component, name.encode(),
                                                 wire, ptype))
            if self._run_until(self.clock.now() + timeout_s, lambda: name in self._params):
                got = self._decode(*self._params[name][:2])
                if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-6):
                    reason = "; ".join(self.recent_texts(t_sent)) or "the vehicle kept its value"
                    raise ParamError(f"parameter {name}: {value:g} not taken, it is {got:g} ({reason})")
                return got
        raise ParamError(f"{self.url}: parameter {name!r}: no PARAM_VALUE echo")

    def param_type(self, name: str) -> int | None:
        """The MAV_PARAM_TYPE the vehicle last reported for ``name`` (None if not yet seen)."""
        entry = self._params.get(name)
        return None if entry is None else int(entry[1])

    def params(self, timeout_s: float = 10.0) -> dict[str, float]:
        """Every parameter (PARAM_REQUEST_LIST), missing ones asked for again by index."""
        self._need_vehicle()
        self._params.clear()
        self._send(self.mav.param_request_list_encode(self.target_system, self.target_component))

        def complete() -> bool:
            if not self._params:
                return False
            count = next(iter(self._params.values()))[3]
            return len(self._params) >= count

        t_end = self.clock.now() + timeout_s
        while not self._run_until(min(t_end, self.clock.now() + 1.0), complete):
            if self.clock.now() >= t_end:
                raise ParamError(f"{self.url}: parameter list incomplete after {timeout_s:g} s "
                                 f"({len(self._params)} received)")
            if self._params:
                count = next(iter(self._params.values()))[3]
                have = {v[2] for v in self._params.values()}
                for index in range(count):
                    if index not in have:
                        self._send(self.mav.param_request_read_encode(self.target_system, self.target_component,
                                                                      b"", index))
        return {name: self._decode(v[0], v[1]) for name, v in sorted(self._params.items())}

    def _int_type(self, ptype: int) -> bool:
        return ptype in (M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT16,
                         M.MAV_PARAM_TYPE_UINT16, M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32)

    def _decode(self, wire: float, ptype: int) -> float:
        if self._int_type(ptype) and self.flavor == "px4":
            return float(struct.unpack("<i", struct.pack("<f", wire))[0])
        return float(wire)

    def _encode(self, value: float, ptype: int) -> float:
        if self._int_type(ptype) and self.flavor == "px4":
            return struct.unpack("<f", struct.pack("<i", int(round(value))))[0]
        return float(round(value)) if self._int_type(ptype) else float(value)

    # -- streams -------------------------------------------------------------------------
    def set_message_rate(self, message: str, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL for one message (0 Hz: stop it)."""
        msg_id = getattr(M, f"MAVLINK_MSG_ID_{message.upper()}", None)
        if msg_id is None:
            raise GroundStationError(f"unknown message {message!r}")
        interval = -1.0 if rate_hz == 0 else 1e6 / rate_hz
        self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)

    def attach(self, recorder: Any) -> None:
        """Give ``recorder.message(msg, client, outgoing)`` every message in and out."""
        self._recorders.append(recorder)

    def detach(self, recorder: Any) -> None:
        if recorder in self._recorders:
            self._recorders.remove(recorder)


class LatestMessages(Mapping[str, Any]):
    """The latest message of each kind that came (kind -> pymavlink message; read-only). A
    message that nothing handled as it came is kept undecoded and decoded when it is read:
    of a stream at 50 Hz that is read once a second, one message in fifty is decoded."""

    def __init__(self) -> None:
        self._msgs: dict[str, Any] = {}
        self._packets: dict[str, Frame] = {}

    def put(self, kind: str, msg: Any) -> None:
        self._msgs[kind] = msg
        self._packets.pop(kind, None)

    def __getitem__(self, kind: str) -> Any:
        packet = self._packets.pop(kind, None)
        if packet is not None:
            try:
                self._msgs[kind] = packet.message()
            except ValueError:  # (fields that do not unpack: the one before stays the latest)
                pass
        return self._msgs[kind]

    def __contains__(self, kind: object) -> bool:
        return kind in self._packets or kind in self._msgs

    def __iter__(self) -> Iterator[str]:
        return iter(list({**self._msgs, **self._packets}))

    def __len__(self) -> int:
        return len(self._msgs.keys() | self._packets.keys())


#: the handlers of the messages that keep only the latest telemetry of their kind (run when
#: the telemetry is next read, for a kind kept undecoded)
_LATEST_HANDLERS: dict[str, Callable[[Client, Any], None]] = {
    "LOCAL_POSITION_NED": Client._on_local_position_ned,
    "ATTITUDE": Client._on_attitude,
    "GLOBAL_POSITION_INT": Client._on_global_position_int,
    "GPS_RAW_INT": Client._on_gps_raw_int,
    "HOME_POSITION": Client._on_home_position,
    "EXTENDED_SYS_STATE": Client._on_extended_sys_state,
    "SYS_STATUS": Client._on_sys_status,
    "POSITION_TARGET_LOCAL_NED": Client._on_position_target_local_ned,
}
#: the kinds the client handles as each comes (every message counts: a heartbeat, a text,
#: an answer), with their handlers (None: HEARTBEAT, handled in ``_handle`` itself)
_EAGER: dict[str, Callable[[Client, Any], None] | None] = {
    "HEARTBEAT": None,
    "STATUSTEXT": Client._on_statustext,
    "COMMAND_ACK": Client._on_command_ack,
    "PARAM_VALUE": Client._on_param_value,
}
