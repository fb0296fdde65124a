"""A ground station's side of the mission protocol for the lock-step tests: plan items as
MISSION_ITEM_INT field tuples, upload and download answered request by request with
pymavlink's codec over the rig's UDP socket."""

from __future__ import annotations

import math

from fcu.vehicle.plans import Cmd, Frame, PlanType

from .lockstep import M

HOME_LAT, HOME_LON = 47.397742, 8.545594
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = math.nan


def wp(seq, north_m=0.0, east_m=0.0, alt=10.0, command=Cmd.NAV_WAYPOINT, frame=REL, params=(0.0, 0.0, 0.0, NAN),
       kind=PlanType.MISSION):
    """A MISSION_ITEM_INT's fields as a tuple (seq, frame, command, current, autocontinue, p1-p4, x, y, z, type)."""
    lat = HOME_LAT + north_m / 111_195.0
    lon = HOME_LON + east_m / (111_195.0 * math.cos(math.radians(HOME_LAT)))
    return (seq, int(frame), int(command), 0, 1, *params, int(round(lat * 1e7)), int(round(lon * 1e7)), alt, int(kind))


def do(seq, command, *params, kind=PlanType.MISSION):
    p = [*params, 0.0, 0.0, 0.0, 0.0][:4]
    return (seq, int(Frame.MISSION), int(command), 0, 1, *p, 0, 0, 0.0, int(kind))


def send_item(rig, item, legacy=False):
    seq, frame, command, current, auto, p1, p2, p3, p4, x, y, z, kind = item
    if legacy:
        scale = 1e-7 if frame in (0, 3, 5, 6, 10, 11) else 1e-4
        rig.gcs.mav.mission_item_send(1, 1, seq, frame, command, current, auto, p1, p2, p3, p4, x * scale,
                                      y * scale, z, kind)
    else:
        rig.gcs.mav.mission_item_int_send(1, 1, seq, frame, command, current, auto, p1, p2, p3, p4, x, y, z, kind)


def requests(rig):
    """The (seq, type, message name) of every request the vehicle sent since the last call."""
    rig.gcs.pump()
    out = [(m.seq, m.mission_type, m.get_type()) for m in rig.gcs.inbox
           if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]
    rig.gcs.inbox = [m for m in rig.gcs.inbox if m.get_type() not in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]
    return out


def payload(msg) -> bytes:
    raw = msg.get_msgbuf()
    return bytes(raw[10 : 10 + raw[1]])


def opaque_id(msg) -> int:
    """The opaque_id extension of MISSION_COUNT / MISSION_ACK (pymavlink's dialect lacks it)."""
    return int.from_bytes((payload(msg)[4 if msg.get_type() == "MISSION_ACK" else 5 :] + bytes(4))[:4], "little")


def upload(rig, items, kind=PlanType.MISSION, legacy=False):
    """Upload the way a ground station does it, answering each request; returns the MISSION_ACK."""
    rig.gcs.take("MISSION_ACK")
    requests(rig)
    rig.gcs.mav.mission_count_send(1, 1, len(items), int(kind))
    for _ in range(len(items) + 1):
        rig.step(0.01)
        acks = rig.gcs.take("MISSION_ACK")
        if acks:
            return acks[-1]
        asked = requests(rig)
        assert asked, "the vehicle asked for nothing"
        for seq, _, _ in asked:
            send_item(rig, items[seq], legacy)
    rig.step(0.01)
    (ack,) = rig.gcs.take("MISSION_ACK")
    return ack


def download(rig, kind=PlanType.MISSION, legacy=False):
    """(MISSION_COUNT, items) as a ground station downloads them."""
    rig.gcs.take("MISSION_COUNT")
    rig.gcs.mav.mission_request_list_send(1, 1, int(kind))
    rig.step(0.01)
    (count,) = rig.gcs.take("MISSION_COUNT")
    got = []
    for seq in range(count.count):
        if legacy:
            rig.gcs.mav.mission_request_send(1, 1, seq, int(kind))
        else:
            rig.gcs.mav.mission_request_int_send(1, 1, seq, int(kind))
        rig.step(0.01)
        (item,) = rig.gcs.take("MISSION_ITEM" if legacy else "MISSION_ITEM_INT")
        got.append(item)
    rig.gcs.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, int(kind))
    rig.step(0.01)
    return count, got


def fields(msg):
    return (msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2, msg.param3,
            msg.param4, msg.x, msg.y, msg.z, msg.mission_type)


def same(a, b):
    """Field tuples equal, NaN equal to NaN (the current flag not compared)."""
    return all((x == y) or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
               for i, (x, y) in enumerate(zip(a, b)) if i != 3) and len(a) == len(b)


def said(rig) -> str:
    return "".join(rig.gcs.texts())
