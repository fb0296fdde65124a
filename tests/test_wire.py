"""The streams' encoder (fcu.mavlink.wire) makes pymavlink's bytes: every message of the
dialects the emulator speaks, random fields (some zero, so that MAVLink 2 truncation cuts
the payload), unsigned and signed, the codec's sequence number and signing timestamp
advanced as pymavlink's own send advances them."""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from fcu.mavlink import wire
from fcu.mavlink.telemetry import BUILDER_IDS

_INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
               "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
               "uint64_t": (0, 2**64 - 1)}
_CLASSES = sorted({m for m in apm.mavlink_map.values()}, key=lambda c: c.id)


def _value(rng: random.Random, kind: str, zero: bool):
    if kind in ("float", "double"):
        return 0.0 if zero else rng.choice([rng.uniform(-1e4, 1e4), 0.25, -3.5, 1.0e-30])
    low, high = _INT_RANGES[kind]
    return 0 if zero else rng.randint(low, high)


def _fields(cls, rng: random.Random, zero_share: float) -> list:
    """Random constructor arguments for ``cls``: char arrays as bytes, other arrays as lists."""
    out = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes):
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        zero = rng.random() < zero_share
        if kind == "char":
            size = n or 1
            text = bytes(rng.randint(32, 126) for _ in range(rng.randint(0, size)))
            out.append(b"" if zero else text)
        elif n:
            out.append([_value(rng, kind, zero or rng.random() < zero_share) for _ in range(n)])
        else:
            out.append(_value(rng, kind, zero))
    return out


class _Sink:
    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write(self, data) -> None:
        self.packets.append(bytes(data))


def _codec(sign: bool, seq: int):
    sink = _Sink()
    codec = apm.MAVLink(sink, srcSystem=7, srcComponent=1)
    codec.seq = seq
    if sign:
        codec.signing.secret_key = bytes(range(32))
        codec.signing.link_id = 3
        codec.signing.timestamp = 123_456_789_000
        codec.signing.sign_outgoing = True
    return codec, sink


def test_every_stream_of_the_emulator_is_among_the_classes_compared():
    ids = {c.id for c in _CLASSES}
    assert set(BUILDER_IDS) <= ids and len(_CLASSES) > 200


@pytest.mark.parametrize("sign", [False, True], ids=["unsigned", "signed"])
def test_every_message_frames_to_pymavlinks_bytes(sign):
    rng = random.Random(11)
    compared = 0
    for cls in _CLASSES:
        kind = wire.Kind(cls)
        for zero_share in (0.0, 0.5, 1.0):
            fields = _fields(cls, rng, zero_share)
            ours, ours_sink = _codec(sign, seq=rng.randint(0, 255))
            theirs, theirs_sink = _codec(sign, seq=ours.seq)
            packed = kind(*fields)
            for _ in range(2):  # twice: the sequence number (and the signing timestamp) moves on
                theirs.send(cls(*fields))
                wire.send(ours, packed)
            assert ours_sink.packets == theirs_sink.packets, (cls.msgname, zero_share)
            assert packed.get_msgbuf() == ours_sink.packets[-1]
            assert (ours.seq, ours.total_packets_sent, ours.total_bytes_sent) == (
                theirs.seq, theirs.total_packets_sent, theirs.total_bytes_sent)
            assert ours.signing.timestamp == theirs.signing.timestamp
            compared += 1
    assert compared == 3 * len(_CLASSES)


def _decoded(msg) -> tuple:
    """What a decoded message carries: its class, every attribute (NaN compared as its repr; the
    header as its fields), and what its accessors give."""
    attrs = {k: (sorted(vars(v).items()) if k == "_header" else repr(v)) for k, v in vars(msg).items()}
    return (type(msg), sorted(attrs.items()), msg.get_type(), bytes(msg.get_msgbuf()), bytes(msg.get_payload()),
            msg.get_crc(), msg.get_signed(), msg.get_srcSystem(), msg.get_seq())


