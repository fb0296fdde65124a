"""The MAVLink edge of the emulator: it answers ground tools the way PX4 SITL does.

Messages become calls on :class:`fcu.vehicle.commander.Commander` and parameter changes on the
vehicle; telemetry goes out as streams at per-link rates. Frames convert only in
:mod:`fcu.frames` (through :class:`fcu.mavlink.telemetry.Context`). Time is the
vehicle's simulated time: streams, timeouts and ``time_boot_ms`` all run on it.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import math
import operator
import select
import struct
import time
from collections.abc import Callable, Iterator, Sequence

from pymavlink.dialects.v20 import ardupilotmega
from pymavlink.dialects.v20 import common as mavlink

from sim.errors import ConfigError
from sim.heap import freeze_startup

from .. import frames
from ..control.params import DEFAULTS, SPEC_BY_NAME, SPECS, ParamSet, ParamSpec
from ..vehicle import fleet as vehicle_fleet
from ..vehicle import simvehicle
from ..vehicle.ardupilot import ALIASES, Alias
from ..vehicle.commander import Outcome, Refusal, Setpoint
from ..vehicle.failures import SIM_PARAMS, SimParam
from ..vehicle.follow import Report
from ..vehicle.modes import Flavor, Mode, mode_from_custom, mode_name, px4_mode
from ..vehicle.plans import PlanItem, height_m
from ..vehicle.simvehicle import DT_S, SimVehicle
from ..vehicle.sticks import Sticks
from . import ftp, statestreams, telemetry
from .attitude import Refused, attitude_setpoint
from .clocked import ClockedLoop
from .flightlog import FlightLog
from .links import Link
from .mission import MissionService, home_plan_item

M = mavlink
FORCE_MAGIC = 21196
STATUSTEXT_CHUNK = 50
#: the state CSV of ``--log``: one row per 10 ms of simulated time (100 Hz)
STATE_LOG_INTERVAL_S = 0.01
#: A requested parameter list goes out PARAM_BURST PARAM_VALUEs at a time, one burst per
#: PARAM_BURST_INTERVAL_S of the protocol clock (wall-clock seconds when running on the wall
#: clock, simulated seconds in lock-step): 2,500 a second
PARAM_BURST = 25
PARAM_BURST_INTERVAL_S = 0.01
#: a COMMAND_LONG retry (confirmation > 0, the same bytes) within this long is acknowledged again, not redone
RETRY_WINDOW_S = 3.0
#: COMMAND_INT has no confirmation field: the same bytes from the same source within this long count
#: as a retry (PX4 does not deduplicate COMMAND_INT; kept short so a deliberate repeat is carried out)
COMMAND_INT_RETRY_WINDOW_S = 0.5

_RESULT = {
    None: M.MAV_RESULT_ACCEPTED,
    Refusal.DENIED: M.MAV_RESULT_DENIED,
    Refusal.TEMPORARILY_REJECTED: M.MAV_RESULT_TEMPORARILY_REJECTED,
    Refusal.FAILED: M.MAV_RESULT_FAILED,
    Refusal.UNSUPPORTED: M.MAV_RESULT_UNSUPPORTED,
}

# SET_POSITION_TARGET type_mask bits (set = ignore)
_IGN_X, _IGN_Y, _IGN_Z = 1, 2, 4
_IGN_VX, _IGN_VY, _IGN_VZ = 8, 16, 32
_IGN_AX, _IGN_AY, _IGN_AZ = 64, 128, 256
_FORCE = 512
_IGN_YAW, _IGN_YAW_RATE = 1024, 2048
_IGN_A = _IGN_AX | _IGN_AY | _IGN_AZ
#: SET_POSITION_TARGET_LOCAL_NED's frames: those taken, and those of the vehicle's body (the
#: vectors turned by its heading, the position counted from where it is)
_LOCAL_FRAMES = frozenset((M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                           M.MAV_FRAME_BODY_OFFSET_NED))
_BODY_FRAMES = frozenset((M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED))

#: The fields each type_mask group makes the vehicle use (a group is used when none of its
#: bits is set): SET_POSITION_TARGET_LOCAL_NED, then SET_POSITION_TARGET_GLOBAL_INT.
_LOCAL_FIELDS = ((_IGN_X | _IGN_Y, ("x", "y")), (_IGN_Z, ("z",)), (_IGN_VX | _IGN_VY, ("vx", "vy")),
                 (_IGN_VZ, ("vz",)), (_IGN_A, ("afx", "afy", "afz")), (_IGN_YAW, ("yaw",)),
                 (_IGN_YAW_RATE, ("yaw_rate",)))
_GLOBAL_FIELDS = ((_IGN_X | _IGN_Y | _IGN_Z, ("alt",)), (_IGN_VX | _IGN_VY | _IGN_VZ, ("vx", "vy", "vz")),
                  (_IGN_A, ("afx", "afy", "afz")), (_IGN_YAW, ("yaw",)), (_IGN_YAW_RATE, ("yaw_rate",)))


#: per field table: its type_mask bits, and those bits of a type_mask -> the fields it uses,
#: read in one call (a tuple however many: attrgetter gives one value bare, so the first is
#: read twice); at most 2^11 entries each (the bits that choose fields), whatever masks arrive
_USED_GETTERS: dict[int, tuple[int, dict[int, Callable[[object], tuple]]]] = {
    id(table): (functools.reduce(operator.or_, (bits for bits, _ in table)), {})
    for table in (_LOCAL_FIELDS, _GLOBAL_FIELDS)}


def _used_fields_finite(msg, mask: int, groups) -> bool:
    """No field that the type_mask uses is NaN or infinite."""
    relevant, getters = _USED_GETTERS[id(groups)]
    mask &= relevant
    used = getters.get(mask)
    if used is None:
        names = [name for bits, group in groups if not mask & bits for name in group]
        used = getters[mask] = operator.attrgetter(*names, *names[:1]) if names else (lambda m: ())
    return all(map(math.isfinite, used(msg)))


class LinkStreams:
    """The stream table of one link: message name -> interval (s of simulated time, at
    least :data:`telemetry.STREAM_TICK_S`: no stream is faster than 100 Hz), and when each
    falls due next (a heap: a 10 ms tick looks only at the streams due). A message that
    carries a sensor's samples goes no faster than the samples come (``sample_interval_s``,
    message name -> s: PX4 sends GPS_RAW_INT when its receiver has a new fix): its
    ``period_s`` is the longer of the two."""

    def __init__(self, link: Link, rates_hz: dict[str, float], sample_interval_s: dict[str, float] | None = None
                 ) -> None:
        self.link = link
        self.default_hz = dict(rates_hz)
        self.interval_s: dict[str, float] = {}
        self.period_s: dict[str, float] = {}
        self._sample_interval_s = sample_interval_s or {}
        self._order = {name: i for i, name in enumerate(telemetry.BUILDERS)}  # ties go in the table's order
        #: (due s, order, name, version): an entry whose version is not the stream's is stale
        self.due: list[tuple[float, int, str, int]] = []
        self.versions: dict[str, int] = {}  # name -> the version of its current entry in due
        for name, hz in rates_hz.items():
            self.set_interval(name, telemetry.interval_s(hz))

    def set_interval(self, name: str, interval_s: float | None) -> None:
        """A stream's new interval (None: off), due at once."""
        version = self.versions.get(name, 0) + 1
        self.versions[name] = version
        if interval_s is None:
            self.interval_s.pop(name, None)
            self.period_s.pop(name, None)
        else:
            self.interval_s[name] = interval_s
            self.period_s[name] = max(interval_s, self._sample_interval_s.get(name, interval_s))
            heapq.heappush(self.due, (-math.inf, self._order.get(name, len(self._order)), name, version))

    def default(self, name: str) -> None:
        self.set_interval(name, telemetry.interval_s(self.default_hz.get(name, 0.0)))


