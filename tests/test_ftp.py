"""MAVLink FTP: pymavlink's own FTP client (``pymavlink.mavftp``) and MAVProxy's parameter
decoder against ``quadfcu serve --flavor ardupilot`` over real UDP, and the server's
protocol answers packet by packet."""

from __future__ import annotations

import struct

import pytest
from MAVProxy.modules.lib.param_ftp import ftp_param_decode
from pymavlink import mavftp

from fcu.mavlink import ftp
from fcu.mavlink.ftp import Err, FtpServer, Op, Packet

from .mavclient import M, served


def request(seq: int, opcode: int, session: int = 0, data: bytes = b"", offset: int = 0, size: int | None = None):
    return Packet(seq, session, opcode, 0, offset, data, size=size).pack()


def replies(server: FtpServer, *args, **kw) -> list[Packet]:
    return [Packet.parse(p) for p in server.handle(request(*args, **kw))]


CONTENT = bytes(range(256)) * 3  # 768 bytes: three full packets and a part


@pytest.fixture
def server():
    return FtpServer(lambda: {"@PARAM/param.pck": lambda q: CONTENT + q.encode(), "top.txt": lambda q: b"hi"})


def test_open_read_burst_and_eof(server):
    (opened,) = replies(server, 7, Op.OPEN_FILE_RO, data=b"@PARAM/param.pck")
    assert (opened.opcode, opened.seq, opened.req_opcode) == (Op.ACK, 8, Op.OPEN_FILE_RO)
    assert struct.unpack("<I", opened.data) == (len(CONTENT),)
    (read,) = replies(server, 8, Op.READ_FILE, opened.session, offset=700, size=100)
    assert read.opcode == Op.ACK and read.offset == 700 and read.data == CONTENT[700:]
    burst = replies(server, 9, Op.BURST_READ_FILE, opened.session, offset=10, size=239)
    assert [p.seq for p in burst] == [10, 11, 12, 13]
    assert b"".join(p.data for p in burst) == CONTENT[10:]
    assert [p.burst_complete for p in burst] == [False, False, False, True]
    (eof,) = replies(server, 13, Op.BURST_READ_FILE, opened.session, offset=len(CONTENT), size=239)
    assert eof.opcode == Op.NAK and eof.data == bytes([Err.EOF])
    (done,) = replies(server, 14, Op.TERMINATE_SESSION, opened.session)
    assert done.opcode == Op.ACK
    (gone,) = replies(server, 15, Op.READ_FILE, opened.session, size=10)
    assert gone.opcode == Op.NAK and gone.data == bytes([Err.INVALID_SESSION])


def test_a_retried_open_is_the_same_session_and_sessions_run_out(server):
    first = server.handle(request(1, Op.OPEN_FILE_RO, data=b"top.txt"))
    assert server.handle(request(1, Op.OPEN_FILE_RO, data=b"top.txt")) == first  # the same bytes: a retry
    sessions = {Packet.parse(first[0]).session}
    for seq in range(2, 2 + ftp.MAX_SESSIONS - 1):
        (p,) = replies(server, seq, Op.OPEN_FILE_RO, data=b"top.txt")
        assert p.opcode == Op.ACK
        sessions.add(p.session)
    assert len(sessions) == ftp.MAX_SESSIONS
    (full,) = replies(server, 50, Op.OPEN_FILE_RO, data=b"top.txt")
    assert full.opcode == Op.NAK and full.data == bytes([Err.NO_SESSIONS_AVAILABLE])
    (reset,) = replies(server, 51, Op.RESET_SESSIONS)
    assert reset.opcode == Op.ACK
    (again,) = replies(server, 52, Op.OPEN_FILE_RO, data=b"top.txt")
    assert again.opcode == Op.ACK


def test_listing_writes_unknown_and_missing(server):
    (root,) = replies(server, 1, Op.LIST_DIRECTORY, data=b"/")
    assert root.data.split(b"\x00")[:-1] == [b"D@PARAM", b"Ftop.txt\t2"]
    (sub,) = replies(server, 2, Op.LIST_DIRECTORY, data=b"@PARAM")
    assert sub.data == f"Fparam.pck\t{len(CONTENT)}\x00".encode()
    (end,) = replies(server, 3, Op.LIST_DIRECTORY, data=b"@PARAM", offset=1)
    assert end.opcode == Op.NAK and end.data == bytes([Err.EOF])
    for opcode, err, data in ((Op.LIST_DIRECTORY, Err.FILE_NOT_FOUND, b"nowhere"),
                              (Op.OPEN_FILE_RO, Err.FILE_NOT_FOUND, b"nothing.bin"),
                              (Op.CREATE_FILE, Err.FILE_PROTECTED, b"new.txt"),
                              (Op.REMOVE_FILE, Err.FILE_PROTECTED, b"top.txt"),
                              (99, Err.UNKNOWN_COMMAND, b"")):
        (p,) = replies(server, 4, opcode, data=data)
        assert (p.opcode, p.data) == (Op.NAK, bytes([err])), (opcode, p)
    (crc,) = replies(server, 5, Op.CALC_FILE_CRC32, data=b"top.txt")
    # the reference value: a bitwise reflected CRC-32 (0xEDB88320) from a zero seed, no final inversion
    value = 0
    for byte in b"hi":
        value ^= byte
        for _ in range(8):
            value = (value >> 1) ^ (0xEDB88320 if value & 1 else 0)
    assert struct.unpack("<I", crc.data) == (value,)