def test_every_message_parses_to_what_pymavlinks_parser_gives():
    """wire.parse against codec.parse_buffer, datagrams of one to four packets of every message type."""
    rng = random.Random(5)
    sender, sink = _codec(False, 0)
    for cls in _CLASSES:
        for zero_share in (0.0, 0.5, 1.0):
            sender.send(cls(*_fields(cls, rng, zero_share)))
    packets = sink.packets
    compared = 0
    while packets:
        k = rng.randint(1, 4)
        datagram, packets = b"".join(packets[:k]), packets[k:]
        ours, theirs = apm.MAVLink(None), apm.MAVLink(None)
        got = wire.parse(ours, datagram)
        expected = theirs.parse_buffer(datagram)
        assert got is not None and [_decoded(m) for m in got] == [_decoded(m) for m in expected]
        assert (ours.total_bytes_received, ours.total_packets_received) == (
            theirs.total_bytes_received, theirs.total_packets_received)
        # undecoded: what a frame reads from the bytes is what the decoded message says
        scanner = apm.MAVLink(None)
        frames = wire.scan(scanner, datagram)
        assert frames is not None and (scanner.total_bytes_received, scanner.total_packets_received) == (
            theirs.total_bytes_received, theirs.total_packets_received)
        for frame, msg in zip(frames, expected, strict=True):
            assert (frame.name, frame.src_system, frame.src_component, frame.time_boot_ms) == (
                msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(), getattr(msg, "time_boot_ms", None))
            assert _decoded(frame.message()) == _decoded(msg)
        compared += len(got)
    assert compared == 3 * len(_CLASSES)


def _read(msg, names) -> tuple:
    """What a receiver reads of a message or light record: every field (NaN as its repr), the
    packet's bytes and the accessors."""
    return (tuple(repr(getattr(msg, name)) for name in names), msg.get_type(), bytes(msg.get_msgbuf()),
            msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq(), msg.get_msgId())


#: the message types with a text field
_TEXTS = frozenset(cls.msgname for cls in _CLASSES if "char" in cls.fieldtypes)


def test_a_light_record_reads_as_pymavlinks_message():
    """wire.parse with light types: those come as light records whose fields and accessors read
    as pymavlink's parsed message reads (every message type, truncated payloads, and the
    setpoints with NaN and infinite fields); the others as pymavlink's messages."""
    rng = random.Random(11)
    sender, sink = _codec(False, 250)
    setpoints = [apm.MAVLink_set_position_target_local_ned_message, apm.MAVLink_set_position_target_global_int_message]
    for cls in _CLASSES:
        for zero_share in (0.0, 0.5, 1.0):
            sender.send(cls(*_fields(cls, rng, zero_share)))
    for cls in setpoints:
        for odd in (math.nan, math.inf, -math.inf):
            fields = _fields(cls, rng, 0.0)
            fields[cls.fieldnames.index("vx")] = odd
            sender.send(cls(*fields))
    light = frozenset(cls.msgname for cls in _CLASSES[::2]) | {cls.msgname for cls in setpoints}
    packets = sink.packets
    seen = set()
    while packets:
        k = rng.randint(1, 3)
        datagram, packets = b"".join(packets[:k]), packets[k:]
        ours, theirs = apm.MAVLink(None), apm.MAVLink(None)
        got = wire.parse(ours, datagram, light)
        expected = theirs.parse_buffer(datagram)
        assert got is not None and len(got) == len(expected)
        for record, msg in zip(got, expected, strict=True):
            if msg.get_type() in light - _TEXTS:  # (a text comes decoded by pymavlink's constructor)
                assert not isinstance(record, apm.MAVLink_message)
                assert _read(record, msg.fieldnames) == _read(msg, msg.fieldnames)
                seen.add(msg.get_type())
            else:
                assert isinstance(record, apm.MAVLink_message) and _decoded(record) == _decoded(msg)
        assert (ours.total_bytes_received, ours.total_packets_received) == (
            theirs.total_bytes_received, theirs.total_packets_received)
    assert seen == light - _TEXTS