#: ArduPilot's range of an SRn_ parameter (Hz)
STREAM_RATE_MAX_HZ = 50


@dataclasses.dataclass(frozen=True)
class StreamRate:
    """SRn_GROUP, an ArduPilot flavor parameter of a link, not of the vehicle: link n's rate
    (Hz, a whole number) of one stream group. It reads as the rate of the group's first
    message (SET_MESSAGE_INTERVAL can set one message apart); setting it sets the whole group."""

    name: str
    link_index: int
    group: telemetry.StreamGroup
    integer: bool = True

    def rate_hz(self, streams: LinkStreams) -> float:
        interval = streams.interval_s.get(self.group.messages[0])
        return 0.0 if interval is None else float(round(1.0 / interval))

    def set_rate(self, streams: LinkStreams, hz: float) -> None:
        if not (math.isfinite(hz) and hz == int(hz) and 0 <= hz <= STREAM_RATE_MAX_HZ):
            raise ValueError(f"{self.name} must be a whole number of Hz from 0 to {STREAM_RATE_MAX_HZ}, got {hz:g}")
        self.set_group(streams, self.group, hz)

    @staticmethod
    def set_group(streams: LinkStreams, group: telemetry.StreamGroup, hz: float) -> None:
        for name in group.messages:
            streams.set_interval(name, telemetry.interval_s(hz))


#: what the parameter table holds: the declared parameters, Copter's names for some, SITL's
#: SIM_ failures, SRn_
TableEntry = ParamSpec | Alias | SimParam | StreamRate
#: MAV_PARAM_TYPE of an integer entry's kind (fcu.mavlink.ftp.PACKED_TYPES)
_PARAM_TYPE = {"int8": M.MAV_PARAM_TYPE_INT8, "int16": M.MAV_PARAM_TYPE_INT16, "int32": M.MAV_PARAM_TYPE_INT32}


def warm_up(params: ParamSet = DEFAULTS, fleet: bool = False) -> None:
    """Compile (or load from the kernel cache) every kernel a served vehicle runs (a fleet's
    too with ``fleet``) before any link is open or any clock starts: the vehicle's
    (:func:`fcu.vehicle.simvehicle.warm_up`) and its state streams'; then the start-up's
    objects left out of the garbage collector's full passes (:func:`sim.heap.freeze_startup`)."""
    (vehicle_fleet.warm_up if fleet else simvehicle.warm_up)(params)
    statestreams.warm_up()
    freeze_startup()


#: the messages that arrive as light records (fcu.mavlink.wire.Frame.light: a tuple, not a pymavlink
#: object) on the links that take them: the setpoint streams, which their handlers only read
LIGHT_MESSAGES = frozenset({"SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"})
#: the state streams a link that takes frames gets framed together (fcu.mavlink.statestreams)
_STATE_BITS = {name: 1 << k for k, name in enumerate(statestreams.NAMES)}
_NO_BITS: dict[str, int] = {}


