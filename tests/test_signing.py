"""MAVLink 2 signing on a vehicle link, over real UDP sockets on 127.0.0.1 with real pymavlink
codecs at both ends (the client side uses pymavlink's signing alone, not fcu's)."""

from __future__ import annotations

import hashlib
import itertools
import select
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as M

from fcu.mavlink import signing
from fcu.mavlink.links import UdpInLink
from sim.errors import ConfigError

KEY = hashlib.sha256(b"correct horse battery staple").digest()
OTHER_KEY = hashlib.sha256(b"not the key").digest()
VEHICLE_LINK_ID = 3
EPOCH_2015 = 1420070400  # 2015-01-01T00:00:00Z


def now_ts() -> int:
    """The signing timestamp of now, computed independently of fcu: 10 us units since 2015."""
    return int((time.time() - EPOCH_2015) * 100_000)


class _Capture:
    def __init__(self, sock: socket.socket, dest: tuple[str, int]) -> None:
        self.sock, self.dest, self.packets = sock, dest, []

    def write(self, data: bytes) -> None:
        self.packets.append(bytes(data))
        self.sock.sendto(bytes(data), self.dest)


class Client:
    """A ground station: a UDP socket and pymavlink codecs sending from it."""

    def __init__(self, vehicle_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", vehicle_port)

    def codec(self, key: bytes | None, link_id: int = 0, timestamp: int | None = None,
              system_id: int = 255, component_id: int = 190) -> M.MAVLink:
        c = M.MAVLink(_Capture(self.sock, self.dest), srcSystem=system_id, srcComponent=component_id)
        c.robust_parsing = True
        if key is not None:
            c.signing.secret_key = key
            c.signing.sign_outgoing = True
            c.signing.link_id = link_id
            c.signing.timestamp = now_ts() if timestamp is None else timestamp
        return c

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def datagrams(self, n: int, timeout_s: float = 2.0) -> list[bytes]:
        out: list[bytes] = []
        end = time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < end:
            if select.select([self.sock], [], [], max(0.0, end - time.monotonic()))[0]:
                out.append(self.sock.recv(65535))
        return out

    def close(self) -> None:
        self.sock.close()


def arm_command(param1: float = 1.0) -> M.MAVLink_command_long_message:
    return M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, param1, 0, 0, 0, 0, 0, 0)


def marker(n: int = 7) -> M.MAVLink_ping_message:
    return M.MAVLink_ping_message(123456, n, 1, 1)


def receive_until(link, done, timeout_s: float = 2.0) -> list[M.MAVLink_message]:
    got: list[M.MAVLink_message] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        select.select([link.fileno()], [], [], 0.05)
        got += link.receive()
        if done(got):
            return got
    raise AssertionError(f"timed out; got {[m.get_type() for m in got]}")


def until_ping(got) -> bool:
    return any(m.get_type() == "PING" for m in got)


@pytest.fixture
def vehicle():
    link = UdpInLink("127.0.0.1", 0, 1, 1)
    signing.enable(link, KEY, VEHICLE_LINK_ID)
    yield link
    link.close()


@pytest.fixture
def client(vehicle):
    c = Client(vehicle.local_port)
    yield c
    c.close()


