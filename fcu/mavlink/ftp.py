"""MAVLink FTP, read-only: the file-transfer service (FILE_TRANSFER_PROTOCOL) that
MAVProxy, QGroundControl and pymavlink's ``mavftp`` use, serving a small virtual file
system of files made on demand.

What it serves is the flavor's choice (``fcu.mavlink.server``): in the ArduPilot flavor
``@PARAM/param.pck``, the whole parameter table in ArduPilot's packed format (ground tools
download parameters this way in well under a second instead of one PARAM_VALUE each);
in the PX4 flavor nothing yet (every open is "file not found").

The protocol as https://mavlink.io/en/services/ftp.html gives it: a 12-byte header (sequence
number, session, opcode, data size, the request's opcode, burst complete, offset) and up to
239 data bytes. Every reply carries the request's sequence number plus one. Implemented:
ResetSessions, TerminateSession, ListDirectory, OpenFileRO, ReadFile, BurstReadFile and
CalcFileCRC32. An open keeps the session number the request names when it is free (ArduPilot's
way, which MAVProxy counts on), else it gets the lowest free one (PX4's way); at most
MAX_SESSIONS are open at once. The file system is read-only: every operation that writes is answered
"file protected"; an opcode the server does not know, "unknown command". A file's content
is taken when it is opened, so a session reads one consistent snapshot. A request sent
again with the same bytes (a client's retry when a reply was lost) is answered with the
same reply, so a retried open does not open a second session.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
import zlib
from collections.abc import Callable, Iterable, Mapping

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst_complete, padding, offset
DATA_MAX = 239  # data bytes in one packet
PAYLOAD_LEN = 251  # FILE_TRANSFER_PROTOCOL's payload field
MAX_SESSIONS = 4
BURST_PACKETS = 64  # packets in one burst before burst_complete (about 15 kB)


class Op(enum.IntEnum):
    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class Err(enum.IntEnum):
    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


_WRITES = frozenset({Op.CREATE_FILE, Op.WRITE_FILE, Op.REMOVE_FILE, Op.CREATE_DIRECTORY, Op.REMOVE_DIRECTORY,
                     Op.OPEN_FILE_WO, Op.TRUNCATE_FILE, Op.RENAME})


@dataclasses.dataclass(frozen=True)
class Packet:
    seq: int
    session: int
    opcode: int
    req_opcode: int = 0
    offset: int = 0
    data: bytes = b""
    burst_complete: bool = False
    size: int | None = None  # the header's size field: len(data) unless a request says otherwise

    @classmethod
    def parse(cls, payload: Iterable[int]) -> Packet:
        raw = bytes(payload)
        if len(raw) < HEADER.size:
            raise ValueError(f"FTP payload of {len(raw)} bytes is shorter than its {HEADER.size}-byte header")
        seq, session, opcode, size, req_opcode, burst, _pad, offset = HEADER.unpack_from(raw)
        return cls(seq, session, opcode, req_opcode, offset, raw[HEADER.size:HEADER.size + min(size, DATA_MAX)],
                   bool(burst), size)

    def pack(self) -> list[int]:
        size = len(self.data) if self.size is None else self.size
        raw = HEADER.pack(self.seq & 0xFFFF, self.session, self.opcode, size, self.req_opcode,
                          int(self.burst_complete), 0, self.offset) + self.data
        return list(raw.ljust(PAYLOAD_LEN, b"\x00"))

    @property
    def path(self) -> str:
        """The data as a path (NUL-terminated or not)."""
        return self.data.split(b"\x00", 1)[0].decode("utf-8", "replace")


def crc32(data: bytes) -> int:
    """The CRC-32 that CalcFileCRC32 reports: the reflected 0xEDB88320 polynomial from a
    zero seed, with no final inversion (ArduPilot's and PX4's crc32)."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


#: path -> its content, made from the query string (what follows '?', "" when none)
Files = Mapping[str, Callable[[str], bytes]]


