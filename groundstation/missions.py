"""Missions, geofences and rally points on any MAVLink autopilot (PX4 or ArduPilot dialect), over one
:class:`groundstation.client.Client`: upload, download and clear all three plan types with the mission
protocol (https://mavlink.io/en/services/mission.html), and fly a mission: start, pause and resume, set
the current item, and follow its progress.

How a transfer runs, and why so:

* It is driven from the caller's thread, one message at a time, through the client's waits. On the
  wall clock they wait for the client's reader thread; on a lock-step clock each wait first lets the
  vehicle handle what was sent, so a transfer costs no simulated time and repeats exactly.
* Timeouts and retries are the protocol's recommended ones (:data:`TIMEOUT_S` for the answer to
  MISSION_COUNT, MISSION_REQUEST_LIST and MISSION_CLEAR_ALL, :data:`ITEM_TIMEOUT_S` for an item,
  :data:`RETRIES`). Upload: no request for item 0 in time: MISSION_COUNT again. The same request again:
  the item again, except a repeat within :data:`CROSSED_S` of our last answer to it, which crossed that
  answer on the way (answering both would send every later item twice). Silence after an item: that
  item again (a vehicle that lost our item asks again; one whose request was lost takes the repeat as
  a duplicate and asks for the next). When the retries run out, the vehicle is told
  (MISSION_ACK OPERATION_CANCELLED) and :class:`TransferTimeout` names the item.
* A MISSION_ACK with an error ends the transfer with :class:`MissionRefused`: the MAV_MISSION_RESULT
  name and the vehicle's STATUSTEXT reason, as :class:`~groundstation.client.CommandRefused` has.
* A legacy MISSION_REQUEST is answered with MISSION_ITEM (float x, y: about 0.4 m of resolution in
  latitude), as older QGroundControl answers it, unless the vehicle declares
  MAV_PROTOCOL_CAPABILITY_MISSION_INT in its AUTOPILOT_VERSION (asked for at the first such request):
  ArduPilot asks with MISSION_REQUEST but takes MISSION_ITEM_INT, which the protocol now says to send
  and QGroundControl 4 sends. Items downloaded as MISSION_ITEM are put back on MISSION_ITEM_INT's grid.
* ArduPilot keeps home at seq 0 of the mission: a :class:`~groundstation.plans.Plan` goes up through
  :func:`~groundstation.plans.mission_with_home` (the plan's home, else the vehicle's), and a
  downloaded item 0 becomes :attr:`Plan.home`. Item numbers here are the vehicle's (``seq``), as
  MISSION_CURRENT and MISSION_ITEM_REACHED carry them: on ArduPilot the first item after home is 1.

Progress comes from MISSION_CURRENT (item, total, MISSION_STATE, MISSION_MODE and, from the MAVLink 2
extension bytes pymavlink's dialect does not decode, the three plan ids) and MISSION_ITEM_REACHED; a
mission is *finished* when the vehicle says MISSION_STATE_COMPLETE, or, from an autopilot that does
not send the state, when the last item is reached (MAVSDK's rule).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as M

from sim.errors import ConfigError

from .client import Client, GroundStationError, LinkTimeout
from .plans import (
    DEGE7_PER_DEG,
    FENCE,
    GLOBAL_FRAMES,
    INT32_MAX,
    MISSION,
    RALLY,
    WIRE_PER_M,
    HomePosition,
    MissionItem,
    Plan,
    mission_with_home,
    numbered,
)

ALL = M.MAV_MISSION_TYPE_ALL
#: the protocol's recommended timeouts (s) and retries
TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
RETRIES = 5
#: a repeated request this soon (s) after we answered it crossed our answer: not answered again
CROSSED_S = 0.05

TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally points", ALL: "all plans"}
_RESULT_NAMES = {k: v.name.removeprefix("MAV_MISSION_") for k, v in M.enums["MAV_MISSION_RESULT"].items()}
_STATE_NAMES = {k: v.name.removeprefix("MISSION_STATE_") for k, v in M.enums["MISSION_STATE"].items()}
_TRANSFER = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT",
             "MISSION_ITEM", "MISSION_CURRENT")


def type_name(mission_type: int) -> str:
    return TYPE_NAMES.get(mission_type, f"mission type {mission_type}")


def result_name(result: int) -> str:
    return _RESULT_NAMES.get(result, f"result {result}")


# ------------------------------------------------------------------------------ errors


class MissionRefused(GroundStationError):
    """The vehicle ended a transfer with a MISSION_ACK other than ACCEPTED, or refused to set the
    current item; ``result`` is the MAV_MISSION_RESULT (None for a refusal said by STATUSTEXT alone)."""

    def __init__(self, operation: str, mission_type: int, result: int | None, reason: str = "") -> None:
        self.operation = operation
        self.mission_type = mission_type
        self.result = result
        self.reason = reason
        text = f"{operation} of the {type_name(mission_type)}: " + ("refused" if result is None
                                                                     else result_name(result))
        super().__init__(text + (f" ({reason})" if reason else ""))


class TransferTimeout(LinkTimeout):
    """The vehicle stopped answering a transfer; the message names the item and the tries."""


# ------------------------------------------------------------------------------ progress


@dataclasses.dataclass(frozen=True)
class MissionProgress:
    """What the vehicle last said about the mission it flies. ``seq`` is the vehicle's item number
    (ArduPilot: home is 0, the first item 1 = ``first_seq``); ``total`` counts the items without home;
    ``reached`` the items MISSION_ITEM_REACHED reported since the tracking began (or the last
    :meth:`Missions.start`), in order. The plan ids are 0 where the vehicle sends none."""

    seq: int | None = None
    total: int | None = None
    state: str = "UNKNOWN"  # MISSION_STATE without its prefix: NO_MISSION, NOT_STARTED, ACTIVE, PAUSED, COMPLETE
    in_mission_mode: bool | None = None  # MISSION_MODE: None where the vehicle does not say
    reached: tuple[int, ...] = ()
    first_seq: int = 0
    mission_id: int = 0
    fence_id: int = 0
    rally_points_id: int = 0

    @property
    def finished(self) -> bool:
        if self.state == "COMPLETE":
            return True
        if self.state != "UNKNOWN" or not self.reached or not self.total:
            return False
        return self.reached[-1] >= self.first_seq + self.total - 1  # MAVSDK's rule, for older autopilots

    @property
    def number(self) -> int | None:
        """The item flown, counted 1..total (None before MISSION_CURRENT)."""
        return None if self.seq is None else self.seq - self.first_seq + 1

    def summary(self) -> str:
        if self.seq is None:
            return "no MISSION_CURRENT yet"
        reached = f", last reached {self.reached[-1]}" if self.reached else ""
        return f"item {self.seq} ({self.number}/{self.total}), {self.state}{reached}"


def _extension_u32(msg: Any, offset: int, count: int) -> tuple[int, ...]:
    """``count`` uint32 extension fields from ``offset`` of the raw payload (MAVLink 2 drops trailing
    zero bytes; a MAVLink 1 message has no extensions: zeros)."""
    raw = bytes(msg.get_msgbuf())
    payload = raw[10:10 + raw[1]] if raw and raw[0] == 0xFD else b""
    data = (payload[offset:] + bytes(4 * count))[:4 * count]
    return tuple(int.from_bytes(data[4 * i:4 * i + 4], "little") for i in range(count))


def opaque_id(msg: Any) -> int:
    """MISSION_COUNT's or MISSION_ACK's ``opaque_id`` extension (0: none)."""
    return _extension_u32(msg, 5 if msg.get_type() == "MISSION_COUNT" else 4, 1)[0]


# ------------------------------------------------------------------------------ items on the wire


def _wire_per_unit(frame: int) -> float:
    """MISSION_ITEM_INT's x, y per MISSION_ITEM's float x, y (groundstation.plans' scaling)."""
    return DEGE7_PER_DEG if frame in GLOBAL_FRAMES else 1.0 if frame == M.MAV_FRAME_MISSION else WIRE_PER_M


def _legacy_xy(item: MissionItem) -> tuple[float, float]:
    scale = _wire_per_unit(item.frame)
    x, y = (math.nan if v == INT32_MAX else v / scale for v in (item.x, item.y))
    return x, y


def _item_from_msg(msg: Any, mission_type: int) -> MissionItem:
    """A received MISSION_ITEM_INT, or a MISSION_ITEM with its float x, y put on the int32 grid."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = _wire_per_unit(msg.frame)
        x, y = (INT32_MAX if not math.isfinite(v) else int(round(v * scale)) for v in (x, y))
    return MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                       msg.param3, msg.param4, x, y, msg.z, mission_type)


def plan_from_vehicle(mission: Sequence[MissionItem], fence: Sequence[MissionItem] = (),
                      rally: Sequence[MissionItem] = (), *, home_at_seq0: bool,
                      home: HomePosition | None = None, firmware_type: int = M.MAV_AUTOPILOT_GENERIC,
                      vehicle_type: int | None = None) -> Plan:
    """A :class:`Plan` of lists as downloaded. ``home_at_seq0`` (ArduPilot): item 0 of the mission is the
    home (altitude AMSL) and is taken out, DO_JUMP targets one less, as :func:`read_wpl` does; else the
    plan's home is ``home`` (the vehicle's HOME_POSITION)."""
    items = list(mission)
    if home_at_seq0 and items:
        first = items.pop(0)
        home = HomePosition(first.lat_deg, first.lon_deg, first.z)
        items = [dataclasses.replace(it, param1=it.param1 - 1) if it.command == M.MAV_CMD_DO_JUMP else it
                 for it in items]
    try:
        return Plan(numbered(items), numbered(fence, FENCE), numbered(rally, RALLY), home,
                    firmware_type=firmware_type, vehicle_type=vehicle_type)
    except ConfigError as err:
        raise GroundStationError(f"the vehicle's plan does not make a plan file: {err}") from None


# ------------------------------------------------------------------------------ the service


class Missions:
    """The mission protocol with the vehicle of ``client``; tracks the mission's progress from the
    moment it is made (:meth:`close` stops that)::

        missions = Missions(client)
        missions.upload_plan(read_plan("survey.plan"))
        missions.start(); client.arm()
        missions.wait_finished(timeout_s=600)
    """

    def __init__(self, client: Client, *, timeout_s: float = TIMEOUT_S, item_timeout_s: float = ITEM_TIMEOUT_S,
                 retries: int = RETRIES) -> None:
        self.client = client
        self.timeout_s = timeout_s
        self.item_timeout_s = item_timeout_s
        self.retries = retries
        #: the vehicle's id of each plan type, from the last MISSION_ACK or MISSION_COUNT (0: none sent)
        self.opaque_ids: dict[int, int] = {}
        self._inbox: deque[Any] = deque()
        self._texts: list[str] = []  # the vehicle's STATUSTEXTs during a transfer
        self._texts_mark = 0  # how many had come when the last message went out
        self._lock = threading.Lock()  # the progress, written by the client's reader thread
        self._progress = MissionProgress()
        self._starting = False  # a start was sent and the vehicle has not yet said how the run goes
        self._mission_int: bool | None = None  # the vehicle takes MISSION_ITEM_INT (None: not asked yet)
        self._listeners: list[Callable[[MissionProgress], None]] = []
        self._unsubscribe = [client.subscribe("MISSION_CURRENT", self._on_current),
                             client.subscribe("MISSION_ITEM_REACHED", self._on_reached)]

    def close(self) -> None:
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []

    def __enter__(self) -> Missions:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def home_at_seq0(self) -> bool:
        """The vehicle keeps its home as item 0 of the mission (ArduPilot)."""
        return self.client.flavor == "ardupilot"

    # -- transfers -----------------------------------------------------------------------
    def upload(self, items: Sequence[MissionItem], mission_type: int = MISSION) -> int:
        """Upload one plan type (items as :func:`numbered` gives them) and return the vehicle's id
        of it (0 if it sends none). An empty list clears it. The vehicle's list as it is: for
        ArduPilot's mission, item 0 is the home (:meth:`upload_plan` puts it there)."""
        for i, item in enumerate(items):
            if item.seq != i or item.mission_type != mission_type:
                raise ConfigError(f"{type_name(mission_type)}[{i}]: seq {item.seq}, mission_type "
                                  f"{item.mission_type}; expected seq {i}, mission_type {mission_type}")
        with self._transfer():
            return self._upload(items, mission_type)

    def download(self, mission_type: int = MISSION) -> tuple[MissionItem, ...]:
        """The vehicle's list of one plan type (ArduPilot's mission: home at seq 0)."""
        with self._transfer():
            return self._download(mission_type)

    def clear(self, mission_type: int = MISSION) -> None:
        """MISSION_CLEAR_ALL of one plan type, or of all (:data:`ALL`)."""
        with self._transfer():
            c = self.client
            self._exchange(lambda: c.mav.mission_clear_all_encode(c.target_system, c.target_component, mission_type),
                           mission_type, "clear", "MISSION_ACK")

    def upload_plan(self, plan: Plan, *, fence: bool = True, rally: bool = True) -> None:
        """The plan's mission, then (unless told not to) its fence and rally points, each replacing
        what the vehicle has (an empty one clears it), as QGroundControl sends a plan."""
        mission = plan.mission
        if self.home_at_seq0 and (plan.mission or plan.home is not None):
            if plan.home is None:
                home = self.client.home()
                plan = dataclasses.replace(plan, home=HomePosition(home.latitude_deg, home.longitude_deg,
                                                                   home.altitude_amsl_m))
            mission = mission_with_home(plan)
        self.upload(mission, MISSION)
        if fence:
            self.upload(plan.fence, FENCE)
        if rally:
            self.upload(plan.rally, RALLY)

    def download_plan(self, *, fence: bool = True, rally: bool = True) -> Plan:
        """Mission, fence and rally points as one :class:`Plan` (the home: ArduPilot's item 0, else
        the vehicle's HOME_POSITION)."""
        mission = self.download(MISSION)
        home = None
        if not self.home_at_seq0:
            h = self.client.home()
            home = HomePosition(h.latitude_deg, h.longitude_deg, h.altitude_amsl_m)
        return plan_from_vehicle(mission, self.download(FENCE) if fence else (), self.download(RALLY) if rally else (),
                                 home_at_seq0=self.home_at_seq0, home=home,
                                 firmware_type=self.client.autopilot or M.MAV_AUTOPILOT_GENERIC,
                                 vehicle_type=self.client.vehicle_type)

    # -- flying --------------------------------------------------------------------------
    def start(self, first_seq: int | None = None, *, by_mode: bool = False) -> None:
        """Fly the mission: MAV_CMD_MISSION_START (from item ``first_seq``, else the current one), or
        with ``by_mode`` the flavor's mission mode (PX4 MISSION, ArduPilot AUTO) after setting the
        item. PX4 takes it disarmed and flies at arming. The reached items are counted afresh."""
        before = self._restart_progress()
        try:
            if by_mode:
                if first_seq is not None:
                    self.set_current(first_seq)
                self.client.set_mode("MISSION" if self.client.flavor == "px4" else "AUTO")
            else:
                # param1 -1: from the current item (PX4 takes it so; ArduPilot ignores param1)
                self.client.command(M.MAV_CMD_MISSION_START, -1 if first_seq is None else first_seq, 0)
        except BaseException:
            with self._lock:
                self._progress, self._starting = before, False
            raise

    def pause(self, *, by_mode: bool = False) -> None:
        """Hold where the vehicle is: MAV_CMD_DO_PAUSE_CONTINUE 0, or with ``by_mode`` the hold mode."""
        if by_mode:
            self.client.hold()
        else:
            self.client.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 0)

    def resume(self, *, by_mode: bool = False) -> None:
        """Go on with a paused mission: MAV_CMD_DO_PAUSE_CONTINUE 1, or with ``by_mode`` the mission mode."""
        if by_mode:
            self.client.set_mode("MISSION" if self.client.flavor == "px4" else "AUTO")
        else:
            self.client.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 1)

    def set_current(self, seq: int, *, reset_jumps: bool = False, by_command: bool = False) -> None:
        """Fly item ``seq`` next. MISSION_SET_CURRENT, answered by MISSION_CURRENT with that item (a
        refusal: a STATUSTEXT, then MISSION_CURRENT with another: :class:`MissionRefused` with the
        text); or MAV_CMD_DO_SET_MISSION_CURRENT (``by_command``, or to ``reset_jumps``), answered by
        COMMAND_ACK (:class:`~groundstation.client.CommandRefused`)."""
        c = self.client
        if by_command or reset_jumps:
            c.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, seq, 1 if reset_jumps else 0)
            return
        with self._transfer():
            for _ in range(self.retries + 1):
                t_sent = c.clock.now()
                self._send(c.mav.mission_set_current_encode(c.target_system, c.target_component, seq))
                while (msg := self._next(t_sent + self.timeout_s)) is not None:
                    if msg.get_type() != "MISSION_CURRENT":
                        continue
                    if msg.seq == seq:
                        return
                    if len(self._texts) > self._texts_mark:  # said why, then told the item it kept
                        raise MissionRefused(f"set current item {seq}", MISSION, None, self._reason())
        raise TransferTimeout(f"{c.url}: set current item {seq}: no MISSION_CURRENT with it after "
                              f"{self.retries + 1} tries of {self.timeout_s:g} s")

    # -- progress ------------------------------------------------------------------------
    @property
    def progress(self) -> MissionProgress:
        with self._lock:
            return self._progress

    def on_progress(self, callback: Callable[[MissionProgress], None]) -> Callable[[], None]:
        """Call ``callback(progress)`` at every MISSION_CURRENT and MISSION_ITEM_REACHED (from the
        client's reader thread on the wall clock); returns a function that unsubscribes."""
        self._listeners.append(callback)

        def unsubscribe() -> None:
            if callback in self._listeners:
                self._listeners.remove(callback)

        return unsubscribe

    def refresh(self, timeout_s: float = 3.0) -> MissionProgress:
        """Progress from a MISSION_CURRENT that comes from now on (asked for with REQUEST_MESSAGE;
        a vehicle that refuses that still streams it)."""
        seen = self.client.counts.get("MISSION_CURRENT", 0)
        try:
            self.client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_MISSION_CURRENT)
        except GroundStationError:
            pass
        self.client.advance_until(lambda: self.client.counts.get("MISSION_CURRENT", 0) > seen, timeout_s,
                                  "MISSION_CURRENT")
        return self.progress

    def wait_finished(self, timeout_s: float) -> MissionProgress:
        """Advance until the mission is finished; :class:`LinkTimeout` after ``timeout_s``."""
        self.client.advance_until(lambda: self.progress.finished, timeout_s, "the end of the mission")
        return self.progress

    def _restart_progress(self) -> MissionProgress:
        """Count afresh from now on; the progress before. Until the vehicle says something else, a
        COMPLETE is the last run's, sent before it took the start, not this run's end."""
        with self._lock:
            before = self._progress
            self._progress = dataclasses.replace(before, state="UNKNOWN", reached=())
            self._starting = True
        return before

    def _on_current(self, msg: Any) -> None:
        ids = _extension_u32(msg, 6, 3)
        state = _STATE_NAMES.get(int(msg.mission_state), "UNKNOWN")
        with self._lock:
            if self._starting and state == "COMPLETE":
                state = "UNKNOWN"
            else:
                self._starting = False
            self._progress = progress = dataclasses.replace(
                self._progress, seq=int(msg.seq), total=int(msg.total), state=state,
                in_mission_mode=None if msg.mission_mode == 0 else msg.mission_mode == 1,
                first_seq=1 if self.home_at_seq0 else 0, mission_id=ids[0], fence_id=ids[1], rally_points_id=ids[2])
        self._tell(progress)

    def _on_reached(self, msg: Any) -> None:
        with self._lock:
            p = self._progress
            self._progress = progress = dataclasses.replace(p, reached=(*p.reached, int(msg.seq)))
            self._starting = False
        self._tell(progress)

    def _tell(self, progress: MissionProgress) -> None:
        for callback in list(self._listeners):
            callback(progress)

    # -- the protocol ----------------------------------------------------------------------
    @contextlib.contextmanager
    def _transfer(self) -> Iterator[None]:
        """While a transfer runs, the vehicle's transfer messages to us go to the inbox and its
        STATUSTEXTs to the list the reasons are taken from."""
        if self.client.autopilot is None:
            self.client.wait_heartbeat()
        self._inbox.clear()
        self._texts.clear()
        unsubscribe = [self.client.subscribe(kind, self._collect) for kind in _TRANSFER]
        unsubscribe.append(self.client.subscribe("STATUSTEXT", self._on_text))
        try:
            yield
        finally:
            for stop in unsubscribe:
                stop()

    def _collect(self, msg: Any) -> None:
        if getattr(msg, "target_system", 0) in (0, self.client.mav.srcSystem):
            self._inbox.append(msg)

    def _on_text(self, msg: Any) -> None:
        # by texts received, not by time: in lock-step a whole transfer takes no time at all
        text = self.client.telemetry.status_texts[-1][2]  # the client has joined a chunk to its text
        if getattr(msg, "chunk_seq", 0) and self._texts:
            self._texts[-1] = text
        else:
            self._texts.append(text)

    def _send(self, msg: Any) -> None:
        self._texts_mark = len(self._texts)  # a refusal's reason comes after what it refuses
        self.client.send(msg)

    def _next(self, deadline: float) -> Any | None:
        """The next transfer message from the vehicle before ``deadline`` (client clock), or None."""
        if not self._inbox:
            try:
                self.client.advance_until(lambda: bool(self._inbox), max(0.0, deadline - self.client.clock.now()))
            except LinkTimeout:
                return None
        return self._inbox.popleft()

    def _reason(self) -> str:
        """The vehicle's STATUSTEXTs since the last message sent."""
        c = self.client
        if len(self._texts) == self._texts_mark and not c.clock.lockstep:  # a reason may trail its ACK
            try:
                c.advance_until(lambda: len(self._texts) > self._texts_mark, 0.1)
            except LinkTimeout:
                pass
        return "; ".join(self._texts[self._texts_mark:])

    def _cancel(self, mission_type: int, result: int = M.MAV_MISSION_OPERATION_CANCELLED) -> None:
        c = self.client
        c.send(c.mav.mission_ack_encode(c.target_system, c.target_component, result, mission_type))

    def _exchange(self, encode: Callable[[], Any], mission_type: int, operation: str, answer: str) -> Any:
        """Send ``encode()`` until the vehicle answers with ``answer`` (MISSION_COUNT or MISSION_ACK);
        a MISSION_ACK with an error raises :class:`MissionRefused`."""
        c = self.client
        for _ in range(self.retries + 1):
            t_sent = c.clock.now()
            self._send(encode())
            while (msg := self._next(t_sent + self.timeout_s)) is not None:
                kind = msg.get_type()
                if kind not in (answer, "MISSION_ACK") or msg.mission_type != mission_type:
                    continue
                if kind == "MISSION_ACK" and msg.type != M.MAV_MISSION_ACCEPTED:
                    raise MissionRefused(operation, mission_type, int(msg.type), self._reason())
                if kind == answer:
                    self.opaque_ids[mission_type] = opaque_id(msg)
                    return msg
        raise TransferTimeout(f"{c.url}: {operation} of the {type_name(mission_type)}: no {answer} after "
                              f"{self.retries + 1} tries of {self.timeout_s:g} s")

    def _upload(self, items: Sequence[MissionItem], mission_type: int) -> int:
        c = self.client
        name = type_name(mission_type)
        count = c.mav.mission_count_encode(c.target_system, c.target_component, len(items), mission_type)
        if not items:
            self._exchange(lambda: count, mission_type, "upload", "MISSION_ACK")
            return self.opaque_ids[mission_type]
        tries: dict[int, int] = {}  # seq (-1: the MISSION_COUNT) -> times sent
        sent_at: dict[int, float] = {}  # seq -> when last sent
        last = -1  # the last thing sent

        def send(seq: int, legacy: bool = False) -> None:
            nonlocal last
            self._send(count if seq < 0 else self._item_message(items[seq], legacy))
            tries[seq] = tries.get(seq, 0) + 1
            sent_at[seq] = c.clock.now()
            last = seq

        def give_up(why: str) -> TransferTimeout:
            self._cancel(mission_type)
            return TransferTimeout(f"{c.url}: upload of the {name}: {why}; cancelled")

        send(-1)
        while True:
            msg = self._next(sent_at[last] + (self.timeout_s if last < 0 else self.item_timeout_s))
            if msg is None:  # silence: say the last thing again
                if tries[last] > self.retries:
                    if last < 0:
                        raise give_up(f"no request for item 0 after {tries[last]} MISSION_COUNT")
                    awaited = f"a request for item {last + 1}" if last + 1 < len(items) else "its MISSION_ACK"
                    raise give_up(f"item {last} sent {tries[last]} times without {awaited}")
                send(last)
                continue
            if getattr(msg, "mission_type", mission_type) != mission_type:
                continue
            kind = msg.get_type()
            if kind == "MISSION_ACK":
                if msg.type != M.MAV_MISSION_ACCEPTED:
                    raise MissionRefused("upload", mission_type, int(msg.type), self._reason())
                if last == len(items) - 1:
                    self.opaque_ids[mission_type] = opaque_id(msg)
                    return self.opaque_ids[mission_type]
                continue  # the late ACK of an earlier transfer
            if kind not in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                continue
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                self._cancel(mission_type, M.MAV_MISSION_INVALID_SEQUENCE)
                raise MissionRefused("upload", mission_type, M.MAV_MISSION_INVALID_SEQUENCE,
                                     f"the vehicle asked for item {seq} of {len(items)}")
            if seq == last and c.clock.now() - sent_at[seq] < CROSSED_S:
                continue  # our answer to it is on its way
            if tries.get(seq, 0) > self.retries:
                raise give_up(f"item {seq} asked for {tries[seq] + 1} times: the vehicle does not receive it")
            send(seq, legacy=kind == "MISSION_REQUEST" and not self._takes_item_int())

    def _takes_item_int(self) -> bool:
        """The vehicle declares MAV_PROTOCOL_CAPABILITY_MISSION_INT (its AUTOPILOT_VERSION asked for
        once, by REQUEST_MESSAGE or the older REQUEST_AUTOPILOT_CAPABILITIES, briefly: its upload waits)."""
        c = self.client
        if self._mission_int is None:
            for ask in ((M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                        (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)):
                if "AUTOPILOT_VERSION" in c.latest:
                    break
                with contextlib.suppress(GroundStationError):
                    c.command(*ask, timeout_s=0.3, retries=1)
                    c.advance_until(lambda: "AUTOPILOT_VERSION" in c.latest, 0.3)
            version = c.latest.get("AUTOPILOT_VERSION")
            self._mission_int = version is not None and bool(version.capabilities
                                                            & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        return self._mission_int

    def _item_message(self, item: MissionItem, legacy: bool) -> Any:
        c = self.client
        head = (c.target_system, c.target_component, item.seq, item.frame, item.command, item.current,
                item.autocontinue, *item.params)
        if legacy:
            return c.mav.mission_item_encode(*head, *_legacy_xy(item), item.z, item.mission_type)
        return c.mav.mission_item_int_encode(*head, item.x, item.y, item.z, item.mission_type)

    def _download(self, mission_type: int) -> tuple[MissionItem, ...]:
        c = self.client
        ts, tc = c.target_system, c.target_component
        count = int(self._exchange(lambda: c.mav.mission_request_list_encode(ts, tc, mission_type), mission_type,
                                   "download", "MISSION_COUNT").count)
        items: list[MissionItem] = []
        while len(items) < count:
            seq = len(items)
            for _ in range(self.retries + 1):
                t_sent = c.clock.now()
                self._send(c.mav.mission_request_int_encode(ts, tc, seq, mission_type))
                item = self._await_item(seq, mission_type, t_sent + self.item_timeout_s)
                if item is not None:
                    items.append(item)
                    break
            else:
                self._cancel(mission_type)
                raise TransferTimeout(f"{c.url}: download of the {type_name(mission_type)}: no item {seq} of {count} "
                                      f"after {self.retries + 1} requests of {self.item_timeout_s:g} s; cancelled")
        self._cancel(mission_type, M.MAV_MISSION_ACCEPTED)  # the end of a download: the ground's ACK
        return tuple(items)

    def _await_item(self, seq: int, mission_type: int, deadline: float) -> MissionItem | None:
        while (msg := self._next(deadline)) is not None:
            kind = msg.get_type()
            if getattr(msg, "mission_type", mission_type) != mission_type:
                continue
            if kind == "MISSION_ACK" and msg.type != M.MAV_MISSION_ACCEPTED:  # an error mid-download
                raise MissionRefused("download", mission_type, int(msg.type), self._reason())
            if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and msg.seq == seq:
                return _item_from_msg(msg, mission_type)
        return None
