"""Load and fault generators shared by the fault tests (tests/test_flood.py,
tests/test_faults.py) and the benchmarks that print their figures (benchmarks/flood.py,
benchmarks/fuzz.py).

* :func:`flood_pool` and :func:`flood`: a datagram flood at a fixed rate, a mix of valid
  COMMAND_LONGs, valid SET_POSITION_TARGET_LOCAL_NED setpoints and garbage bytes; run in
  another process with ``python -m tests.faults flood HOST PORT RATE SECONDS`` (it prints one
  JSON line: what it sent and what came back to it);
* :class:`Fuzzer`: random and mutated MAVLink packets, each built here byte by byte (the
  framing, the CRC with its CRC extra, the signature), of the kinds in :data:`KINDS`;
* :class:`FuzzRig`: a vehicle in lock-step in this process, fed a fuzzer's packets over a
  real UDP socket, checking after every step that no NaN or infinity reached the mixer.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import random
import re
import socket
import struct
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import mcrf4xx, x25crc

ROOT = Path(__file__).resolve().parents[1]
M = mavlink
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_HEADER_V1 = struct.Struct("<BBBBBB")


def crc16(data: bytes) -> int:
    return mcrf4xx(data, 0xFFFF) if mcrf4xx is not None else x25crc(data).crc


def frame_v2(msgid: int, payload: bytes, seq: int = 0, sysid: int = 255, compid: int = 190,
             crc_extra: int | None = None, incompat: int = 0, compat: int = 0,
             sign: tuple[bytes, int, int] | None = None) -> bytes:
    """A MAVLink 2 packet: ``payload`` truncated of trailing zeros (one byte kept), the CRC
    with ``crc_extra`` (the dialect's for ``msgid`` if None), signed when ``sign`` is
    ``(key, link_id, timestamp)``."""
    payload = payload.rstrip(b"\0") or payload[:1]
    if crc_extra is None:
        crc_extra = M.mavlink_map[msgid].crc_extra
    if sign is not None:
        incompat |= M.MAVLINK_IFLAG_SIGNED
    header = _HEADER_V2.pack(0xFD, len(payload), incompat, compat, seq & 0xFF, sysid, compid, msgid & 0xFFFF,
                             msgid >> 16)
    packet = header + payload + struct.pack("<H", crc16(header[1:] + payload + bytes((crc_extra,))))
    if sign is not None:
        key, link_id, timestamp = sign
        tail = bytes((link_id,)) + timestamp.to_bytes(6, "little")
        packet += tail + hashlib.sha256(key + packet + tail).digest()[:6]
    return packet


def frame_v1(msgid: int, payload: bytes, seq: int = 0, sysid: int = 255, compid: int = 190) -> bytes:
    header = _HEADER_V1.pack(0xFE, len(payload), seq & 0xFF, sysid, compid, msgid & 0xFF)
    extra = M.mavlink_map[msgid].crc_extra if msgid in M.mavlink_map else 0
    return header + payload + struct.pack("<H", crc16(header[1:] + payload + bytes((extra,))))


# ------------------------------------------------------------------------------ the flood


def flood_pool(seed: int = 1, target_system: int = 1, garbage_share: float = 1 / 3, size: int = 3000) -> list[bytes]:
    """Datagrams to cycle through: a third valid COMMAND_LONGs (REQUEST_MESSAGE of
    AUTOPILOT_VERSION and of PROTOCOL_VERSION's neighbour HOME_POSITION, a hold mode set again),
    a third valid setpoints holding (0, 0, -2.5) NED, a third garbage (random bytes, a
    truncated or corrupted packet)."""
    rng = random.Random(seed)
    mav = M.MAVLink(None, srcSystem=200, srcComponent=1)  # another sender than the ground station
    commands = [
        mav.command_long_encode(target_system, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                0, 0, 0, 0, 0, 0),
        mav.command_long_encode(target_system, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HOME_POSITION,
                                0, 0, 0, 0, 0, 0),
        mav.command_long_encode(target_system, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                50_000, 0, 0, 0, 0, 0),
    ]
    mask = 0b0000_1101_1111_1000  # position only
    setpoint = mav.set_position_target_local_ned_encode(0, target_system, 1, M.MAV_FRAME_LOCAL_NED, mask,
                                                        0.0, 0.0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
    good = [c.pack(mav) for c in commands]
    sp = setpoint.pack(mav)
    pool: list[bytes] = []
    for i in range(size):
        r = rng.random()
        if r < garbage_share:
            g = rng.randrange(3)
            if g == 0:
                pool.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120))))
            elif g == 1:
                p = good[i % len(good)]
                pool.append(p[: rng.randrange(1, len(p))])
            else:
                b = bytearray(sp)
                b[rng.randrange(10, len(b))] ^= 0x5A
                pool.append(bytes(b))
        elif r < (1 + garbage_share) / 2:
            pool.append(good[i % len(good)])
        else:
            pool.append(sp)
    return pool


def flood(host: str, port: int, rate_hz: float, seconds: float, seed: int = 1, burst_first: int = 0) -> dict:
    """Send :func:`flood_pool`'s datagrams to ``host:port`` at ``rate_hz`` for ``seconds`` of wall
    time (paced every millisecond; ``burst_first`` of them first as fast as the socket takes
    them), reading what comes back meanwhile. Returns the figures."""
    pool = flood_pool(seed)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.setblocking(False)
    for i in range(burst_first):
        try:
            sock.sendto(pool[i % len(pool)], (host, port))
        except (BlockingIOError, ConnectionRefusedError):
            pass
    codec = M.MAVLink(None)
    codec.robust_parsing = True
    replies: Counter[str] = Counter()
    texts: Counter[str] = Counter()
    overflow: list[str] = []  # the vehicle's overflow warnings
    sent = 0
    t0 = time.monotonic()
    end = t0 + seconds
    while True:
        now = time.monotonic()
        if now >= end:
            break
        due = int((now - t0) * rate_hz)
        while sent < due:
            try:
                sock.sendto(pool[sent % len(pool)], (host, port))
            except (BlockingIOError, ConnectionRefusedError):
                pass
            sent += 1
        while True:  # what the vehicle answers this sender (ACKs, the overflow warning)
            try:
                data = sock.recv(65535)
            except (BlockingIOError, ConnectionRefusedError):
                break
            for msg in codec.parse_buffer(data) or []:
                kind = msg.get_type()
                replies[kind] += 1
                if kind == "STATUSTEXT":
                    texts[msg.text] += 1
                    if "overflow" in msg.text:
                        overflow.append(msg.text)
        time.sleep(0.0005)
    elapsed = time.monotonic() - t0
    sock.close()
    return {"sent": sent + burst_first, "burst": burst_first, "seconds": elapsed, "rate_hz": sent / elapsed,
            "replies": dict(replies), "texts": dict(texts.most_common(5)), "overflow": overflow}


def flood_command(host: str, port: int, rate_hz: float, seconds: float, seed: int = 1,
                  burst_first: int = 0) -> list[str]:
    """The command line of a flood in another process (run it with ``cwd=ROOT``)."""
    return [sys.executable, "-m", "tests.faults", "flood", host, str(port), str(rate_hz), str(seconds), str(seed),
            str(burst_first)]


# ------------------------------------------------------------------------------ fuzzing

_F32_MAX = 3.4028234663852886e38
_SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 1e38, -1e38, _F32_MAX, -_F32_MAX,
                   1.4e-45, -1.4e-45, 1e-38, 1e6, -1e6, 65535.0, 2147483648.0, 4294967296.0, 21196.0, 3.14159)
_INT_RANGES = {"b": (-128, 127), "B": (0, 255), "h": (-32768, 32767), "H": (0, 65535),
               "i": (-(1 << 31), (1 << 31) - 1), "I": (0, (1 << 32) - 1),
               "q": (-(1 << 63), (1 << 63) - 1), "Q": (0, (1 << 64) - 1)}


def _items(fmt: str) -> list[tuple[str, int]]:
    """The items of a ``struct`` format in order, as (code, length of an 's' item or 1)."""
    out: list[tuple[str, int]] = []
    count = ""
    for ch in fmt.lstrip("<"):
        if ch.isdigit():
            count += ch
            continue
        n = int(count) if count else 1
        count = ""
        if ch == "s":
            out.append(("s", n))
        else:
            out.extend([(ch, 1)] * n)
    return out


def hostile(rng: random.Random, code: str, size: int = 1):
    """A value for one struct item that a handler may not expect."""
    if code in "fd":
        if rng.random() < 0.7:
            return rng.choice(_SPECIAL_FLOATS)
        return rng.uniform(-1e4, 1e4) * 10.0 ** rng.randint(-6, 6) if code == "d" else rng.uniform(-1e4, 1e4)
    if code == "s":
        r = rng.random()
        if r < 0.3:
            return bytes(rng.randrange(256) for _ in range(size))  # any bytes, no terminator
        if r < 0.6:
            return bytes(rng.randrange(32, 127) for _ in range(rng.randrange(size + 1)))
        return rng.choice((b"", b"\xff" * size, b"\x00A", "é".encode() * (size // 2)))[:size]
    lo, hi = _INT_RANGES[code]
    return rng.choice((lo, hi, 0, 1, lo + 1, hi - 1, rng.randint(lo, hi), rng.randint(lo, hi)))


@dataclasses.dataclass(frozen=True)
class Template:
    cls: type
    fields: tuple  # in the wire order of its struct's items

    @property
    def msgid(self) -> int:
        return int(self.cls.id)


def templates(target_system: int = 1) -> list[Template]:
    """Well-formed messages a vehicle handles, each a starting point for mutations."""
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    t, c = target_system, 1
    nan = math.nan
    cmd = M.MAVLink_command_long_message
    msgs = [
        mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE),
        *(cmd(t, c, command, 0, *params) for command, params in (
            (M.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_COMPONENT_ARM_DISARM, (0, 0, 0, 0, 0, 0, 0)),  # (not forced: refused in flight)
            (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, 490)),
            (M.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan)),
            (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0, 0, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, 0, 0, 0, 0)),
            (M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_DO_REPOSITION, (-1, 1, 0, nan, 47.3978, 8.5456, 495)),
            (M.MAV_CMD_DO_ORBIT, (5, 1, 0, 0, nan, nan, nan)),
            (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE, 20000, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_DO_SET_HOME, (1, 0, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_INJECT_FAILURE, (M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OK, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_MISSION_START, (0, 0, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_DO_CHANGE_SPEED, (1, 3, -1, 0, 0, 0, 0)),
            (M.MAV_CMD_DO_PAUSE_CONTINUE, (0, 0, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_DO_SET_MISSION_CURRENT, (0, 0, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_PREFLIGHT_CALIBRATION, (0, 0, 0, 0, 0, 0, 0)),
            (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1, 0, 0, 0, 0, 0, 0)),
        )),
        mav.command_int_encode(t, c, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0,
                               nan, 473978000, 85456000, 5.0),
        mav.command_int_encode(t, c, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_ORBIT, 0, 0, 5, 1, 0, 0,
                               0x7FFFFFFF, 0x7FFFFFFF, nan),
        mav.set_position_target_local_ned_encode(0, t, c, M.MAV_FRAME_LOCAL_NED, 0b0000_1101_1111_1000,
                                                 1, 2, -3, 0, 0, 0, 0, 0, 0, 0, 0),
        mav.set_position_target_local_ned_encode(0, t, c, M.MAV_FRAME_BODY_NED, 0b0000_1100_0000_0111,
                                                 0, 0, 0, 1, 0, 0, 0.5, 0, 0, 0.3, 0.1),
        mav.set_position_target_global_int_encode(0, t, c, M.MAV_FRAME_GLOBAL_INT, 0b0000_1101_1111_1000,
                                                  473978000, 85456000, 492, 0, 0, 0, 0, 0, 0, 0, 0),
        mav.set_attitude_target_encode(0, t, c, 0b0000_0111, [1, 0, 0, 0], 0, 0, 0, 0.5),
        mav.param_set_encode(t, c, b"MPC_XY_CRUISE", 4.0, M.MAV_PARAM_TYPE_REAL32),
        mav.param_set_encode(t, c, b"CTL_TYPE", 0.0, M.MAV_PARAM_TYPE_INT32),
        mav.param_set_encode(t, c, b"VEH_MASS", 1.2, M.MAV_PARAM_TYPE_REAL32),
        mav.param_set_encode(t, c, b"SHP_ENABLE", 1.0, M.MAV_PARAM_TYPE_INT32),
        mav.param_set_encode(t, c, b"COM_OF_LOSS_T", 1.0, M.MAV_PARAM_TYPE_REAL32),
        mav.param_set_encode(t, c, b"SR0_POSITION", 2.0, M.MAV_PARAM_TYPE_INT16),
        mav.param_request_read_encode(t, c, b"MPC_XY_CRUISE", -1),
        mav.param_request_read_encode(t, c, b"", 3),
        mav.param_request_list_encode(t, c),
        mav.set_mode_encode(t, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (3 << 24)),
        mav.mission_count_encode(t, c, 3, M.MAV_MISSION_TYPE_MISSION),
        mav.mission_item_int_encode(t, c, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                    0, 0, 0, nan, 473978000, 85456000, 5.0, M.MAV_MISSION_TYPE_MISSION),
        mav.mission_item_int_encode(t, c, 0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, 1,
                                    100, 0, 0, 0, 473978000, 85456000, 0, M.MAV_MISSION_TYPE_FENCE),
        mav.mission_request_list_encode(t, c, M.MAV_MISSION_TYPE_MISSION),
        mav.mission_request_int_encode(t, c, 0, M.MAV_MISSION_TYPE_MISSION),
        mav.mission_clear_all_encode(t, c, M.MAV_MISSION_TYPE_ALL),
        mav.mission_set_current_encode(t, c, 1),
        mav.mission_ack_encode(t, c, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION),
        mav.manual_control_encode(t, 0, 0, 500, 0, 0),
        mav.rc_channels_override_encode(t, c, 1500, 1500, 1500, 1500, 0, 0, 0, 0),
        mav.follow_target_encode(0, 1, 473978000, 85456000, 495, [0, 0, 0], [0, 0, 0], [1, 0, 0, 0],
                                 [0, 0, 0], [0, 0, 0], 0),
        mav.global_position_int_encode(0, 473978000, 85456000, 495000, 7000, 0, 0, 0, 0),
        mav.timesync_encode(0, 12345),
        mav.ping_encode(1, 2, 0, 0),
        mav.request_data_stream_encode(t, c, M.MAV_DATA_STREAM_POSITION, 5, 1),
        mav.file_transfer_protocol_encode(0, t, c, [0, 0, 0, 4, 0, 0, 0, 0, 0, 0, 0, 0, *b"@PARAM/param.pck",
                                                    *([0] * (251 - 28))]),
    ]
    out = []
    for msg in msgs:
        cls = type(msg)
        fields = cls.unpacker.unpack(_payload(msg, mav))
        out.append(Template(cls, tuple(fields)))
    return out


def _payload(msg, mav) -> bytes:
    """``msg``'s full payload (not truncated), packed by pymavlink."""
    packet = msg.pack(mav)
    n = packet[1]
    payload = packet[10 : 10 + n]
    return payload + b"\0" * (type(msg).unpacker.size - len(payload))


#: the kinds of fuzz packet and their weights (signing ones only when the fuzzer has a key)
KINDS = {
    "mutated": 30,  # a template with hostile field values (NaN, inf, extremes, bad strings), valid CRC
    "random_payload": 20,  # a known id, random payload of random length, valid CRC
    "bad_crc": 8,  # a valid packet, its CRC changed
    "truncated": 8,  # a valid packet cut short
    "bitflip": 8,  # a valid packet with bits flipped anywhere
    "random_bytes": 8,  # anything (sometimes starting with a magic byte)
    "unknown_id": 4,  # valid framing and CRC, an id the dialect does not know
    "v1": 4,  # MAVLink 1 framing, a known id, random payload
    "several": 5,  # two to five of the above in one datagram
    "bad_signature": 10,  # signing on: signed with another key, or a random signature
    "signed": 10,  # signing on: a mutated template signed with the right key
}
SIGNING_KINDS = ("bad_signature", "signed")
#: the signing link id of the fuzzer's signed packets: a stream of its own (the ground station
#: signs on link id 0, and a stream's timestamps must grow)
FUZZ_LINK_ID = 7


class Fuzzer:
    """Random and mutated MAVLink packets, reproducible from ``seed``."""

    def __init__(self, seed: int = 0, target_system: int = 1, key: bytes | None = None) -> None:
        self.rng = random.Random(seed)
        self.key = key
        self.templates = templates(target_system)
        self.known = sorted(M.mavlink_map)
        self.kinds = [k for k in KINDS if key is not None or k not in SIGNING_KINDS]
        self.weights = [KINDS[k] for k in self.kinds]
        self.seq = 0
        # signing timestamps: now, in 10 us units since 2015-01-01, moving on per packet
        self._timestamp = int((time.time() - 1420070400) * 100_000)
        self.counts: Counter[str] = Counter()

    def packet(self) -> tuple[str, bytes]:
        kind = self.rng.choices(self.kinds, self.weights)[0]
        self.counts[kind] += 1
        return kind, self._make(kind)

    def _make(self, kind: str) -> bytes:
        rng = self.rng
        self.seq += 1
        if kind == "mutated":
            return self._mutated()
        if kind == "random_payload":
            msgid = rng.choice(self.known)
            size = M.mavlink_map[msgid].unpacker.size
            n = min(255, rng.randint(1, size + (8 if rng.random() < 0.1 else 0)))
            return frame_v2(msgid, bytes(rng.randrange(256) for _ in range(n)), self.seq,
                            *self._source())
        if kind == "bad_crc":
            b = bytearray(self._mutated())
            b[-1 - rng.randrange(2)] ^= 1 + rng.randrange(255)
            return bytes(b)
        if kind == "truncated":
            p = self._mutated()
            return p[: rng.randrange(1, len(p))]
        if kind == "bitflip":
            b = bytearray(self._mutated())
            for _ in range(rng.randint(1, 4)):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            return bytes(b)
        if kind == "random_bytes":
            head = rng.choice((b"", b"\xfd", b"\xfe", b"\xfd\xff", b"\xfd\x00\x01"))
            return head + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280)))
        if kind == "unknown_id":
            msgid = rng.randrange(1 << 24)
            while msgid in M.mavlink_map:
                msgid = rng.randrange(1 << 24)
            return frame_v2(msgid, bytes(rng.randrange(256) for _ in range(rng.randint(1, 60))), self.seq,
                            crc_extra=rng.randrange(256))
        if kind == "v1":
            msgid = rng.choice([i for i in self.known if i < 256])
            n = rng.randint(1, M.mavlink_map[msgid].unpacker.size)
            return frame_v1(msgid, bytes(rng.randrange(256) for _ in range(n)), self.seq)
        if kind == "several":
            parts = [k for k in self.kinds if k != "several"]
            return b"".join(self._make(rng.choice(parts)) for _ in range(rng.randint(2, 5)))
        if kind == "bad_signature":
            assert self.key is not None
            t = self.rng.choice(self.templates)
            wrong = bytes(rng.randrange(256) for _ in range(32))
            packet = frame_v2(t.msgid, t.cls.unpacker.pack(*t.fields), self.seq,
                              sign=(wrong, FUZZ_LINK_ID, self._next_timestamp()))
            if rng.random() < 0.5:  # the right key, a signature corrupted
                packet = frame_v2(t.msgid, t.cls.unpacker.pack(*t.fields), self.seq,
                                  sign=(self.key, FUZZ_LINK_ID, self._next_timestamp()))
                b = bytearray(packet)
                b[-1 - rng.randrange(6)] ^= 0xFF
                packet = bytes(b)
            return packet
        if kind == "signed":
            return self._mutated(sign=True)
        raise ValueError(kind)

    def _source(self) -> tuple[int, int]:
        if self.rng.random() < 0.9:
            return 255, 190
        return self.rng.randrange(256), self.rng.randrange(256)

    def _next_timestamp(self) -> int:
        self._timestamp += 1
        return self._timestamp

    def _mutated(self, sign: bool = False) -> bytes:
        rng = self.rng
        t = rng.choice(self.templates)
        fields = list(t.fields)
        items = _items(t.cls.unpacker.format)
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(items))
            code, size = items[i]
            fields[i] = hostile(rng, code, size)
        try:
            payload = t.cls.unpacker.pack(*fields)
        except (struct.error, OverflowError):  # a float too large for a float32: infinity instead
            payload = t.cls.unpacker.pack(*(math.copysign(math.inf, v) if isinstance(v, float)
                                            and abs(v) > _F32_MAX and math.isfinite(v) else v for v in fields))
        signing = (self.key, FUZZ_LINK_ID, self._next_timestamp()) if sign and self.key is not None else None
        return frame_v2(t.msgid, payload, self.seq, *self._source(), sign=signing)