def types(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


# -- receiving ------------------------------------------------------------------------------------
def test_signed_command_long_is_received(vehicle, client):
    client.codec(KEY).send(arm_command())
    got = receive_until(vehicle, lambda g: len(g) >= 1)
    assert types(got) == ["COMMAND_LONG"]
    msg = got[0]
    assert (msg.command, msg.param1, msg.target_system) == (M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 1)
    assert msg._signed and msg.get_srcSystem() == 255
    assert vehicle.stats.bad == 0 and vehicle.stats.received == 1
    assert vehicle.codec.signing.goodsig_count == 1


def test_unsigned_is_dropped_mavlink2_and_mavlink1(vehicle, client):
    plain = client.codec(None)
    plain.send(arm_command())
    plain.send(arm_command(), force_mavlink1=True)
    client.codec(KEY).send(marker())
    got = receive_until(vehicle, until_ping)
    assert types(got) == ["PING"]
    assert vehicle.stats.bad == 2
    assert vehicle.codec.signing.reject_count == 2


def test_wrong_key_is_dropped(vehicle, client):
    client.codec(OTHER_KEY).send(arm_command())
    client.codec(KEY).send(marker())
    got = receive_until(vehicle, until_ping)
    assert types(got) == ["PING"]
    assert vehicle.stats.bad == 1
    assert vehicle.codec.signing.mismatch_count == 1 and vehicle.codec.signing.replay_count == 0


def test_replayed_packet_is_received_once(vehicle, client):
    good = client.codec(KEY)
    good.send(arm_command())
    packet = good.file.packets[-1]
    client.raw(packet)  # the very same bytes again
    good.send(marker())
    got = receive_until(vehicle, until_ping)
    assert types(got) == ["COMMAND_LONG", "PING"]
    assert vehicle.stats.bad == 1
    assert vehicle.codec.signing.replay_count == 1 and vehicle.codec.signing.mismatch_count == 0


def test_older_timestamp_on_a_stream_is_dropped_other_streams_unaffected(vehicle, client):
    base = now_ts()
    good = client.codec(KEY, timestamp=base + 1000)
    good.send(arm_command(1.0))  # the stream (link 0, 255, 190) is now at base + 1000
    good.signing.timestamp = base + 500  # older, with a valid signature
    good.send(arm_command(0.0))
    other_stream = client.codec(KEY, link_id=1, timestamp=base + 500)  # same time, another stream: fine
    other_stream.send(arm_command(2.0))
    good.signing.timestamp = base + 2000
    good.send(marker())
    got = receive_until(vehicle, until_ping)
    assert types(got) == ["COMMAND_LONG", "COMMAND_LONG", "PING"]
    assert [m.param1 for m in got[:2]] == [1.0, 2.0]
    assert vehicle.codec.signing.replay_count == 1 and vehicle.stats.bad == 1


def test_new_stream_starting_more_than_a_minute_ago_is_dropped(vehicle, client):
    client.codec(KEY, timestamp=now_ts() - 120 * 100_000).send(arm_command())
    client.codec(KEY, link_id=1).send(marker())
    got = receive_until(vehicle, until_ping)
    assert types(got) == ["PING"]
    assert vehicle.codec.signing.replay_count == 1


def test_forged_future_timestamp_does_not_lock_out_the_genuine_stream(vehicle, client):
    """pymavlink's own check stores a stream's timestamp before checking the signature; the
    check installed by enable() does not, so a forgery cannot make later genuine messages stale."""
    good = client.codec(KEY)
    good.send(marker(1))
    receive_until(vehicle, until_ping)
    ts_before = vehicle.codec.signing.timestamp
    day = 86400 * 100_000
    client.codec(OTHER_KEY, timestamp=now_ts() + day).send(arm_command())  # same link id, system, component
    good.send(arm_command())
    got = receive_until(vehicle, lambda g: len(g) >= 1)
    assert types(got) == ["COMMAND_LONG"]
    assert vehicle.codec.signing.mismatch_count == 1
    assert vehicle.codec.signing.timestamp < ts_before + day // 2


def test_allow_unsigned_lets_only_the_listed_ids_through(client):
    link = UdpInLink("127.0.0.1", 0, 1, 1)
    try:
        signing.enable(link, KEY, 0, allow_unsigned={M.MAVLINK_MSG_ID_RADIO_STATUS})
        c = Client(link.local_port)
        plain = c.codec(None)
        plain.send(arm_command())
        plain.send(M.MAVLink_radio_status_message(200, 180, 50, 90, 85, 0, 0))
        c.codec(KEY).send(marker())
        got = receive_until(link, until_ping)
        assert types(got) == ["RADIO_STATUS", "PING"]
        assert link.codec.signing.unsigned_count == 1 and link.stats.bad == 1
        c.close()
    finally:
        link.close()


def test_disable_accepts_unsigned_again(vehicle, client):
    signing.disable(vehicle)
    assert not signing.is_enabled(vehicle)
    client.codec(None).send(arm_command())
    assert types(receive_until(vehicle, lambda g: len(g) >= 1)) == ["COMMAND_LONG"]


# -- sending --------------------------------------------------------------------------------------
def outgoing_messages() -> list[M.MAVLink_message]:
    return [
        M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_STANDBY, 3),
        M.MAVLink_command_ack_message(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190),
        M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"signed hello", 0, 0),
        M.MAVLink_attitude_message(1234, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03),
    ] * 5


