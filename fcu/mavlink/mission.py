"""The MAVLink mission microservice, vehicle side: upload, download and clear of the three
plan types (mission, fence, rally), as https://mavlink.io/en/services/mission.html has it.

Upload (the ground station writes a plan)::

    GCS  MISSION_COUNT(n, type)        -> vehicle
         <- MISSION_REQUEST_INT(0)        (PX4 flavor; MISSION_REQUEST once the partner has sent
    GCS  MISSION_ITEM_INT(0)  -> ...       a legacy MISSION_ITEM. ArduPilot flavor: always
                                           MISSION_REQUEST, as ArduPilot; either item is taken)
         <- MISSION_ACK(result, type, opaque_id)   after item n-1, or at the first error

The items are collected apart from the plan in force; only when the last has arrived and
the whole plan passes :func:`fcu.vehicle.plans.check_plan` does it replace the old one
(:meth:`fcu.vehicle.plans.Plans.replace`), so a plan is never half uploaded. Every refusal
is a MISSION_ACK with its MAV_MISSION_RESULT and a STATUSTEXT naming the item.

Transfer faults, handled as PX4 does:

* a request whose item does not come: asked again every :data:`RETRY_S`; after
  :data:`TIMEOUT_S` of silence the upload is cancelled (MISSION_ACK OPERATION_CANCELLED and
  a STATUSTEXT) and the previous plan stays;
* an item that comes twice (a retry crossing the answer): ignored, the expected one asked
  for again; an item ahead of the expected one: INVALID_SEQUENCE, the upload ends;
* a second MISSION_COUNT from the same partner mid-transfer: the ground station started
  over; the partial upload is dropped and the new one begins. From another partner:
  DENIED, the first transfer goes on;
* MISSION_ACK with OPERATION_CANCELLED from the partner: the upload ends, nothing changes.

Download is stateless: MISSION_REQUEST_LIST is answered with MISSION_COUNT, and every
MISSION_REQUEST_INT / MISSION_REQUEST with its item, so several requests at once (as
MAVProxy sends them), repeated ones and interleaved downloads from several ground stations
are all answered. Time here is the protocol clock the server passes in: the wall clock
when it runs on the wall clock (the peer's own timeouts run on it), simulated time in
lock-step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from ..vehicle.modes import Flavor
from ..vehicle.plans import (
    CAPACITY,
    GLOBAL_FRAMES,
    Cmd,
    Frame,
    PlanError,
    PlanItem,
    Plans,
    PlanType,
    Problem,
    check_item,
)
from .extensions import MissionAck, MissionCount
from .links import Link

M = mavlink

_PLAN_TYPES = frozenset(int(k) for k in PlanType)

#: a request unanswered this long (s) is sent again
RETRY_S = 0.25
#: an upload whose partner is silent this long (s) is cancelled
TIMEOUT_S = 5.0

RESULT = {
    Problem.ERROR: M.MAV_MISSION_ERROR,
    Problem.UNSUPPORTED_FRAME: M.MAV_MISSION_UNSUPPORTED_FRAME,
    Problem.UNSUPPORTED: M.MAV_MISSION_UNSUPPORTED,
    Problem.NO_SPACE: M.MAV_MISSION_NO_SPACE,
    Problem.INVALID: M.MAV_MISSION_INVALID,
    Problem.INVALID_PARAM1: M.MAV_MISSION_INVALID_PARAM1,
    Problem.INVALID_PARAM2: M.MAV_MISSION_INVALID_PARAM2,
    Problem.INVALID_PARAM3: M.MAV_MISSION_INVALID_PARAM3,
    Problem.INVALID_PARAM4: M.MAV_MISSION_INVALID_PARAM4,
    Problem.INVALID_PARAM5_X: M.MAV_MISSION_INVALID_PARAM5_X,
    Problem.INVALID_PARAM6_Y: M.MAV_MISSION_INVALID_PARAM6_Y,
    Problem.INVALID_PARAM7: M.MAV_MISSION_INVALID_PARAM7,
    Problem.INVALID_SEQUENCE: M.MAV_MISSION_INVALID_SEQUENCE,
    Problem.DENIED: M.MAV_MISSION_DENIED,
    Problem.OPERATION_CANCELLED: M.MAV_MISSION_OPERATION_CANCELLED,
}


@dataclasses.dataclass
class Upload:
    """An upload in progress: who sends it, on which link, what has come so far."""

    link: Link
    partner: tuple[int, int]  # (system, component)
    kind: PlanType
    count: int
    items: list[PlanItem]
    legacy: bool  # ask with MISSION_REQUEST: ArduPilot's way, or the partner answered with MISSION_ITEM
    last_heard_s: float
    last_request_s: float


def item_from_int(msg) -> PlanItem:
    return PlanItem(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                    float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
                    int(msg.x), int(msg.y), float(msg.z))


def wire_per_unit(frame: int) -> float:
    """MISSION_ITEM_INT's x, y per MISSION_ITEM's: 1e7 (degrees) in global frames, 1e4 (m) in
    local ones, 1 in MAV_FRAME_MISSION (params 5 and 6 as they are)."""
    if frame in GLOBAL_FRAMES:
        return 1e7
    return 1.0 if frame == Frame.MISSION else 1e4


def item_from_legacy(msg) -> PlanItem:
    """A MISSION_ITEM (latitude and longitude as float degrees in global frames)."""
    frame = int(msg.frame)
    scale = wire_per_unit(frame)
    x, y = float(msg.x), float(msg.y)
    if not (math.isfinite(x) and math.isfinite(y)) or max(abs(x), abs(y)) * scale >= 2**31:
        xi = yi = 2**31 - 1  # out of range: refused by the item check
    else:
        xi, yi = int(round(x * scale)), int(round(y * scale))
    return PlanItem(int(msg.seq), frame, int(msg.command), int(msg.current), int(msg.autocontinue),
                    float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4), xi, yi, float(msg.z))


#: MISSION_ITEM(_INT).current of ArduPilot's guided goto: fly there in GUIDED, outside the mission
GUIDED_GOTO = 2


class MissionService:
    """The mission protocol of one vehicle, over all its links."""

    def __init__(self, plans: Plans, clock: Callable[[], float], flavor: Flavor,
                 statustext: Callable[[int, str, Link], None],
                 home_item: Callable[[], PlanItem], current_seq: Callable[[], int],
                 guided_goto: Callable[[PlanItem, Link], int] | None = None) -> None:
        """``home_item``: the ArduPilot flavor's item 0 (home, where it is now); ``current_seq``:
        the mission item the navigator flies (marked ``current`` in downloads); ``guided_goto``:
        what the ArduPilot flavor does with an item of ``current`` 2, returning the
        MAV_MISSION_RESULT to acknowledge."""
        self.plans = plans
        self.clock = clock
        self.flavor = flavor
        self.say = statustext
        self.home_item = home_item
        self.current_seq = current_seq
        self.guided_goto = guided_goto
        self.upload: Upload | None = None
        #: the last upload that ended, (partner, type, last seq, result), so that a repeated last
        #: item (its MISSION_ACK was lost) is answered with the same ACK again, as PX4 does
        self._ended: tuple[tuple[int, int], int, int, int] | None = None
        self.handlers = {
            "MISSION_COUNT": self._count,
            "MISSION_ITEM_INT": self._item_int,
            "MISSION_ITEM": self._item_legacy,
            "MISSION_REQUEST_LIST": self._request_list,
            "MISSION_REQUEST_INT": self._request_int,
            "MISSION_REQUEST": self._request_legacy,
            "MISSION_ACK": self._ack_in,
            "MISSION_CLEAR_ALL": self._clear_all,
        }

    # -- helpers ---------------------------------------------------------------------------
    def _ack(self, link: Link, to: tuple[int, int], kind: int, result: int) -> None:
        ident = self.plans.opaque_id(PlanType(kind)) if kind in _PLAN_TYPES else 0
        link.send(MissionAck(to[0], to[1], result, kind, ident))

    def _refuse(self, link: Link, to: tuple[int, int], kind: int, error: PlanError) -> None:
        self.say(M.MAV_SEVERITY_WARNING, f"mission upload refused: {error.reason}", link)
        self._ack(link, to, kind, RESULT[error.problem])

    def _kind(self, link: Link, msg, to: tuple[int, int]) -> PlanType | None:
        raw = int(getattr(msg, "mission_type", 0))
        try:
            return PlanType(raw)
        except ValueError:
            self._refuse(link, to, raw, PlanError(Problem.UNSUPPORTED, None, f"mission type {raw} is not a plan type"))
            return None

    def _request(self, upload: Upload) -> None:
        seq = len(upload.items)
        sysid, compid = upload.partner
        if upload.legacy:
            upload.link.send(M.MAVLink_mission_request_message(sysid, compid, seq, upload.kind))
        else:
            upload.link.send(M.MAVLink_mission_request_int_message(sysid, compid, seq, upload.kind))
        upload.last_request_s = self.clock()

    def _stored(self, kind: PlanType) -> tuple[PlanItem, ...]:
        """The plan as a ground station downloads it (ArduPilot: item 0 is home, as it is now)."""
        items = self.plans.items(kind)
        if kind is PlanType.MISSION and self.flavor is Flavor.ARDUPILOT:
            return (self.home_item(), *items[1:])
        return items

    # -- upload ----------------------------------------------------------------------------------
    def _count(self, link: Link, msg) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        self._ended = None
        kind = self._kind(link, msg, partner)
        if kind is None:
            return
        busy = self.upload
        if busy is not None and busy.partner != partner:
            self._refuse(link, partner, kind, PlanError(
                Problem.DENIED, None, f"another upload (system {busy.partner[0]}) is in progress"))
            return
        self.upload = None  # the same partner starting over drops its partial upload
        count = int(msg.count)
        if count > CAPACITY[kind]:
            self._refuse(link, partner, kind, PlanError(
                Problem.NO_SPACE, None, f"{count} items: this vehicle holds at most {CAPACITY[kind]}"))
            return
        if count == 0:
            self.plans.clear(kind)
            self._ack(link, partner, kind, M.MAV_MISSION_ACCEPTED)
            return
        now = self.clock()
        # ArduPilot asks with MISSION_REQUEST (and takes either item message back), PX4 with _INT
        self.upload = Upload(link, partner, kind, count, [], self.flavor is Flavor.ARDUPILOT, now, now)
        self._request(self.upload)

    def _item_int(self, link: Link, msg) -> None:
        self._item(link, msg, item_from_int(msg), legacy=False)

    def _item_legacy(self, link: Link, msg) -> None:
        self._item(link, msg, item_from_legacy(msg), legacy=True)

    def _item(self, link: Link, msg, item: PlanItem, legacy: bool) -> None:
        upload = self.upload
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = int(getattr(msg, "mission_type", 0))
        if (item.current == GUIDED_GOTO and kind == PlanType.MISSION and self.flavor is Flavor.ARDUPILOT
                and self.guided_goto is not None):
            # ArduPilot's guided goto (DroneKit's simple_goto): not part of any upload
            self._ack(link, partner, PlanType.MISSION, self.guided_goto(item, link))
            return
        if upload is None or upload.partner != partner:
            ended = self._ended
            if ended is not None and ended[:3] == (partner, int(getattr(msg, "mission_type", 0)), item.seq):
                self._ack(link, partner, ended[1], ended[3])  # its ACK was lost: the same answer again
            return  # else no upload from this partner: a late retry of one that ended
        upload.last_heard_s = self.clock()
        if legacy:
            upload.legacy = True
        if kind != upload.kind:
            self.upload = None
            self._refuse(link, partner, upload.kind, PlanError(
                Problem.ERROR, item.seq, f"item {item.seq} is of mission type {kind}, the upload of type "
                f"{int(upload.kind)}; the previous plan stays"))
            return
        expected = len(upload.items)
        if item.seq < expected:
            self._request(upload)  # a duplicate: ask again for the one we need
            return
        if item.seq > expected:
            self.upload = None
            self._refuse(link, partner, upload.kind, PlanError(
                Problem.INVALID_SEQUENCE, item.seq, f"item {item.seq} came where item {expected} was requested; "
                "the previous plan stays"))
            return
        if self.flavor is Flavor.ARDUPILOT and upload.kind == PlanType.MISSION and not item.autocontinue:
            # ArduPilot keeps no autocontinue flag: every item goes on to the next (and reads back 1)
            item = dataclasses.replace(item, autocontinue=1)
        error = check_item(upload.kind, item, self.flavor, upload.count)
        if error is not None:
            self.upload = None
            self._refuse(link, partner, upload.kind, dataclasses.replace(error, reason=error.reason +
                                                                         "; the previous plan stays"))
            return
        upload.items.append(item)
        if len(upload.items) < upload.count:
            self._request(upload)
            return
        self.upload = None
        error = self.plans.replace(upload.kind, upload.items)
        if error is not None:
            self._refuse(link, partner, upload.kind, dataclasses.replace(error, reason=error.reason +
                                                                         "; the previous plan stays"))
            return
        self._ack(link, partner, upload.kind, M.MAV_MISSION_ACCEPTED)
        self._ended = (partner, int(upload.kind), upload.count - 1, M.MAV_MISSION_ACCEPTED)
        self.say(M.MAV_SEVERITY_INFO, f"{upload.kind.name.lower()} of {upload.count} items uploaded", link)

    def _ack_in(self, link: Link, msg) -> None:
        upload = self.upload
        if upload is not None and upload.partner == (msg.get_srcSystem(), msg.get_srcComponent()):
            self.upload = None  # any ACK from the partner ends its upload (CANCELLED, or an error of its own)
            self.say(M.MAV_SEVERITY_INFO, f"mission upload cancelled by the ground station at item "
                     f"{len(upload.items)}; the previous plan stays", link)

    def poll(self) -> None:
        """Re-request an item that did not come; cancel a silent upload."""
        upload = self.upload
        if upload is None:
            return
        now = self.clock()
        if now - upload.last_heard_s >= TIMEOUT_S:
            self.upload = None
            self.say(M.MAV_SEVERITY_WARNING, f"mission upload timed out waiting for item {len(upload.items)} "
                     f"({TIMEOUT_S:g} s without an answer); the previous plan stays", upload.link)
            self._ack(upload.link, upload.partner, upload.kind, M.MAV_MISSION_OPERATION_CANCELLED)
        elif now - upload.last_request_s >= RETRY_S:
            self._request(upload)

    # -- download and clear -----------------------------------------------------------------------
    def _request_list(self, link: Link, msg) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = self._kind(link, msg, partner)
        if kind is None:
            return
        link.send(MissionCount(partner[0], partner[1], len(self._stored(kind)), kind, self.plans.opaque_id(kind)))

    def _requested(self, link: Link, msg) -> tuple[PlanType, PlanItem] | None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = self._kind(link, msg, partner)
        if kind is None:
            return None
        items = self._stored(kind)
        seq = int(msg.seq)
        if not 0 <= seq < len(items):
            self.say(M.MAV_SEVERITY_WARNING, f"mission download: item {seq} requested, the "
                     f"{kind.name.lower()} has {len(items)}", link)
            self._ack(link, partner, kind, M.MAV_MISSION_INVALID_SEQUENCE)
            return None
        item = items[seq]
        if kind is PlanType.MISSION:
            item = dataclasses.replace(item, current=int(seq == self.current_seq()))
        return kind, item

    def _request_int(self, link: Link, msg) -> None:
        found = self._requested(link, msg)
        if found is not None:
            kind, it = found
            link.send(M.MAVLink_mission_item_int_message(
                msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command, it.current,
                it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, kind))

    def _request_legacy(self, link: Link, msg) -> None:
        found = self._requested(link, msg)
        if found is not None:
            kind, it = found
            scale = wire_per_unit(it.frame)
            link.send(M.MAVLink_mission_item_message(
                msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command, it.current,
                it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x / scale, it.y / scale, it.z, kind))

    def _clear_all(self, link: Link, msg) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        raw = int(getattr(msg, "mission_type", 0))
        if raw == M.MAV_MISSION_TYPE_ALL:
            kinds = list(PlanType)
        else:
            kind = self._kind(link, msg, partner)
            if kind is None:
                return
            kinds = [kind]
        for kind in kinds:
            self.plans.clear(kind)
        if self.upload is not None and self.upload.kind in kinds:
            self.upload = None
        self._ack(link, partner, raw, M.MAV_MISSION_ACCEPTED)


def home_plan_item(lat_deg: float, lon_deg: float, alt_amsl_m: float) -> PlanItem:
    """ArduPilot's item 0: home as a waypoint, altitude AMSL."""
    return PlanItem(0, int(Frame.GLOBAL), int(Cmd.NAV_WAYPOINT), 0, 1, 0.0, 0.0, 0.0, 0.0,
                    int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), float(alt_amsl_m))