def test_a_short_payload_is_refused_with_its_length():
    with pytest.raises(ValueError, match="5 bytes"):
        Packet.parse(b"\x00" * 5)


def test_param_pack_round_trips_through_mavproxys_decoder():
    params = [ftp.PackedParam("WPNAV_SPEED", "float", 500.0, 1000.0),
              ftp.PackedParam("WPNAV_RADIUS", "float", 200.0, 200.0),
              ftp.PackedParam("FS_THR_ENABLE", "int32", 1, 1), ftp.PackedParam("ABCDEFGHIJKLMNOP", "int32", -7, 3)]
    plain = ftp_param_decode(ftp.param_pack(params, with_defaults=False))
    assert [(n.decode(), v) for n, v, _t in plain.params] == [(p.name, p.value) for p in params]
    full = ftp_param_decode(ftp.param_pack(params, with_defaults=True))
    assert [(n.decode(), v) for n, v, _t in full.defaults] == [(p.name, p.default) for p in params]


def test_pymavlinks_ftp_client_downloads_the_parameter_table_as_param_value_gives_it():
    with served("--flavor", "ardupilot", speed=1.0) as (client, _proc):
        client.mav.param_set_send(1, 1, b"WPNAV_SPEED", 750.0, M.MAV_PARAM_TYPE_REAL32)
        assert client.recv("PARAM_VALUE", 5.0, lambda m: m.param_id == "WPNAV_SPEED" and m.param_value == 750.0)
        client.mav.param_request_list_send(1, 1)
        listed = {}
        while (m := client.recv("PARAM_VALUE", 5.0)) is not None:
            listed[m.param_id] = m.param_value
            if len(listed) == m.param_count:
                break
        conn = client.conn
        session = mavftp.MAVFTP(conn, 1, 1)
        assert [e.name for e in session.cmd_list(["/"]).directory_listing] == ["@PARAM"]
        data = session.read("@PARAM/param.pck?withdefaults=1", 1 << 20)  # (at most a MiB: to its end)
        assert data is not None, "no parameter file"
        decoded = ftp_param_decode(data)
        got = {name.decode(): value for name, value, _t in decoded.params}
        assert got.keys() == listed.keys() and len(got) == len(listed)
        assert all(got[name] == pytest.approx(listed[name], rel=1e-6) for name in listed)
        defaults = {name.decode(): value for name, value, _t in decoded.defaults}
        assert got["WPNAV_SPEED"] == 750.0 and defaults["WPNAV_SPEED"] != 750.0


def test_the_ardupilot_flavor_advertises_ftp_and_px4_does_not():
    for flavor, has_ftp in (("ardupilot", True), ("px4", False)):
        with served("--flavor", flavor, speed=1.0) as (client, _proc):
            client.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                         0, 0, 0, 0, 0, 0)
            version = client.recv("AUTOPILOT_VERSION", 5.0)
            assert version is not None
            assert bool(version.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP) is has_ftp, flavor


def test_mavproxy_downloads_ardupilot_parameters_by_ftp(tmp_path):
    """MAVProxy's default modules, ftp among them: on the ArduPilot flavor `param` downloads
    the table as @PARAM/param.pck and says so ("(ftp)"); a set goes by PARAM_SET as ever."""
    pytest.importorskip("MAVProxy")
    from .test_mavproxy import MAVPROXY_DEFAULT_MODULES, mavproxy_session, show_until

    with mavproxy_session(tmp_path, flavor="ardupilot", speed=5.0, modules=MAVPROXY_DEFAULT_MODULES) as (mp, _obs):
        mp.expect(r"Received \d+ parameters \(ftp\)")
        at = mp.send("param set WPNAV_SPEED 650")
        show_until(mp, "WPNAV_SPEED", r"WPNAV_SPEED\s+650\.0\b")
        assert not mp.find(r"Failed to load module|FTP: burst Nack", at)