# ------------------------------------------------------------------------------ in-process fuzzing


@dataclasses.dataclass(frozen=True)
class Crash:
    """An exception out of the vehicle's step: what, where, and the datagrams it had just read."""

    error: str
    traceback: str
    datagrams: tuple[bytes, ...]

    @property
    def where(self) -> str:
        """The innermost frame in this project's code but the packer's (fcu/mavlink/wire.py):
        ``fcu/mavlink/telemetry.py:172 (global_position_int)``."""
        frames = [f for f in re.findall(r'File "[^"]*?((?:fcu|sim|groundstation)/[^"]+)", line (\d+), in (\w+)',
                                        self.traceback) if f[0] != "fcu/mavlink/wire.py"]
        return f"{frames[-1][0]}:{frames[-1][1]} ({frames[-1][2]})" if frames else "?"


class FuzzRig:
    """A flying vehicle in lock-step in this process, fed fuzz over real UDP sockets.

    ``feed(packets)`` sends the datagrams from their own socket to the vehicle's link and flies
    1 ms after every ``per_tick`` of them (its link reads ``per_tick`` per poll at most, so
    every one is read); after every step the plant's state and the controller's wrench and
    rotor speeds (what goes into and comes out of the mixer) must be finite."""

    def __init__(self, key: bytes | None = None, per_tick: int = 16) -> None:
        import numpy as np

        from fcu.control.controller import CS
        from fcu.mavlink import signing
        from tests.lockstep import Rig

        self.np = np
        self.rig = Rig()
        if key is not None:
            signing.enable(self.rig.link, key, 0)
        self.key = key
        self.per_tick = per_tick
        self.rig.link.read_budget = max(self.rig.link.read_budget, per_tick)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr = ("127.0.0.1", self.rig.link.local_port)
        self._mixer = [int(CS.U1), int(CS.U_PHI), int(CS.U_THETA), int(CS.U_PSI),
                       int(CS.W1), int(CS.W2), int(CS.W3), int(CS.W4)]
        self.nonfinite_steps = 0
        self.ticks = 0  # fuzzed milliseconds
        self.airborne_ticks = 0  # of them armed and off the ground
        self.errors: list[Crash] = []
        self.packets = 0

    @property
    def vehicle(self):
        return self.rig.vehicle

    def finite(self) -> bool:
        v = self.rig.vehicle
        return bool(self.np.isfinite(v.x).all() and self.np.isfinite(v.cs[self._mixer]).all())

    def take_off(self) -> None:
        if self.key is None:
            self.rig.take_off()
            return
        # signing on: the ground station signs too
        mav = self.rig.gcs.mav
        mav.signing.secret_key = self.key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        self.rig.take_off()

    def feed(self, packets) -> None:
        batch: list[bytes] = []
        for data in packets:
            try:
                self.sock.sendto(data, self.addr)
            except (BlockingIOError, ConnectionRefusedError):
                pass
            batch.append(data)
            self.packets += 1
            if len(batch) == self.per_tick:
                self._tick(batch)
                batch = []
        self._tick(batch)

    def _tick(self, batch: list[bytes]) -> None:
        """Fly 1 ms (the link reads what was sent); a crash is kept, with its traceback and the
        datagrams read in that step, and flying goes on."""
        try:
            self.rig.server.step(0.001)
        except Exception as exc:
            self.errors.append(Crash(f"{type(exc).__name__}: {exc}", traceback.format_exc(), tuple(batch)))
        self._drain()
        self.ticks += 1
        v = self.rig.vehicle
        if v.armed and not v.on_ground:
            self.airborne_ticks += 1
        if not self.finite():
            self.nonfinite_steps += 1

    def _drain(self) -> None:
        for s in (self.rig.gcs.sock, self.sock):
            while True:
                try:
                    s.recv(65535)
                except (BlockingIOError, ConnectionRefusedError):
                    break
                except OSError:
                    break

    def close(self) -> None:
        self.sock.close()
        self.rig.close()


def _main(argv: list[str]) -> int:
    if len(argv) >= 5 and argv[0] == "flood":
        host, port, rate, seconds = argv[1], int(argv[2]), float(argv[3]), float(argv[4])
        seed = int(argv[5]) if len(argv) > 5 else 1
        burst_first = int(argv[6]) if len(argv) > 6 else 0
        print(json.dumps(flood(host, port, rate, seconds, seed, burst_first)), flush=True)
        return 0
    print("usage: python -m tests.faults flood HOST PORT RATE SECONDS [SEED [BURST]]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