class MavlinkServer(ClockedLoop):
    def __init__(
        self,
        vehicle: SimVehicle,
        links: Sequence[tuple[Link, dict[str, float]]],
        flavor: Flavor = Flavor.PX4,
        system_id: int = 1,
        component_id: int = 1,
        home_lla: tuple[float, float, float] = (47.397742, 8.545594, 488.0),
        unix_clock: Callable[[], float] = time.time,
    ) -> None:
        """``unix_clock`` gives SYSTEM_TIME's UNIX time; a lock-step caller that wants runs
        to repeat byte for byte passes one derived from simulated time."""
        self.vehicle = vehicle
        self.flavor = flavor
        self.system_id = system_id
        self.component_id = component_id
        self.ctx = telemetry.Context(vehicle, flavor, home_lla, unix_clock)
        vehicle.commander.set_flavor(flavor)
        vehicle.commander.set_geo(self.ctx.geo)
        self._mission_revision = vehicle.commander.navigator.revision
        self._home_revision = vehicle.commander.home_revision  # HOME_POSITION goes out when home changes
        samples = telemetry.PX4_SAMPLE_INTERVAL_S if flavor is Flavor.PX4 else None
        self.streams = [LinkStreams(link, rates, samples) for link, rates in links]
        self.links = [s.link for s in self.streams]
        self._byte_links = [link for link in self.links if not link.datagrams]  # (read after every slot too)
        for link in self.links:  # a flooded link's warning reaches every ground station
            link.on_overflow = self._overflow_warning
            link.light = LIGHT_MESSAGES
        self._next_heartbeat_s = 0.0
        self._heartbeat_phased = False
        #: the offset (s, whole 10 ms) of this vehicle's streams and heartbeat: each sends its first
        #: message at once, then every interval I from there shifted once by this offset modulo I
        #: (the heartbeat by the offset itself). A vehicle's messages that fall due together go in
        #: one datagram per link; a real-time fleet gives its vehicles different offsets, so that
        #: the fleet's messages come a few vehicles at a time rather than all in the same slots
        self.stream_phase_s = 0.0
        self._last_heartbeat_wall = 0.0
        self._holding = 0  # nested holds of the links' packets (hold_links)
        self._last_mode = (vehicle.commander.mode, vehicle.commander.armed)
        # (source system, source component, command, COMMAND_INT?) -> (packed fields, result, simulated time)
        self._recent_commands: dict[tuple[int, int, int, bool], tuple[bytes, int, float]] = {}
        self._statustext_id = 0
        self._after_ack: list[telemetry.Message] = []
        self._init_loop()
        self.log: FlightLog | None = None  # --log: the true state every STATE_LOG_INTERVAL_S of simulated time
        self._state_row_slot: int | None = None  # the 10 ms slot of the last state row
        self._param_lists: dict[int, tuple[Link, Iterator[int]]] = {}  # a list being sent, per link
        self._next_param_burst_s = -math.inf  # on the protocol clock
        self._handlers = {
            "HEARTBEAT": self._heartbeat,
            "PARAM_REQUEST_LIST": self._param_request_list,
            "PARAM_REQUEST_READ": self._param_request_read,
            "PARAM_SET": self._param_set,
            "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int,
            "SET_MODE": self._set_mode_msg,
            "SET_POSITION_TARGET_LOCAL_NED": self._setpoint_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._setpoint_global,
            "SET_ATTITUDE_TARGET": self._attitude_target,
            "MANUAL_CONTROL": self._manual_control,
            "FOLLOW_TARGET": self._follow_target,
            "GLOBAL_POSITION_INT": self._lead_position,
            "RC_CHANNELS_OVERRIDE": self._rc_override,
            "TIMESYNC": self._timesync,
            "PING": self._ping,
            "REQUEST_DATA_STREAM": self._request_data_stream,
            "FILE_TRANSFER_PROTOCOL": self._ftp,
        }
        self.speed = 1.0  # of the simulated clock against the wall clock (1 in lock-step)
        self._lead_sysid: int | None = None  # ArduPilot's FOLLOW with FOLL_SYSID 0: the lead heard first
        # the parameter table of the flavor: the declared set, and in the ArduPilot flavor
        # Copter's names for some of them (fcu.vehicle.ardupilot)
        self._params: list[TableEntry] = [*SPECS]
        if flavor is Flavor.ARDUPILOT:  # Copter's names, and each link's stream rates (SRn_)
            self._params += [*ALIASES, *SIM_PARAMS, *(StreamRate(f"SR{n}_{group.name}", n, group)
                                                      for n in range(len(self.streams))
                                                      for group in telemetry.ARDUPILOT_GROUPS)]
        self._param_indices = {entry.name: i for i, entry in enumerate(self._params)}
        self._param_defaults = {entry.name: self._shown(entry)[0] for entry in self._params}
        files: ftp.Files = {"@PARAM/param.pck": self._param_pack} if flavor is Flavor.ARDUPILOT else {}
        self._ftp_server = ftp.FtpServer(lambda: files)
        self.missions = MissionService(
            vehicle.commander.plans, self._protocol_clock_s, flavor,
            lambda severity, text, link: self.statustext(severity, text, link),
            self._home_item, lambda: vehicle.commander.navigator.current, self._guided_goto)
        self._handlers.update(self.missions.handlers)
        self._handlers["MISSION_SET_CURRENT"] = self._mission_set_current

    # -- the loop ---------------------------------------------------------------------
    def poll(self, udp: bool = True) -> int:
        """Handle every message that has arrived (``udp`` False: on the links but the UDP
        ones); returns how many."""
        n = 0
        for link in self.links if udp else self._byte_links:
            n += self.receive(link)
        self.service(n)
        return n

    def receive(self, link: Link) -> int:
        """Handle the messages that arrived on ``link``; returns how many. The vehicle's
        commander updates at its next tick when one came (:meth:`SimVehicle.poke`)."""
        n = 0
        for msg in link.receive():
            n += 1
            self.handle(link, msg)
        if n:
            self.vehicle.poke()
        return n

    def service(self, received: int = 0) -> None:
        """The work after receiving ``received`` messages: the mission protocol's timers,
        parameter lists being sent, and a change a message made (armed, mode) told at once."""
        self.missions.poll()
        if self._param_lists:
            self._send_param_lists()
        if received:
            self._announce()

    def step(self, seconds: float) -> None:
        """Lock-step: handle the messages that have arrived, then fly ``seconds`` of simulated
        time in 10 ms chunks, sending streams and events as they fall due. UDP links are read
        once, before the flight: a lock-step peer's datagram is there as soon as it is sent,
        between steps, and one arriving during a step is handled at the start of the next, at
        a simulated time that does not depend on the wall clock. A serial line's bytes come
        through the terminal driver a moment after they are written, so the other links are
        read after every 10 ms as well. The step's packets leave together at its end (a
        lock-step peer reads nothing before then): packed into as few datagrams as they fit."""
        with self.lock:
            self.hold_links()
            try:
                self.poll()
                remaining = int(round(seconds / DT_S))
                while remaining > 0:
                    n = min(remaining, self.vehicle.ticks_to_slot_end())  # chunks end on the 10 ms grid
                    self.vehicle.advance(n * DT_S)
                    remaining -= n
                    self.after_advance()
                    self.poll(udp=False)  # (and the protocols' timers and paced lists, on the simulated clock)
            finally:
                self.release_links()

    def hold_links(self) -> None:
        """Keep what every link sends until the matching :meth:`release_links` (holds nest: the
        outermost release writes), then write it together (:meth:`Link.hold`)."""
        self._holding += 1
        if self._holding == 1:
            for link in self.links:
                link.hold()

    def release_links(self) -> None:
        self._holding -= 1
        if self._holding == 0:
            for link in self.links:
                link.flush()

    def send_heartbeat(self) -> None:
        """A heartbeat on every link now (a lock-step caller's "the vehicle has booted")."""
        with self.lock:
            self._send_all(telemetry.heartbeat(self.ctx))
            self._last_heartbeat_wall = time.monotonic()

    # -- the wall-clock loop's hooks (fcu.mavlink.clocked) ------------------------------
    @property
    def t_s(self) -> float:
        return self.vehicle.t_s

    def _ticks_to_slot_end(self) -> int:
        return self.vehicle.ticks_to_slot_end()

    def _fly(self, ticks: int) -> None:
        self.vehicle.advance(ticks * DT_S)
        self.after_advance()

    def _wait(self, timeout_s: float) -> None:
        try:
            select.select([link.fileno() for link in self.links], [], [], timeout_s)
        except (OSError, ValueError):
            time.sleep(timeout_s)
        self.poll()

    def _set_speed(self, speed: float) -> None:
        self.speed = speed

    def heartbeat_floor(self, now: float) -> None:
        """A heartbeat when a wall-clock second (``now``, monotonic) passed without one: the
        floor under a slow simulated clock."""
        if now - self._last_heartbeat_wall >= 1.0:
            self._send_all(telemetry.heartbeat(self.ctx))
            self._last_heartbeat_wall = now

    def close(self) -> None:
        self._end_loop()
        for link in self.links:
            link.close()

    def after_advance(self) -> None:
        """The work at the end of a 10 ms slot: events, streams, the log's state row. The
        slot's messages leave together, a datagram per link (:meth:`hold_links`; in a
        lock-step :meth:`step`, with the rest of the step's)."""
        self.hold_links()
        try:
            self._announce()
            self._emit_streams()
        finally:
            self.release_links()
        if self.log is not None:
            # a row whenever the simulated time enters the next 10 ms slot, however the vehicle
            # was advanced (the wall-clock loop moves one tick at a time when it is on time)
            slot = math.floor(self.vehicle.t_s / STATE_LOG_INTERVAL_S + 1e-6)
            if self._state_row_slot is None:  # the first row on the grid
                on_grid = abs(self.vehicle.t_s - slot * STATE_LOG_INTERVAL_S) < 1e-9
                self._state_row_slot = slot - 1 if on_grid else slot
            if slot > self._state_row_slot:
                self._state_row_slot = slot
                self.log.state(self.vehicle)

    # -- sending ----------------------------------------------------------------------
    def _send_all(self, msg: mavlink.MAVLink_message) -> None:
        for link in self.links:
            link.send(msg)

    def _emit_streams(self) -> None:
        t = self.vehicle.t_s
        if t + 1e-9 >= self._next_heartbeat_s:
            self._send_all(telemetry.heartbeat(self.ctx))
            self._last_heartbeat_wall = time.monotonic()
            self._next_heartbeat_s = t + 1.0
            if not self._heartbeat_phased:  # the first, at boot: the next ones at the vehicle's offset
                self._heartbeat_phased = True
                self._next_heartbeat_s += self.stream_phase_s
        soon = t + 1e-9
        for streams in self.streams:
            if streams.due and streams.due[0][0] <= soon:
                break
        else:
            return  # (most slots at a ground link's rates: nothing due)
        cache: dict[str, telemetry.Message | None] = {}
        builders = telemetry.BUILDERS
        ctx = self.ctx
        ctx.shared = {}  # the slot's builders share what they have in common
        try:
            for streams in self.streams:
                heap = streams.due
                versions = streams.versions
                periods = streams.period_s
                link = streams.link
                send = link.send
                # the state streams framed by one compiled call, after the slot's others
                framed = _STATE_BITS if link.takes_frames else _NO_BITS
                mask = 0
                while heap and heap[0][0] <= soon:
                    due, order, name, version = heap[0]
                    if versions.get(name) != version:  # its interval changed since: a newer entry stands for it
                        heapq.heappop(heap)
                        continue
                    bit = framed.get(name)
                    if bit is not None:
                        mask |= bit
                    else:
                        if name in cache:  # (another link's, this slot)
                            msg = cache[name]
                        else:
                            msg = cache[name] = builders[name](ctx)
                        if msg is not None:
                            send(msg)
                    interval = periods[name]
                    nxt = due + interval
                    if due == -math.inf:  # the first sent: from the next on, at the vehicle's offset
                        nxt = t + interval + self.stream_phase_s % interval
                    heapq.heapreplace(heap, (nxt if nxt > t else t + interval, order, name, version))
                if mask:
                    link.send_frames(ctx.state_frames(mask, link.codec.seq, link.codec.srcSystem,
                                                      link.codec.srcComponent), mask.bit_count())
        finally:
            ctx.shared = None

    def _announce(self) -> None:
        cmd = self.vehicle.commander
        for event in cmd.take_events():
            self.statustext(event.severity, event.text)
        if cmd.home_revision != self._home_revision:
            self._home_revision = cmd.home_revision
            self._send_all(telemetry.home_position(self.ctx))
        nav = cmd.navigator
        for seq in nav.take_reached():
            self._send_all(M.MAVLink_mission_item_reached_message(seq))
        nav.check_plan_change()
        if nav.revision != self._mission_revision:  # the item flown or the mission's state changed
            self._mission_revision = nav.revision
            self._send_all(telemetry.mission_current(self.ctx))
        state = (cmd.mode, cmd.armed)
        if state != self._last_mode:
            self._last_mode = state
            self._send_all(telemetry.heartbeat(self.ctx))

    def _overflow_warning(self, text: str) -> None:
        self.statustext(M.MAV_SEVERITY_WARNING, text)

    def statustext(self, severity: int, text: str, link: Link | None = None) -> None:
        """STATUSTEXT, split into 50-character chunks (with an id) when longer."""
        data = text.encode("utf-8", "replace")
        targets = [link] if link is not None else self.links
        if len(data) <= STATUSTEXT_CHUNK:
            chunks = [data]
            msg_id = 0
        else:
            chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
            if len(chunks[-1]) == STATUSTEXT_CHUNK:
                chunks.append(b"")
            self._statustext_id = self._statustext_id % 65535 + 1
            msg_id = self._statustext_id
        for seq, chunk in enumerate(chunks):
            msg = M.MAVLink_statustext_message(severity, chunk, msg_id, seq)
            for target in targets:
                target.send(msg)

    # -- receiving ----------------------------------------------------------------------
    def handle(self, link: Link, msg: mavlink.MAVLink_message) -> None:
        target_system = getattr(msg, "target_system", 0)
        if target_system not in (0, self.system_id):
            link.stats.dropped_foreign += 1
            return
        kind = msg.get_type()
        target_component = getattr(msg, "target_component", 0)
        if target_component not in (0, self.component_id) and kind != "PARAM_REQUEST_LIST":
            link.stats.dropped_foreign += 1
            return
        handler = self._handlers.get(kind)
        if handler is None:
            return
        try:
            handler(link, msg)
        except (ValueError, OverflowError, struct.error, ConfigError) as exc:  # garbage fields: refuse, never crash
            self.statustext(M.MAV_SEVERITY_WARNING, f"refused {kind}: {exc}", link)

    # -- parameters ----------------------------------------------------------------------
    def _encode_int(self, iv: int) -> tuple[float, int]:
        """An INT32 parameter value in the flavor's encoding (PX4 bytewise, ArduPilot C cast)."""
        if self.flavor is Flavor.PX4:
            return struct.unpack("<f", struct.pack("<i", iv))[0], M.MAV_PARAM_TYPE_INT32
        return float(iv), M.MAV_PARAM_TYPE_INT32

    def _decode(self, name: str, value: float, param_type: int) -> float:
        spec = SPEC_BY_NAME[name]
        if spec.integer and param_type in (M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32,
                                           M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT16,
                                           M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8):
            if self.flavor is Flavor.PX4:
                return float(struct.unpack("<i", struct.pack("<f", value))[0])
            return float(value)
        return float(value)

    def _shown(self, entry: TableEntry) -> tuple[float, bool]:
        """A table entry's value as the flavor shows it, and whether it is an integer."""
        if isinstance(entry, SimParam):
            return self.vehicle.sim_failures.value(entry.name), entry.unit is not None
        if isinstance(entry, StreamRate):
            return entry.rate_hz(self.streams[entry.link_index]), True
        if isinstance(entry, Alias):
            return entry.shown(self.vehicle.params[entry.base]), entry.integer
        return self.vehicle.params[entry.name], entry.integer

    @staticmethod
    def _kind(entry: TableEntry, integer: bool) -> str:
        """The entry's type (an fcu.mavlink.ftp.PACKED_TYPES key): as ArduPilot's, SRn_ are
        16-bit and the SIM_ integers (flags and small masks) 8-bit."""
        if isinstance(entry, StreamRate):
            return "int16"
        if isinstance(entry, SimParam) and integer:
            return "int8"
        return "int32" if integer else "float"

    def _param_value(self, link: Link, index: int) -> None:
        entry = self._params[index]
        shown, integer = self._shown(entry)
        value, ptype = self._encode_int(int(round(shown))) if integer else (float(shown), M.MAV_PARAM_TYPE_REAL32)
        if integer:
            ptype = _PARAM_TYPE[self._kind(entry, integer)]
        link.send(M.MAVLink_param_value_message(entry.name.encode(), value, ptype, len(self._params), index))

    def _param_pack(self, query: str) -> bytes:
        """``@PARAM/param.pck`` (ArduPilot's packed table, in the PARAM_VALUE order); with
        ``withdefaults=1`` in the query, each parameter's default beside it: the value it
        had when the vehicle started (ArduPilot SITL's defaults file is its defaults too)."""
        with_defaults = "withdefaults=1" in query.split("&")
        return ftp.param_pack([ftp.PackedParam(entry.name, self._kind(entry, integer), value,
                                               self._param_defaults[entry.name])
                               for entry in self._params for value, integer in (self._shown(entry),)],
                              with_defaults)

    def _param_request_list(self, link: Link, msg) -> None:
        """The whole list, paced (see :meth:`_send_param_lists`)."""
        self._param_lists[id(link)] = (link, iter(range(len(self._params))))

    def _send_param_lists(self) -> None:
        """The next burst of each requested parameter list, when one is due. Sent at once, a
        list of a few hundred PARAM_VALUEs overflows a UDP receive buffer before the ground
        station reads it, and so did a burst every millisecond of a wall-clock run (PX4 paces
        its list to the link's bandwidth too)."""
        now = self._protocol_clock_s()
        if now < self._next_param_burst_s:
            return
        self._next_param_burst_s = now + PARAM_BURST_INTERVAL_S
        for key, (link, pending) in list(self._param_lists.items()):
            for _ in range(PARAM_BURST):
                index = next(pending, None)
                if index is None:
                    del self._param_lists[key]
                    break
                self._param_value(link, index)

    def _param_index(self, name: str) -> int:
        return self._param_indices.get(name, -1)

    def _param_request_read(self, link: Link, msg) -> None:
        index = int(msg.param_index)
        if index < 0:
            index = self._param_index(_param_id(msg.param_id))
        if 0 <= index < len(self._params):
            self._param_value(link, index)
        else:
            self.statustext(M.MAV_SEVERITY_WARNING, f"unknown parameter {_param_id(msg.param_id)!r}", link)

    def _param_set(self, link: Link, msg) -> None:
        name = _param_id(msg.param_id)
        index = self._param_index(name)
        if index < 0:
            self.statustext(M.MAV_SEVERITY_WARNING, f"param set refused: unknown parameter {name!r}", link)
            return
        entry = self._params[index]
        try:
            if isinstance(entry, StreamRate):
                entry.set_rate(self.streams[entry.link_index], float(msg.param_value))
            elif isinstance(entry, SimParam):
                self.vehicle.set_sim_failure(name, float(msg.param_value))
            elif isinstance(entry, Alias):  # (the ArduPilot flavor only: integers travel C-cast)
                self.vehicle.set_param(entry.base, entry.declared(float(msg.param_value)))
            else:
                self.vehicle.set_param(name, self._decode(name, float(msg.param_value), int(msg.param_type)))
        except (ConfigError, ValueError) as exc:
            self.statustext(M.MAV_SEVERITY_WARNING, f"param set refused: {exc}", link)
        for target in self.links:  # PX4 broadcasts the new (or kept) value
            self._param_value(target, index)

    # -- commands -----------------------------------------------------------------------------
    def _ack(self, link: Link, msg, command: int, result: int) -> None:
        link.send(M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _command_long(self, link: Link, msg) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        # compared as packed bytes: a NaN parameter (NaN != NaN) is the same parameter again
        packed = struct.pack("<7f", *params)
        confirmation = int(msg.confirmation)
        self._command(link, msg, int(msg.command), params, frame=None, packed=packed,
                      retry_window_s=RETRY_WINDOW_S if confirmation > 0 else None)

    def _command_int(self, link: Link, msg) -> None:
        x = math.nan if msg.x == 0x7FFFFFFF else msg.x / 1e7
        y = math.nan if msg.y == 0x7FFFFFFF else msg.y / 1e7
        params = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
        packed = struct.pack("<4fiifBBB", msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z,
                             msg.frame, msg.current, msg.autocontinue)
        self._command(link, msg, int(msg.command), params, frame=int(msg.frame), packed=packed,
                      retry_window_s=COMMAND_INT_RETRY_WINDOW_S)

    def _command(self, link: Link, msg, command: int, params, frame, packed: bytes,
                 retry_window_s: float | None) -> None:
        """Carry out a command and acknowledge it; a retry (the same bytes from the same source
        within ``retry_window_s`` of simulated time; None: this one cannot be a retry) is
        acknowledged again with the first result but not carried out again."""
        key = (msg.get_srcSystem(), msg.get_srcComponent(), command, frame is not None)
        now = self.vehicle.t_s
        recent = self._recent_commands.get(key)
        if (retry_window_s is not None and recent is not None and recent[0] == packed
                and now - recent[2] < retry_window_s):
            self._ack(link, msg, command, recent[1])  # a retry: acknowledged again, carried out once
            return
        self._after_ack = []
        result = self._execute(link, command, params, frame)
        self._recent_commands[key] = (packed, result, now)
        if len(self._recent_commands) > 64:  # many sources or commands: forget what no retry can match
            self._recent_commands = {k: v for k, v in self._recent_commands.items() if now - v[2] < RETRY_WINDOW_S}
        self._ack(link, msg, command, result)
        for reply in self._after_ack:  # what a command asked for follows its ACK
            link.send(reply)
        self._after_ack = []

    def _outcome(self, link: Link, outcome: Outcome) -> int:
        if not outcome.accepted and outcome.reason:
            self.statustext(M.MAV_SEVERITY_WARNING, outcome.reason, link)
        return _RESULT[outcome.refusal]

    def _execute(self, link: Link, command: int, p, frame) -> int:
        cmd = self.vehicle.commander
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(round(p[1])) == FORCE_MAGIC if math.isfinite(p[1]) else False
            if p[0] == 1.0:
                return self._outcome(link, cmd.arm(force))
            if p[0] == 0.0:
                return self._outcome(link, cmd.disarm(force))
            return self._outcome(link, Outcome.denied(f"arm/disarm: param1 must be 0 or 1, got {p[0]!r}"))
        if command == M.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            rel = None
            if math.isfinite(alt):
                if self.flavor is Flavor.PX4:
                    rel = alt - self.ctx.lla(cmd.home_m)[2]  # param7 is AMSL in PX4
                else:
                    rel = alt
            return self._outcome(link, cmd.takeoff(rel))
        if command == M.MAV_CMD_NAV_LAND:
            return self._outcome(link, cmd.land())
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._outcome(link, cmd.return_to_launch())
        if command == M.MAV_CMD_DO_SET_MODE:
            return self._outcome(link, self._set_mode(p[0], p[1], p[2]))
        if command == M.MAV_CMD_DO_REPOSITION:
            return self._outcome(link, self._reposition(p, frame))
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._message_interval(link, p[0], p[1])
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(link, p[0])
        if command == M.MAV_CMD_DO_SET_HOME:
            if p[0] == 1:
                return self._outcome(link, cmd.set_home(None))
            lat, lon, alt = p[4], p[5], p[6]
            if not all(math.isfinite(v) for v in (lat, lon, alt)) or not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return self._outcome(link, Outcome.denied("set home refused: latitude, longitude or altitude "
                                                          "not usable"))
            amsl = self._amsl_m(alt, M.MAV_FRAME_GLOBAL if frame is None else frame)
            if amsl is None:
                return self._outcome(link, Outcome.denied(f"set home refused: frame {frame} is not a global frame"))
            return self._outcome(link, cmd.set_home(self.ctx.nwu_from_lla(lat, lon, amsl)))
        if command == M.MAV_CMD_DO_ORBIT:
            return self._outcome(link, self._orbit(p, frame))
        if command == M.MAV_CMD_PREFLIGHT_CALIBRATION:
            return self._outcome(link, cmd.calibrate(tuple(float(v) for v in p)))
        if command == M.MAV_CMD_INJECT_FAILURE:  # param1 unit, param2 type, param3 instance
            if not all(math.isfinite(v) and v == int(v) for v in p[:3]):
                return self._outcome(link, Outcome.denied("failure injection: unit, type and instance must be "
                                                          "whole numbers"))
            return self._outcome(link, self.vehicle.inject_failure(int(p[0]), int(p[1]), int(p[2])))
        if command == M.MAV_CMD_MISSION_START:
            if not (math.isfinite(p[0]) and p[0] == int(p[0]) and p[0] >= -1):
                return self._outcome(link, Outcome.denied(f"mission start refused: first item {p[0]!r}"))
            return self._outcome(link, cmd.mission_start(None if p[0] == -1 else int(p[0])))
        if command == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            if not (math.isfinite(p[0]) and p[0] == int(p[0])):
                return self._outcome(link, Outcome.denied(f"set mission current refused: item {p[0]!r}"))
            seq = int(p[0])
            if seq == -1:  # MAVLink: -1 keeps the item (param2 may still reset the jumps)
                seq = cmd.navigator.current
            return self._outcome(link, cmd.set_mission_current(seq, reset_jumps=p[1] == 1))
        if command == M.MAV_CMD_DO_PAUSE_CONTINUE:
            return self._outcome(link, cmd.pause_continue(p[0] == 1))
        if command == M.MAV_CMD_DO_CHANGE_SPEED:
            return self._outcome(link, cmd.change_speed(p[0], p[1]))
        if command == ardupilotmega.MAV_CMD_DO_SEND_BANNER and self.flavor is Flavor.ARDUPILOT:
            # ArduCopter's banner: the firmware and version, then the frame (the paper's "+")
            for text in (f"{telemetry.version_text(self.flavor)} (quadfcu)", "Frame: QUAD/PLUS"):
                self.statustext(M.MAV_SEVERITY_INFO, text, link)
            return M.MAV_RESULT_ACCEPTED
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._after_ack.append(telemetry.autopilot_version(self.ctx))
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    def _set_mode(self, base_mode: float, main: float, sub: float) -> Outcome:
        if not all(math.isfinite(v) for v in (base_mode, main, sub)):
            return Outcome.denied("mode change refused: NaN in the mode")
        if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome.denied("mode change refused: only custom modes are supported")
        if self.flavor is Flavor.PX4:
            mode = px4_mode(int(main), int(sub)) if 0 <= main < 256 and 0 <= sub < 256 else None
        else:
            mode = mode_from_custom(self.flavor, int(main)) if 0 <= main < 2**32 else None
        if mode is None:
            return Outcome.denied(f"mode change refused: mode {main:g}/{sub:g} is not supported")
        return self.vehicle.commander.set_mode(mode)

    def _set_mode_msg(self, link: Link, msg) -> None:
        custom = int(msg.custom_mode)
        if self.flavor is Flavor.PX4:
            main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
        else:
            main, sub = custom, 0
        outcome = self._set_mode(float(msg.base_mode), float(main), float(sub))
        if not outcome.accepted:
            self.statustext(M.MAV_SEVERITY_WARNING, outcome.reason, link)
        # PX4 answers SET_MODE with an ACK of DO_SET_MODE
        link.send(M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, _RESULT[outcome.refusal], 0, 0,
                                                msg.get_srcSystem(), msg.get_srcComponent()))

    def _reposition(self, p, frame) -> Outcome:
        """DO_REPOSITION: param4 yaw (rad, NED heading, as PX4 reads it and MAVSDK's
        goto_location sends it), param5-7 the point; NaN keeps the current value, all NaN pauses."""
        cmd = self.vehicle.commander
        yaw_ned, lat, lon, alt = p[3], p[4], p[5], p[6]
        if not any(math.isfinite(v) for v in (yaw_ned, lat, lon, alt)):
            return cmd.pause()
        here = self.vehicle.position_m
        here_lla = self.ctx.lla(here)
        lat = lat if math.isfinite(lat) else here_lla[0]
        lon = lon if math.isfinite(lon) else here_lla[1]
        if math.isfinite(alt):
            amsl = self._amsl_m(alt, M.MAV_FRAME_GLOBAL if frame is None else frame)
            if amsl is None:
                return Outcome.denied(f"reposition refused: frame {frame} is not a global frame")
            alt = amsl
        else:
            alt = here_lla[2]
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return Outcome.denied("reposition refused: latitude or longitude out of range")
        x, y, z = self.ctx.nwu_from_lla(lat, lon, alt)
        yaw = frames.yaw_flu_from_ned(yaw_ned) if math.isfinite(yaw_ned) else None
        return cmd.reposition((x, y, z), yaw)

    def _orbit(self, p, frame) -> Outcome:
        """DO_ORBIT (PX4's): param1 radius (m, > 0 clockwise), param2 speed (m/s), param3 yaw
        behaviour, param5-7 the centre (NaN or INT32_MAX: here; the altitude by frame)."""
        if self.flavor is not Flavor.PX4:
            return Outcome.denied("orbit refused: ArduCopter flies circles in CIRCLE mode, not by DO_ORBIT")
        lat, lon, alt = p[4], p[5], p[6]
        center = None
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return Outcome.denied("orbit refused: latitude or longitude out of range")
            x, y, _ = self.ctx.nwu_from_lla(lat, lon, self.ctx.home_lla[2])
            center = (x, y)
        altitude = None
        if math.isfinite(alt):
            amsl = self._amsl_m(alt, M.MAV_FRAME_GLOBAL if frame is None else frame)
            if amsl is None:
                return Outcome.denied(f"orbit refused: frame {frame} is not a global frame")
            altitude = self.ctx.geo.z_from_amsl(amsl)
        return self.vehicle.commander.orbit(center, altitude, p[0], p[1], p[2])

    def _message_interval(self, link: Link, msg_id: float, interval_us: float) -> int:
        name = telemetry.BUILDER_IDS.get(int(msg_id)) if math.isfinite(msg_id) and 0 <= msg_id < 2**24 else None
        if name == "HEARTBEAT":
            return self._outcome(link, Outcome.denied("message interval refused: HEARTBEAT is always sent at 1 Hz"))
        if name not in telemetry.STREAMS:
            self.statustext(M.MAV_SEVERITY_WARNING, f"message interval: message {msg_id:g} is not streamed "
                            "(REQUEST_MESSAGE sends it once)" if name else
                            f"message interval: message {msg_id:g} is not streamed", link)
            return M.MAV_RESULT_UNSUPPORTED
        streams = next(s for s in self.streams if s.link is link)
        if not math.isfinite(interval_us):
            return self._outcome(link, Outcome.denied(f"message interval refused: {interval_us!r} us is not finite"))
        if interval_us == -1:
            streams.set_interval(name, None)
        elif interval_us == 0:
            streams.default(name)
        elif interval_us > 0:
            streams.set_interval(name, max(interval_us * 1e-6, telemetry.STREAM_TICK_S))
        else:
            return self._outcome(link, Outcome.denied(
                f"message interval refused: {interval_us:g} us (give > 0, 0 for the default or -1 for off)"))
        return M.MAV_RESULT_ACCEPTED

    def _request_message(self, link: Link, msg_id: float) -> int:
        name = telemetry.BUILDER_IDS.get(int(msg_id)) if math.isfinite(msg_id) else None
        if name is None:
            return M.MAV_RESULT_UNSUPPORTED  # AVAILABLE_MODES, COMPONENT_METADATA, ...
        self._after_ack.append(telemetry.BUILDERS[name](self.ctx))
        return M.MAV_RESULT_ACCEPTED

    def _request_data_stream(self, link: Link, msg) -> None:
        """REQUEST_DATA_STREAM (ArduPilot): a stream group's rate on this link, or every
        group's (MAV_DATA_STREAM_ALL), as setting the link's SRn_ parameters does; start_stop
        0 stops them."""
        if self.flavor is not Flavor.ARDUPILOT:
            return
        stream_id = int(msg.req_stream_id)
        streams = next(s for s in self.streams if s.link is link)
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for group in telemetry.ARDUPILOT_GROUPS:
            if stream_id in (M.MAV_DATA_STREAM_ALL, group.stream_id):
                StreamRate.set_group(streams, group, min(rate, STREAM_RATE_MAX_HZ))

    # -- setpoints --------------------------------------------------------------------------
    def _setpoint_local(self, link: Link, msg) -> None:
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        if mask & _FORCE:
            self.statustext(M.MAV_SEVERITY_WARNING, "setpoint refused: force setpoints are not supported", link)
            return
        if frame not in _LOCAL_FRAMES:
            self.statustext(M.MAV_SEVERITY_WARNING, f"setpoint refused: frame {frame} is not supported", link)
            return
        use_xy = not mask & (_IGN_X | _IGN_Y)
        use_z = not mask & _IGN_Z
        use_vxy = not mask & (_IGN_VX | _IGN_VY)
        use_vz = not mask & _IGN_VZ
        use_a = not mask & _IGN_A
        use_yaw = not mask & _IGN_YAW
        use_rate = not mask & _IGN_YAW_RATE
        if not _used_fields_finite(msg, mask, _LOCAL_FIELDS):
            self.statustext(M.MAV_SEVERITY_WARNING, "setpoint refused: NaN or infinite value in a used field", link)
            return
        v = self.vehicle
        if frame in _BODY_FRAMES:
            heading = v.attitude_rad[2]
            here = v.position_m
            offset = frames.nwu_from_body_ned(msg.x, msg.y, msg.z, heading)
            pos = (here[0] + offset[0], here[1] + offset[1], here[2] + offset[2])
            vel = frames.nwu_from_body_ned(msg.vx, msg.vy, msg.vz, heading)
            acc = frames.nwu_from_body_ned(msg.afx, msg.afy, msg.afz, heading)
        else:
            if frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
                here = v.position_m
                offset = frames.nwu_from_ned(msg.x, msg.y, msg.z)
                pos = (here[0] + offset[0], here[1] + offset[1], here[2] + offset[2])
            else:
                pos = self.ctx.nwu((msg.x, msg.y, msg.z))
            vel = frames.nwu_from_ned(msg.vx, msg.vy, msg.vz)
            acc = frames.nwu_from_ned(msg.afx, msg.afy, msg.afz)
        sp = Setpoint(
            position_m=(pos[0] if use_xy else None, pos[1] if use_xy else None, pos[2] if use_z else None),
            velocity_m_s=(vel[0] if use_vxy else None, vel[1] if use_vxy else None, vel[2] if use_vz else None),
            acceleration_m_s2=acc if use_a else (0.0, 0.0, 0.0),
            yaw_rad=frames.yaw_flu_from_ned(msg.yaw) if use_yaw else None,
            yaw_rate_rad_s=frames.yaw_flu_from_ned(msg.yaw_rate) if use_rate and not use_yaw else None,
        )
        if not use_a and (not (use_xy or use_vxy) or not (use_z or use_vz)):
            # a part (horizontal, vertical) with no position, velocity or acceleration: hold it
            hx, hy, hz = v.position_m
            sp.position_m = (
                sp.position_m[0] if use_xy else (None if use_vxy else hx),
                sp.position_m[1] if use_xy else (None if use_vxy else hy),
                sp.position_m[2] if use_z else (None if use_vz else hz),
            )
        # (with the acceleration used, a part without position and velocity flies the acceleration:
        # the commander integrates it into a velocity, see fcu.vehicle.commander.Setpoint)
        if sp.yaw_rad is None and sp.yaw_rate_rad_s is None:
            held = v.commander.target.yaw_rad
            sp.yaw_rad = held if held is not None else v.attitude_rad[2]
        self._geofence_or(link, sp)

    def _setpoint_global(self, link: Link, msg) -> None:
        mask = int(msg.type_mask)
        if mask & _FORCE:
            self.statustext(M.MAV_SEVERITY_WARNING, "setpoint refused: force setpoints are not supported", link)
            return
        use_pos = not mask & (_IGN_X | _IGN_Y | _IGN_Z)
        if not use_pos:
            self.statustext(M.MAV_SEVERITY_WARNING, "setpoint refused: global setpoints need a position", link)
            return
        use_vel = not mask & (_IGN_VX | _IGN_VY | _IGN_VZ)
        use_acc = not mask & (_IGN_AX | _IGN_AY | _IGN_AZ)
        use_yaw = not mask & _IGN_YAW
        use_rate = not mask & _IGN_YAW_RATE
        if not _used_fields_finite(msg, mask, _GLOBAL_FIELDS):  # (latitude and longitude are integers)
            self.statustext(M.MAV_SEVERITY_WARNING, "setpoint refused: NaN or infinite value in a used field", link)
            return
        frame = int(msg.coordinate_frame)
        alt = self._amsl_m(float(msg.alt), frame)
        if alt is None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"setpoint refused: frame {frame} is not a global frame "
                            "(GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT or GLOBAL_TERRAIN_ALT_INT)", link)
            return
        if not (-90.0 <= msg.lat_int / 1e7 <= 90.0 and -180.0 <= msg.lon_int / 1e7 <= 180.0):
            self.statustext(M.MAV_SEVERITY_WARNING, "setpoint refused: latitude or longitude out of range", link)
            return
        pos = self.ctx.nwu_from_lla(msg.lat_int / 1e7, msg.lon_int / 1e7, alt)
        # velocities and accelerations of the global setpoint are NED (m/s, m/s^2): the feed-forward
        vel = frames.nwu_from_ned(msg.vx, msg.vy, msg.vz) if use_vel else (None, None, None)
        sp = Setpoint(
            position_m=pos,
            velocity_m_s=vel,
            acceleration_m_s2=frames.nwu_from_ned(msg.afx, msg.afy, msg.afz) if use_acc else (0.0, 0.0, 0.0),
            yaw_rad=(frames.yaw_flu_from_ned(msg.yaw) if use_yaw
                     else None if use_rate else self.vehicle.attitude_rad[2]),
            yaw_rate_rad_s=frames.yaw_flu_from_ned(msg.yaw_rate) if use_rate and not use_yaw else None,
        )
        self._geofence_or(link, sp)

    def _attitude_target(self, link: Link, msg) -> None:
        """SET_ATTITUDE_TARGET (:mod:`fcu.mavlink.attitude`): flown in offboard (PX4) or
        guided (ArduPilot) mode, like the other setpoints."""
        v = self.vehicle
        got = attitude_setpoint(msg, self.flavor is Flavor.ARDUPILOT, v.params)
        if isinstance(got, Refused):
            if got.hold:
                self.statustext(M.MAV_SEVERITY_WARNING, f"attitude setpoint: {got.reason}; holding", link)
                v.commander.offboard_setpoint(Setpoint(position_m=v.position_m, yaw_rad=v.attitude_rad[2]))
            else:
                self.statustext(M.MAV_SEVERITY_WARNING, f"attitude setpoint refused: {got.reason}", link)
            return
        v.commander.offboard_setpoint(Setpoint(attitude=got))

    def _follow_target(self, link: Link, msg) -> None:
        """FOLLOW_TARGET: the target's position (est_capabilities bit 0; lat, lon 1e-7 deg,
        alt AMSL m) and velocity (bit 1; NED m/s; else none)."""
        caps = int(msg.est_capabilities)
        lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, float(msg.alt)
        if not caps & 1:
            self.statustext(M.MAV_SEVERITY_WARNING, "FOLLOW_TARGET refused: no position (est_capabilities bit 0)",
                            link)
            return
        velocity = tuple(float(c) for c in msg.vel) if caps & 2 else (0.0, 0.0, 0.0)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or not all(
                math.isfinite(c) for c in (alt, *velocity)):
            self.statustext(M.MAV_SEVERITY_WARNING, "FOLLOW_TARGET refused: latitude, longitude, alt or vel out "
                            "of range or not finite", link)
            return
        v = self.vehicle
        v.commander.follow_target(Report(v.t_s, self.ctx.nwu_from_lla(lat, lon, alt), frames.nwu_from_ned(*velocity)))

    def _lead_position(self, link: Link, msg) -> None:
        """Another vehicle's GLOBAL_POSITION_INT (ArduPilot flavor, FOLL_ENABLE 1): the lead
        of FOLLOW, from system FOLL_SYSID, or with 0 the first other system heard (then that
        one), as ArduPilot's AP_Follow takes it."""
        source = msg.get_srcSystem()
        p = self.vehicle.params
        if self.flavor is not Flavor.ARDUPILOT or source == self.system_id or not int(p["FOLL_ENABLE"]):
            return
        wanted = int(p["FOLL_SYSID"]) or self._lead_sysid
        if wanted is None:
            self._lead_sysid = wanted = source
        if source != wanted:
            return
        lat, lon = msg.lat / 1e7, msg.lon / 1e7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return
        v = self.vehicle
        v.commander.follow_target(Report(v.t_s, self.ctx.nwu_from_lla(lat, lon, msg.alt / 1000.0),
                                         frames.nwu_from_ned(msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)))

    def _heartbeat(self, link: Link, msg) -> None:
        """A ground station's heartbeat (MAV_TYPE_GCS) keeps the ground-link loss failsafe quiet."""
        if int(msg.type) == M.MAV_TYPE_GCS:
            self.vehicle.commander.ground_heartbeat()

    def _manual_control(self, link: Link, msg) -> None:
        """MANUAL_CONTROL (both flavors): x forward, y right, z throttle 0..1000, r yaw right."""
        if int(msg.target) not in (0, self.system_id):
            return
        values = (msg.x, msg.y, msg.z, msg.r)
        if not all(-1000 <= int(value) <= 1000 for value in values):
            self.statustext(M.MAV_SEVERITY_WARNING, "MANUAL_CONTROL refused: x, y, z and r must be -1000..1000", link)
            return
        v = self.vehicle
        why = v.commander.manual_control(Sticks.from_manual_control(*values, v.t_s))
        if why is not None:
            self.statustext(M.MAV_SEVERITY_WARNING, why, link)

    def _rc_override(self, link: Link, msg) -> None:
        """RC_CHANNELS_OVERRIDE (ArduPilot; PX4 ignores it here): per channel (fcu.vehicle.sticks.
        RcOverrides); channels 1-4 fly as roll, pitch, throttle, yaw (ArduCopter's default map)."""
        if self.flavor is not Flavor.ARDUPILOT:
            return
        raw = [int(getattr(msg, f"chan{i}_raw", 65535)) for i in range(1, 19)]
        why = self.vehicle.commander.rc_override(raw)
        if why is not None:
            self.statustext(M.MAV_SEVERITY_WARNING, why, link)

    def _amsl_m(self, alt_m: float, frame: int) -> float | None:
        """The altitude above mean sea level (m) of ``alt_m`` given in the global ``frame``
        (None: not a global frame), by the vehicle's one conversion (:func:`plans.height_m`)."""
        z = height_m(alt_m, frame, self.vehicle.commander.home_m[2], self.ctx.geo)
        return None if z is None else self.ctx.geo.amsl_from_z(z)

    def _guided_goto(self, item: PlanItem, link: Link) -> int:
        """ArduPilot's guided goto, a MISSION_ITEM(_INT) with current = 2 (DroneKit's
        ``simple_goto``): in GUIDED, a NAV_WAYPOINT's point in a global frame becomes the
        position target, the heading kept; else MAV_MISSION_ERROR, with a STATUSTEXT."""
        def refused(why: str, result: int = M.MAV_MISSION_ERROR) -> int:
            self.statustext(M.MAV_SEVERITY_WARNING, f"guided goto refused: {why}", link)
            return result

        cmd = self.vehicle.commander
        if cmd.mode not in (Mode.OFFBOARD, Mode.TAKEOFF):  # (a takeoff is GUIDED's too)
            return refused(f"not in GUIDED (in {mode_name(self.flavor, cmd.mode)})")
        if item.command != M.MAV_CMD_NAV_WAYPOINT:
            return refused(f"command {item.command} is not NAV_WAYPOINT (16)", M.MAV_MISSION_UNSUPPORTED)
        amsl = self._amsl_m(item.z, item.frame) if math.isfinite(item.z) else None
        if amsl is None:
            return refused(f"frame {item.frame} is not a global frame, or the altitude is not a number",
                           M.MAV_MISSION_UNSUPPORTED_FRAME)
        if not (-90.0 <= item.lat_deg <= 90.0 and -180.0 <= item.lon_deg <= 180.0):
            return refused("latitude or longitude out of range", M.MAV_MISSION_INVALID_PARAM5_X)
        sp = Setpoint(position_m=self.ctx.nwu_from_lla(item.lat_deg, item.lon_deg, amsl),
                      yaw_rad=self.vehicle.attitude_rad[2])
        where = cmd.fence_violation(sp.position_m)
        if where is not None:
            return refused(where)
        cmd.offboard_setpoint(sp)
        return M.MAV_MISSION_ACCEPTED

    def _geofence_or(self, link: Link, sp: Setpoint) -> None:
        """Hand ``sp`` to the commander unless its position lies outside the geofence."""
        where = self.vehicle.commander.fence_violation(sp.position_m)
        if where is not None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"setpoint refused: {where}", link)
            return
        self.vehicle.commander.offboard_setpoint(sp)

    # -- missions ------------------------------------------------------------------------------
    def _protocol_clock_s(self) -> float:
        """The mission protocol's clock: wall-clock seconds when running on the wall clock
        (simulated time over the speed-up), simulated seconds in lock-step."""
        return self.vehicle.t_s / self.speed

    def _mission_set_current(self, link: Link, msg) -> None:
        """MISSION_SET_CURRENT: answered with MISSION_CURRENT (the new item, or the old one
        when refused, with a STATUSTEXT)."""
        outcome = self.vehicle.commander.set_mission_current(int(msg.seq))
        if not outcome.accepted:
            self.statustext(M.MAV_SEVERITY_WARNING, outcome.reason, link)
        link.send(telemetry.mission_current(self.ctx))
        self._mission_revision = self.vehicle.commander.navigator.revision

    def _home_item(self) -> PlanItem:
        lat, lon, alt = self.ctx.lla(self.vehicle.commander.home_m)
        return home_plan_item(lat, lon, alt)

    def _ftp(self, link: Link, msg) -> None:
        """MAVLink FTP (fcu.mavlink.ftp): ArduPilot's packed parameter file, read-only."""
        client = (msg.get_srcSystem(), msg.get_srcComponent())
        for payload in self._ftp_server.handle(msg.payload, client):
            link.send(M.MAVLink_file_transfer_protocol_message(0, client[0], client[1], payload))

    # -- time ----------------------------------------------------------------------------------
    def _timesync(self, link: Link, msg) -> None:
        if msg.tc1 == 0:
            link.send(M.MAVLink_timesync_message(int(self.vehicle.t_s * 1e9), msg.ts1))

    def _ping(self, link: Link, msg) -> None:
        if msg.target_system == 0:
            link.send(M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()