def test_everything_the_vehicle_sends_verifies_with_the_key_and_fails_with_another(vehicle, client):
    client.codec(KEY).send(marker())  # the udpin link learns its peer
    receive_until(vehicle, until_ping)
    sent = outgoing_messages()
    t0 = now_ts()
    for msg in sent:
        vehicle.send(msg)
    packets = client.datagrams(len(sent))
    assert len(packets) == len(sent)

    def verifier(key):
        c = M.MAVLink(None)
        c.robust_parsing = True
        if key is not None:
            c.signing.secret_key = key
        return c

    right, wrong, keyless = verifier(KEY), verifier(OTHER_KEY), verifier(None)
    for packet, msg in zip(packets, sent):
        assert packet[0] == M.PROTOCOL_MARKER_V2 and packet[2] & M.MAVLINK_IFLAG_SIGNED
        assert packet[-13] == VEHICLE_LINK_ID
        (ok,) = right.parse_buffer(packet)
        assert ok.get_type() == msg.get_type() and ok._signed and ok._link_id == VEHICLE_LINK_ID
        (bad,) = wrong.parse_buffer(packet)
        assert bad.get_type() == "BAD_DATA" and "signature" in bad.reason
        (unchecked,) = keyless.parse_buffer(packet)
        assert unchecked.get_type() == msg.get_type() and not unchecked._signed
    assert right.signing.goodsig_count == len(sent) and right.signing.badsig_count == 0
    stamps = [int.from_bytes(p[-12:-6], "little") for p in packets]
    assert all(b > a for a, b in itertools.pairwise(stamps))  # strictly increasing
    assert abs(stamps[0] - t0) < 2 * 100_000  # from the wall clock, within 2 s


def test_outgoing_timestamp_follows_the_wall_clock_and_never_goes_back():
    clock = [EPOCH_2015 + 1000.0]
    sig = signing.Signing(KEY, 0, clock=lambda: clock[0])
    assert sig.timestamp == 1000 * 100_000
    clock[0] += 1.0
    assert sig.timestamp == 1001 * 100_000  # advances with the clock
    first = sig.timestamp
    sig.timestamp += 1  # what pymavlink does per packet sent
    clock[0] -= 100.0  # the clock steps back
    assert sig.timestamp == first + 1
    sig.timestamp = first + 10**9  # an accepted peer far ahead
    assert sig.timestamp == first + 10**9
    assert signing.wall_timestamp(EPOCH_2015 + 1.5) == 150_000


def test_a_peer_ahead_moves_the_vehicle_timestamp_forward(vehicle, client):
    ahead = now_ts() + 3600 * 100_000
    client.codec(KEY, timestamp=ahead).send(marker())
    receive_until(vehicle, until_ping)
    assert vehicle.codec.signing.timestamp >= ahead
    vehicle.send(marker(2))
    (packet,) = client.datagrams(1)
    assert int.from_bytes(packet[-12:-6], "little") >= ahead


# -- keys -------------------------------------------------------------------------------------------
def test_load_key_passphrase_as_mavproxy_hashes_it():
    assert signing.load_key("correct horse battery staple") == KEY
    assert signing.load_key("abc") == hashlib.sha256(b"abc").digest()  # short hex-looking: a passphrase


def test_load_key_hex_and_key_files(tmp_path):
    hexkey = KEY.hex()
    assert signing.load_key(hexkey) == KEY
    assert signing.load_key(hexkey.upper()) == KEY
    assert signing.load_key("0x" + hexkey) == KEY
    f = tmp_path / "vehicle.key"
    f.write_text(hexkey + "\n")
    assert signing.load_key(str(f)) == KEY
    assert signing.load_key(f) == KEY
    f.write_text("correct horse battery staple\n")
    assert signing.load_key(str(f)) == KEY
    f.write_text("a/pass/phrase/with/slashes")
    assert signing.load_key(str(f)) == hashlib.sha256(b"a/pass/phrase/with/slashes").digest()


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ("", "empty"),
        ("   \n", "empty"),
        ("one\ntwo\n", "more than one line"),
        (b"\xff\xfe\x00binary", "not text"),
        ("ab" * 31, "62 hex digits"),
        ("00" * 32, "all-zero"),
    ],
)
def test_load_key_bad_files_are_named(tmp_path, content, problem):
    f = tmp_path / "bad.key"
    if isinstance(content, bytes):
        f.write_bytes(content)
    else:
        f.write_text(content)
    with pytest.raises(ConfigError, match=problem) as info:
        signing.load_key(str(f))
    assert "bad.key" in str(info.value)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("", "empty"),
        ("  ", "empty"),
        ("/no/such/dir/vehicle.key", "no such key file"),
        ("~/no-such-file.key", "no such key file"),
        ("ab" * 33, "66 hex digits"),
        ("0" * 64, "all-zero"),
    ],
)
def test_load_key_bad_values_are_named(text, problem):
    with pytest.raises(ConfigError, match=problem):
        signing.load_key(text)