class FtpServer:
    """The FTP sessions of one vehicle. ``files()`` gives the file system at the time of
    each request. ``handle`` takes a request's payload and returns the reply payloads."""

    def __init__(self, files: Callable[[], Files]):
        self._files = files
        self._sessions: dict[int, bytes] = {}
        self._last: dict[object, tuple[bytes, list[list[int]]]] = {}  # per client: its last request and replies

    def handle(self, payload: Iterable[int], client: object = None) -> list[list[int]]:
        raw = bytes(payload)
        last = self._last.get(client)
        if last is not None and last[0] == raw:
            return last[1]
        request = Packet.parse(raw)
        replies = [p.pack() for p in self._answer(request)]
        if request.opcode != Op.BURST_READ_FILE:  # a burst is answered afresh (and costs no state)
            self._last[client] = (raw, replies)
        return replies

    # -- the operations -------------------------------------------------------------------
    def _answer(self, req: Packet) -> list[Packet]:
        op = req.opcode
        if op == Op.RESET_SESSIONS:
            self._sessions.clear()
            return [self._ack(req)]
        if op == Op.TERMINATE_SESSION:
            if self._sessions.pop(req.session, None) is None:
                return [self._nak(req, Err.INVALID_SESSION)]
            return [self._ack(req)]
        if op == Op.LIST_DIRECTORY:
            return [self._list(req)]
        if op == Op.OPEN_FILE_RO:
            return [self._open(req)]
        if op == Op.READ_FILE:
            return [self._read(req)]
        if op == Op.BURST_READ_FILE:
            return self._burst(req)
        if op == Op.CALC_FILE_CRC32:
            content = self._content(req.path)
            if content is None:
                return [self._nak(req, Err.FILE_NOT_FOUND)]
            return [self._ack(req, struct.pack("<I", crc32(content)))]
        if op in _WRITES:
            return [self._nak(req, Err.FILE_PROTECTED)]
        return [self._nak(req, Err.UNKNOWN_COMMAND)]

    def _open(self, req: Packet) -> Packet:
        content = self._content(req.path)
        if content is None:
            return self._nak(req, Err.FILE_NOT_FOUND)
        if len(self._sessions) >= MAX_SESSIONS:
            return self._nak(req, Err.NO_SESSIONS_AVAILABLE)
        # the session the request names, as ArduPilot keeps it (MAVProxy numbers its own
        # sessions and routes replies by them); taken, the lowest free one (PX4's way)
        free = req.session if req.session not in self._sessions else min(set(range(256)) - set(self._sessions))
        self._sessions[free] = content
        return Packet(req.seq + 1, free, Op.ACK, req.opcode, 0, struct.pack("<I", len(content)))

    def _read(self, req: Packet) -> Packet:
        content = self._sessions.get(req.session)
        if content is None:
            return self._nak(req, Err.INVALID_SESSION)
        if req.offset >= len(content):
            return self._nak(req, Err.EOF)
        n = min(req.size or DATA_MAX, DATA_MAX)
        return self._ack(req, content[req.offset:req.offset + n])

    def _burst(self, req: Packet) -> list[Packet]:
        content = self._sessions.get(req.session)
        if content is None:
            return [self._nak(req, Err.INVALID_SESSION)]
        if req.offset >= len(content):
            return [self._nak(req, Err.EOF)]
        n = min(req.size or DATA_MAX, DATA_MAX)
        offsets = range(req.offset, len(content), n)[:BURST_PACKETS]
        return [Packet(req.seq + 1 + i, req.session, Op.ACK, req.opcode, at, content[at:at + n],
                       burst_complete=i == len(offsets) - 1)
                for i, at in enumerate(offsets)]

    def _list(self, req: Packet) -> Packet:
        entries = self._entries(req.path)
        if entries is None:
            return self._nak(req, Err.FILE_NOT_FOUND)
        data = b""
        for entry in entries[req.offset:]:
            if len(data) + len(entry) > DATA_MAX:
                break
            data += entry
        if not data:
            return self._nak(req, Err.EOF)
        return Packet(req.seq + 1, req.session, Op.ACK, req.opcode, req.offset, data)

    # -- the file system ------------------------------------------------------------------
    def _content(self, path: str) -> bytes | None:
        name, _, query = path.strip().partition("?")
        make = self._files().get(name.strip("/"))
        return None if make is None else make(query)

    def _entries(self, path: str) -> list[bytes] | None:
        """ListDirectory's entries of the directory ``path``: "D<name>" and
        "F<name>\\t<size>", each NUL-terminated (None: no such directory)."""
        folder = path.strip().strip("/")
        prefix = f"{folder}/" if folder else ""
        files = self._files()
        if folder and not any(name.startswith(prefix) for name in files):
            return None
        dirs: set[str] = set()
        entries = []
        for name, make in sorted(files.items()):
            if not name.startswith(prefix):
                continue
            rest = name[len(prefix):]
            if "/" in rest:
                top = rest.split("/", 1)[0]
                if top not in dirs:
                    dirs.add(top)
                    entries.append(f"D{top}\x00".encode())
            else:
                entries.append(f"F{rest}\t{len(make(''))}\x00".encode())
        return entries

    @staticmethod
    def _ack(req: Packet, data: bytes = b"") -> Packet:
        return Packet(req.seq + 1, req.session, Op.ACK, req.opcode, req.offset, data)

    @staticmethod
    def _nak(req: Packet, err: Err) -> Packet:
        return Packet(req.seq + 1, req.session, Op.NAK, req.opcode, req.offset, bytes([err]))


# -- ArduPilot's packed parameter file ----------------------------------------------------
PARAM_MAGIC = 0x671B
PARAM_MAGIC_DEFAULTS = 0x671C
#: ArduPilot's packed type codes and their struct formats
PACKED_TYPES = {"int8": (1, "b"), "int16": (2, "h"), "int32": (3, "i"), "float": (4, "f")}


@dataclasses.dataclass(frozen=True)
class PackedParam:
    name: str
    kind: str  # a PACKED_TYPES key
    value: float
    default: float


def param_pack(params: list[PackedParam], with_defaults: bool) -> bytes:
    """``@PARAM/param.pck``: a header (magic, parameters in the file, parameters in all) and
    each parameter as a type byte (flag 1 in its high nibble: a default follows), a byte
    with the length shared with the previous name (low nibble) and the rest's length less
    one (high nibble), the rest of the name, the value and, with defaults asked for and the
    value not at its default, the default."""
    out = bytearray(struct.pack("<HHH", PARAM_MAGIC_DEFAULTS if with_defaults else PARAM_MAGIC,
                                len(params), len(params)))
    last = b""
    for p in params:
        name = p.name.encode("ascii")
        common = 0
        while common < min(len(name) - 1, len(last), 15) and name[common] == last[common]:
            common += 1
        rest = name[common:]
        code, fmt = PACKED_TYPES[p.kind]
        cast = float if fmt == "f" else lambda v: int(round(v))
        has_default = with_defaults and p.value != p.default
        out += bytes([code | (0x10 if has_default else 0), common | ((len(rest) - 1) << 4)]) + rest
        out += struct.pack("<" + fmt, cast(p.value))
        if has_default:
            out += struct.pack("<" + fmt, cast(p.default))
        last = name
    return bytes(out)
