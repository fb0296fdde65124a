"""Messages with the MAVLink 2 extension fields that the installed pymavlink dialect lacks.

pymavlink's ``common`` dialect still defines MISSION_COUNT, MISSION_ACK and MISSION_CURRENT
without the extensions MAVLink added for plan ids (``opaque_id``; ``mission_id``,
``fence_id``, ``rally_points_id``), which PX4 sends and QGroundControl and MAVSDK read. An
extension field is appended to the payload and is not part of the CRC extra, so these
subclasses pack the standard fields and then the extensions; a receiver with the older
definition decodes the standard fields and ignores the rest, and MAVLink 2's trailing-zero
truncation drops extensions that are 0.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
_U32 = struct.Struct("<I")
_THREE_U32 = struct.Struct("<III")


class MissionCount(M.MAVLink_mission_count_message):
    """MISSION_COUNT with ``opaque_id`` (uint32): the id of the plan on the vehicle."""

    def __init__(self, target_system: int, target_component: int, count: int, mission_type: int = 0,
                 opaque_id: int = 0) -> None:
        super().__init__(target_system, target_component, count, mission_type)
        self.opaque_id = opaque_id

    def pack(self, mav: M.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.count, self.target_system, self.target_component, self.mission_type)
        return self._pack(mav, self.crc_extra, payload + _U32.pack(self.opaque_id), force_mavlink1=force_mavlink1)


class MissionAck(M.MAVLink_mission_ack_message):
    """MISSION_ACK with ``opaque_id`` (uint32): the id of the plan now in force."""

    def __init__(self, target_system: int, target_component: int, type: int, mission_type: int = 0,
                 opaque_id: int = 0) -> None:
        super().__init__(target_system, target_component, type, mission_type)
        self.opaque_id = opaque_id

    def pack(self, mav: M.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.target_system, self.target_component, self.type, self.mission_type)
        return self._pack(mav, self.crc_extra, payload + _U32.pack(self.opaque_id), force_mavlink1=force_mavlink1)


class MissionCurrent(M.MAVLink_mission_current_message):
    """MISSION_CURRENT with ``mission_id``, ``fence_id`` and ``rally_points_id`` (uint32)."""

    def __init__(self, seq: int, total: int, mission_state: int, mission_mode: int, mission_id: int = 0,
                 fence_id: int = 0, rally_points_id: int = 0) -> None:
        super().__init__(seq, total, mission_state, mission_mode)
        self.mission_id = mission_id
        self.fence_id = fence_id
        self.rally_points_id = rally_points_id

    def pack(self, mav: M.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.seq, self.total, self.mission_state, self.mission_mode)
        ids = _THREE_U32.pack(self.mission_id, self.fence_id, self.rally_points_id)
        return self._pack(mav, self.crc_extra, payload + ids, force_mavlink1=force_mavlink1)


#: SET_ATTITUDE_TARGET: the standard payload's length, and ``thrust_body`` (float[3]) after it
_ATTITUDE_TARGET_BASE = 39
_THREE_F32 = struct.Struct("<fff")
#: its type_mask bit that makes ``thrust_body`` the thrust (MAVLink's ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET)
THRUST_BODY_SET = 32


def thrust_body(msg: M.MAVLink_set_attitude_target_message) -> tuple[float, float, float]:
    """SET_ATTITUDE_TARGET's ``thrust_body`` extension (body FRD, normalised; zeros when the
    sender left it out or MAVLink 2 truncated it), read from the received frame."""
    buf = msg.get_msgbuf()
    if not buf or buf[0] != 0xFD:  # MAVLink 1 carries no extensions
        return (0.0, 0.0, 0.0)
    length = buf[1]
    payload = bytes(buf[10:10 + length]) + bytes(_ATTITUDE_TARGET_BASE + 12)
    return _THREE_F32.unpack_from(payload, _ATTITUDE_TARGET_BASE)