def test_load_key_unreadable_and_oversized_files(tmp_path):
    with pytest.raises(ConfigError, match="larger than"):
        big = tmp_path / "big.key"
        big.write_text("x" * 5000)
        signing.load_key(str(big))
    with pytest.raises(ConfigError, match="no such file"):
        signing.load_key(tmp_path / "missing.key")


def test_enable_checks_key_and_link_id():
    link = UdpInLink("127.0.0.1", 0, 1, 1)
    try:
        with pytest.raises(ConfigError, match="31 bytes"):
            signing.enable(link, KEY[:31], 0)
        with pytest.raises(ConfigError, match="all-zero"):
            signing.enable(link, bytes(32), 0)
        with pytest.raises(ConfigError, match="0-255"):
            signing.enable(link, KEY, 256)
        assert not signing.is_enabled(link)
    finally:
        link.close()


# -- the pymavlink internals the signing code stands on ------------------------------------------------

def test_pymavlink_still_works_the_way_the_signing_code_relies_on():
    """fcu.mavlink.signing replaces the codec's ``check_signature`` on the instance and
    subclasses ``MAVLinkSigning``; this fails if a pymavlink release changes either."""
    import types

    from pymavlink.dialects.v20 import common as mavlink

    # the fields of the signing state it reads and writes
    fields = vars(mavlink.MAVLinkSigning())
    assert {"secret_key", "timestamp", "link_id", "sign_outgoing", "allow_unsigned_callback", "stream_timestamps",
            "badsig_count", "goodsig_count", "unsigned_count", "reject_count"} <= set(fields)
    assert isinstance(fields["stream_timestamps"], dict)

    class Buffer:
        def __init__(self):
            self.data = b""

        def write(self, data):
            self.data += bytes(data)

    key = bytes(range(1, 33))
    out = Buffer()
    sender = mavlink.MAVLink(out, srcSystem=255, srcComponent=190)
    sender.signing.secret_key, sender.signing.link_id, sender.signing.sign_outgoing = key, 7, True
    sender.signing.timestamp = 123_456
    sender.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    packet = out.data

    calls = []

    def spy(codec, msgbuf, src_system, src_component, verdict):
        calls.append((bytes(msgbuf), src_system, src_component))
        return verdict

    for verdict in (True, False):
        calls.clear()
        receiver = mavlink.MAVLink(Buffer(), srcSystem=1, srcComponent=1)
        receiver.robust_parsing = True
        receiver.signing.secret_key = key
        receiver.check_signature = types.MethodType(lambda c, m, s, k, v=verdict: spy(c, m, s, k, v), receiver)
        msgs = receiver.parse_buffer(packet) or []
        # the decoder calls the instance's check_signature with the whole packet and the sender's ids
        assert calls == [(packet, 255, 190)]
        # where the signature block lies in that buffer: link id, 48-bit timestamp, 6-byte signature
        msgbuf = calls[0][0]
        assert msgbuf[-13] == 7 and int.from_bytes(msgbuf[-12:-6], "little") == 123_456
        assert msgbuf[-6:] == hashlib.sha256(key + msgbuf[:-6]).digest()[:6]
        if verdict:
            assert [m.get_type() for m in msgs] == ["COMMAND_LONG"]
        else:  # refused: robust parsing hands back BAD_DATA saying why (what Link.receive counts)
            assert [m.get_type() for m in msgs] == ["BAD_DATA"] and msgs[0].reason == "Invalid signature"