def test_parse_leaves_to_pymavlink_what_it_does_not_take():
    """Anything but whole unsigned MAVLink 2 packets with good CRCs of known types: None, and the
    codec untouched (pymavlink's parser then reads it and counts what is bad)."""
    sender, sink = _codec(False, 0)
    sender.send(apm.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    good = sink.packets[0]
    signed_sender, signed_sink = _codec(True, 0)
    signed_sender.send(apm.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    unknown = bytearray(good)
    unknown[7:10] = (0xFFFFFE).to_bytes(3, "little")
    cases = {"truncated": good[:-1], "bad CRC": bad_crc, "signed": signed_sink.packets[0],
             "MAVLink 1's marker": b"\xfe" + good[1:], "junk after a packet": good + b"\x01\x02",
             "unknown id": bytes(unknown), "a marker alone": b"\xfd"}
    for what, datagram in cases.items():
        codec = apm.MAVLink(None)
        assert wire.parse(codec, datagram) is None and wire.scan(codec, datagram) is None, what
        assert codec.total_bytes_received == 0 and codec.total_packets_received == 0, what
    checking = apm.MAVLink(None)
    checking.signing.secret_key = bytes(32)  # a codec that checks signatures: pymavlink's
    assert wire.parse(checking, good) is None
    assert [m.get_type() for m in wire.parse(apm.MAVLink(None), good + good)] == ["HEARTBEAT", "HEARTBEAT"]


def test_a_packed_message_decodes_to_its_fields():
    codec, _ = _codec(False, 0)
    att = wire.Kind(apm.MAVLink_attitude_message)(1234, 0.5, -0.25, 3.0, 0.0, 0.0, 0.125)
    msg = att.message(codec)
    assert msg.get_type() == "ATTITUDE" and msg.time_boot_ms == 1234 and msg.pitch == -0.25 and msg.yawspeed == 0.125
    status = wire.Kind(apm.MAVLink_sys_status_message)(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16)
    decoded = status.message(codec)  # wire order differs from the constructor's (battery_remaining)
    assert [getattr(decoded, n) for n in apm.MAVLink_sys_status_message.fieldnames] == list(range(1, 17))


def _datagrams(sock) -> list[bytes]:
    import time

    out: list[bytes] = []
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        try:
            out.append(sock.recv(65535))
        except BlockingIOError:
            if out:
                time.sleep(0.02)
                try:
                    out.append(sock.recv(65535))
                except BlockingIOError:
                    return out
            time.sleep(0.005)
    return out


def test_held_packets_leave_packed_into_datagrams_of_whole_packets():
    """A link held over a slot sends its packets together: whole packets, in order, at most
    DATAGRAM_PACK_BYTES a datagram; unheld, each packet is a datagram of its own."""
    import socket

    from fcu.mavlink.links import DATAGRAM_PACK_BYTES, UdpOutLink

    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.setblocking(False)
    link = UdpOutLink("127.0.0.1", ground.getsockname()[1], 1, 1)
    try:
        kinds = wire.KINDS
        packets = [kinds.ATTITUDE(i, 0.5, -0.25, 1.0, 0.1, 0.2, 0.3) for i in range(1, 61)]
        link.hold()
        for p in packets:
            link.send(p)
        link.send(apm.MAVLink_statustext_message(4, b"a pymavlink message among them", 0, 0))
        assert _datagrams(ground) == []  # nothing before the flush
        link.flush()
        grams = _datagrams(ground)
        assert len(grams) > 1 and all(len(g) <= DATAGRAM_PACK_BYTES for g in grams)
        codec = apm.MAVLink(None)
        msgs = [m for g in grams for m in codec.parse_buffer(g) or []]
        assert [m.get_type() for m in msgs] == ["ATTITUDE"] * 60 + ["STATUSTEXT"]
        assert [m.time_boot_ms for m in msgs[:60]] == list(range(1, 61))
        assert [m.get_seq() for m in msgs] == list(range(61))
        assert link.stats.sent == 61
        for p in packets[:3]:  # not held: a datagram each
            link.send(p)
        assert len(_datagrams(ground)) == 3
    finally:
        link.close()
        ground.close()


def test_a_lockstep_step_leaves_in_as_few_datagrams_as_it_fits():
    """A lock-step step's packets leave together at its end, packed up to DATAGRAM_PACK_BYTES
    a datagram; on the wall clock each 10 ms slot's leave at the slot's end."""
    import socket

    from fcu.mavlink.links import DATAGRAM_PACK_BYTES, UdpOutLink
    from fcu.mavlink.server import MavlinkServer
    from fcu.mavlink.telemetry import RATES_ONBOARD
    from fcu.vehicle.simvehicle import SimVehicle

    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.setblocking(False)
    server = MavlinkServer(SimVehicle(), [(UdpOutLink("127.0.0.1", ground.getsockname()[1], 1, 1),
                                           dict(RATES_ONBOARD))], system_id=1)
    try:
        codec = apm.MAVLink(None)
        server.step(0.2)
        grams = _datagrams(ground)
        per_gram = [len(codec.parse_buffer(g) or []) for g in grams]
        assert sum(per_gram) == server.links[0].stats.sent > 50
        assert 2 <= len(grams) < 10  # (one per slot before: 20)
        assert all(len(g) <= DATAGRAM_PACK_BYTES for g in grams)
        # full but the last: another packet (at most MAVLink 2's 280 bytes) would not have fitted
        assert all(len(g) > DATAGRAM_PACK_BYTES - 280 for g in grams[:-1])
        sent = server.links[0].stats.sent
        for _ in range(20):  # the wall-clock loop's way: a slot at a time, each slot's together
            server._fly(10)
        grams = _datagrams(ground)
        assert len(grams) == 20
        assert sum(len(codec.parse_buffer(g) or []) for g in grams) == server.links[0].stats.sent - sent
    finally:
        server.close()
        ground.close()


def test_the_crc_without_fastcrc_is_the_same():
    from pymavlink.generator.mavcrc import mcrf4xx

    rng = random.Random(3)
    for _ in range(50):
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 80)))
        start = rng.randrange(0x10000)
        assert wire._crc_in_python(data, start) == wire._crc_on(data, start)
        if mcrf4xx is not None:
            assert wire._crc_on(data, start) == mcrf4xx(data, start)


def test_a_slots_streams_sharing_their_work_give_the_bytes_each_gives_alone():
    """The builders of one slot share the compiled state streams' payloads, the estimate and
    its place on the globe (``Context.shared``): every stream built after the others in a
    shared slot packs the payload it packs built alone, in flight and with a wrong GPS fix
    injected."""
    from fcu.mavlink import telemetry
    from groundstation.sitl import Sitl

    def payload(msg) -> bytes | None:
        if msg is None:
            return None
        return msg.payload if isinstance(msg, wire.Packed) else bytes(msg.pack(apm.MAVLink(None)))[10:-2]

    with Sitl() as sitl:
        client = sitl.client
        client.arm()
        client.takeoff(3.0)
        client.advance(4.0)
        ctx = sitl.server.ctx
        for wrong_gps in (False, True):
            if wrong_gps:
                sitl.inject("gps", "wrong")
                client.advance(0.5)
            alone = {name: payload(build(ctx)) for name, build in telemetry.BUILDERS.items()}
            assert alone["GPS_RAW_INT"] and alone["HIGHRES_IMU"]
            ctx.shared = {}
            try:
                for name, build in [*telemetry.BUILDERS.items()][::-1]:  # (the other order too)
                    assert payload(build(ctx)) == alone[name], (name, wrong_gps)
                assert {"state_payloads", "estimate", "estimated_lla", "estimated_velocity_ned"} <= set(ctx.shared)
            finally:
                ctx.shared = None
