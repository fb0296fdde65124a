"""MAVLink 2 packets framed without a pymavlink message object per message.

The periodic streams are most of what a vehicle sends. pymavlink builds an object per
message, packs its payload, then frames it in Python; here a message type's payload layout
(its ``struct``, wire order, id, CRC extra) is read once from pymavlink's generated class
(:class:`Kind`), a stream's payload is packed once per send time whatever the number of
links (:class:`Packed`), and each link frames it (:func:`frame`) with its own sequence
number and, when it signs, its own signature. The bytes are pymavlink's own: trailing
zeros of the payload cut (MAVLink 2 truncation, at least one byte kept), the CRC-16/MCRF4XX
over the header, payload and CRC extra, and the signature of the MAVLink signing spec
(link id, 48-bit timestamp, the first 6 bytes of SHA-256 over key, header, payload, CRC,
link id and timestamp), the codec's sequence and signing timestamp advanced as its ``send``
would advance them (a test compares every stream's bytes with pymavlink's encoder, signed
and unsigned).
"""

from __future__ import annotations

import collections
import hashlib
import struct
import sys
from collections.abc import Callable
from operator import itemgetter

from pymavlink.dialects.v20 import ardupilotmega
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import mcrf4xx, x25crc

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN_HEAD = struct.Struct("<BQ")
_STX_V2 = mavlink.PROTOCOL_MARKER_V2
#: a MAVLink 2 header's bytes (the payload follows), and an unsigned packet's besides its payload
HEADER_BYTES = mavlink.HEADER_LEN_V2
PACKET_OVERHEAD = HEADER_BYTES + 2
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


def _crc_in_python(data: bytes, crc: int = 0xFFFF) -> int:
    acc = x25crc()
    acc.crc = crc
    acc.accumulate(data)
    return acc.crc


#: MAVLink's CRC-16/MCRF4XX of ``data``, continued from ``crc`` (default 0xFFFF): pymavlink's,
#: compiled through fastcrc when it is installed (as it is with pymavlink), else its Python one
_crc_on: Callable[..., int] = mcrf4xx if mcrf4xx is not None else _crc_in_python


class Kind:
    """One message type's packer, made from its pymavlink class (of any dialect).

    Calling it with the fields in the order of the class's constructor gives a
    :class:`Packed`; array fields (but char arrays, which are one ``bytes``) as sequences."""

    __slots__ = ("_flat", "_pack", "_wire", "cls", "crc_extra", "extra", "msgid", "name")

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.cls = cls
        self.name: str = cls.msgname
        self.msgid: int = cls.id
        self.crc_extra: int = cls.crc_extra
        self.extra = bytes((cls.crc_extra,))  # what the CRC takes after the payload
        self._pack = cls.unpacker.pack  # the payload's struct, in wire order
        order = [cls.fieldnames.index(n) for n in cls.ordered_fieldnames]
        # array fields whose elements are packed one by one (a char array is one 's' item)
        arrays = [j for j, n in enumerate(cls.array_lengths) if n and cls.native_format[j + 1] != ord("c")]  # [0]: "<"
        self._wire = None if order == list(range(len(order))) else itemgetter(*order)
        self._flat = tuple(arrays)

    def __call__(self, *fields) -> Packed:
        if self._wire is None and not self._flat:  # (most streams: the fields as they come)
            return Packed(self, self._pack(*fields))
        return Packed(self, self.payload(fields))

    def payload(self, fields: tuple) -> bytes:
        """The packed payload of ``fields`` (constructor order), not yet truncated."""
        if self._wire is not None:  # reordered, so at least two fields: itemgetter gives a tuple
            fields = self._wire(fields)
        if self._flat:
            out: list = []
            for j, value in enumerate(fields):
                if j in self._flat:
                    out.extend(value)
                else:
                    out.append(value)
            fields = out
        return self._pack(*fields)


class Packed:
    """A message's payload, packed once, to be framed by every link that sends it. It stands
    in for a pymavlink message where one is sent or logged: ``get_type`` and ``get_msgbuf``
    (the last frame made of it, which a flight log records after each send)."""

    __slots__ = ("kind", "msgbuf", "payload")

    def __init__(self, kind: Kind, payload: bytes) -> None:
        self.kind = kind
        self.payload = payload
        self.msgbuf = b""  # the last frame made of it

    def get_type(self) -> str:
        return self.kind.name

    def get_msgId(self) -> int:
        return self.kind.msgid

    def get_msgbuf(self) -> bytes:
        return self.msgbuf

    def message(self, codec: mavlink.MAVLink) -> mavlink.MAVLink_message:
        """The pymavlink message these bytes decode to (framed with ``codec``'s identity)."""
        return codec.decode(bytearray(frame_with(codec.srcSystem, codec.srcComponent, 0, None, self)))


class Kinds:
    """Every message type of a pymavlink dialect as a :class:`Kind`, by its MAVLink name
    (``KINDS.ATTITUDE(...)``), each made once, when first asked for."""

    def __init__(self, dialect) -> None:
        self._dialect = dialect

    def __getattr__(self, name: str) -> Kind:
        cls = getattr(self._dialect, f"MAVLink_{name.lower()}_message", None)
        if cls is None or not name.isupper():
            raise AttributeError(f"no MAVLink message {name!r} in {self._dialect.__name__}")
        kind = Kind(cls)
        setattr(self, name, kind)
        return kind


#: the dialect the emulator speaks (ArduPilot's includes common)
KINDS = Kinds(ardupilotmega)


class _Decoder:
    """One message type's decoder, made from its pymavlink class: what ``MAVLink.decode`` does with
    a payload (zeros truncated away put back, the fields in the constructor's order, numeric
    arrays as lists, char arrays cut at the first trailing zeros), precomputed."""

    __slots__ = ("_light", "_ordered", "boot_at", "cls", "crc_extra", "name", "plain", "size", "spans", "strings",
                 "unpack")

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.cls = cls
        self._light: type | None = None
        self.name: str = cls.msgname
        self.crc_extra = bytes((cls.crc_extra,))
        self.unpack = cls.unpacker.unpack
        self.size: int = cls.unpacker.size
        lengths, orders = cls.lengths, cls.orders
        chars = [cls.native_format[1 + o] == ord("c") for o in orders]  # (native_format[0]: "<")
        self.strings = tuple(i for i, c in enumerate(chars) if c)
        # no numeric arrays: the constructor's order of the wire's fields; else per field its
        # (first item, items), None items for one value
        self.plain = tuple(orders) if sum(lengths) == len(lengths) else None
        # a plain type's fields in the constructor's order in one call (two fields or more: a tuple)
        self._ordered = itemgetter(*self.plain) if self.plain is not None and len(self.plain) > 1 else None
        self.spans = [(sum(lengths[:o]), None if lengths[o] == 1 or chars[i] else lengths[o])
                      for i, o in enumerate(orders)]
        # where a time_boot_ms field lies in the (untruncated) payload; -1: the type has none
        wire_names = list(cls.ordered_fieldnames)
        self.boot_at = -1
        if "time_boot_ms" in wire_names:
            before = wire_names.index("time_boot_ms")
            self.boot_at = sum(struct.calcsize("<" + chr(cls.native_format[1 + j])) * cls.lengths[j]
                               for j in range(before))

    @property
    def light(self) -> type:
        """The type's light record (:func:`_light_class`), made when first asked for."""
        if self._light is None:
            self._light = _light_class(self.cls)
        return self._light

    def fields(self, payload: bytes) -> list:
        if len(payload) < self.size:
            payload += bytes(self.size - len(payload))
        t = self.unpack(payload[: self.size])
        if self.plain is not None:
            out = [t[o] for o in self.plain]
        else:
            out = [t[tip] if n is None else list(t[tip : tip + n]) for tip, n in self.spans]
        for i in self.strings:
            out[i] = out[i].rstrip(b"\x00")
        return out

    def light_of(self, payload: bytes, packet: bytes):
        """The light record (:attr:`light`) of ``payload`` (as it came: truncated or not) and
        its ``packet``: :meth:`fields` made into the record at once, for a type without text."""
        if self._ordered is None:  # (numeric arrays, or a single field)
            return self.light(*self.fields(payload), packet)
        if len(payload) < self.size:
            payload += bytes(self.size - len(payload))
        return tuple.__new__(self.light, (*self._ordered(self.unpack(payload[: self.size])), packet))


def _light_class(cls: type[mavlink.MAVLink_message]) -> type:
    """A record of one message type: its fields as pymavlink's message has them (the same
    names and values, in the constructor's order), then the packet's bytes; and the reading
    methods of a pymavlink message that a receiver asks (``get_type``, ``get_msgbuf``, ...).
    A tuple made in one call, where pymavlink's object sets its fields one by one."""
    name, msgid = cls.msgname, cls.id
    base = collections.namedtuple(f"Light_{name}", [*cls.fieldnames, "packet"])  # type: ignore[misc]

    class Light(base):  # type: ignore[misc, valid-type]
        __slots__ = ()

        def get_type(self) -> str:
            return name

        def get_msgId(self) -> int:
            return msgid

        def get_msgbuf(self) -> bytes:
            return self.packet

        def get_seq(self) -> int:
            return self.packet[4]

        def get_srcSystem(self) -> int:
            return self.packet[5]

        def get_srcComponent(self) -> int:
            return self.packet[6]

    Light.__name__ = Light.__qualname__ = base.__name__
    return Light


#: per pymavlink codec class: its dialect's header class and message id -> decoder
_DECODERS: dict[type, tuple[type, dict[int, _Decoder]]] = {}


class Frame:
    """One packet of a datagram, framing and CRC checked, not decoded yet: its type, its
    sender and its time since boot read from the bytes, and :meth:`message` to decode it
    (into what ``codec.parse_buffer`` would give). A client that keeps only the latest of a
    kind decodes one of them when it is asked for, not every one that arrived."""

    __slots__ = ("_data", "_decoder", "_end", "_header", "_start", "name", "src_component", "src_system")

    def __init__(self, header: type, decoder: _Decoder, data: bytes, start: int, end: int) -> None:
        self._header, self._decoder, self._data, self._start, self._end = header, decoder, data, start, end
        self.name: str = decoder.name
        self.src_system: int = data[start + 5]
        self.src_component: int = data[start + 6]

    @property
    def has_boot_time(self) -> bool:
        """Whether its type has a time_boot_ms field."""
        return self._decoder.boot_at >= 0

    @property
    def time_boot_ms(self) -> int | None:
        """The message's time_boot_ms field (None: its type has none)."""
        at = self._decoder.boot_at
        if at < 0:
            return None
        i = self._start + HEADER_BYTES + at
        field = self._data[i : min(i + 4, self._end - 2)]  # (a truncated payload: its zeros cut)
        return int.from_bytes(field, "little")

    def _fields(self) -> list:
        decoder = self._decoder
        try:
            return decoder.fields(self._data[self._start + HEADER_BYTES : self._end - 2])
        except Exception as exc:
            raise _not_unpacked(decoder, exc) from None

    def light(self):
        """The message as its light record (its fields and packet, the reading methods; see
        :func:`_light_class`), for a receiver that only reads it (``ValueError`` as :meth:`message`);
        a type with a text field as pymavlink's message."""
        decoder = self._decoder
        if decoder.strings:  # (pymavlink's constructor decodes a text: its message, then)
            return self.message()
        data, start, end = self._data, self._start, self._end
        try:
            return decoder.light_of(data[start + HEADER_BYTES : end - 2], data[start:end])
        except Exception as exc:
            raise _not_unpacked(decoder, exc) from None

    def message(self) -> mavlink.MAVLink_message:
        """The pymavlink message, as ``parse`` gives it (``ValueError`` if its fields do not unpack)."""
        data, i, end, decoder = self._data, self._start, self._end, self._decoder
        values = self._fields()
        msg = decoder.cls(*values)
        msg._header = self._header(decoder.cls.id, 0, data[i + 3], data[i + 1], data[i + 4], data[i + 5], data[i + 6])
        msg._msgbuf = bytearray(data[i:end])
        msg._payload = msg._msgbuf[6:-2]
        msg._crc = data[end - 2] | data[end - 1] << 8
        return msg


def _not_unpacked(decoder: _Decoder, exc: Exception) -> ValueError:
    """What :class:`Frame` raises when a packet's payload does not unpack into its fields."""
    return ValueError(f"{decoder.name}: its payload does not unpack ({exc})")


def scan(codec: mavlink.MAVLink, data: bytes) -> list[Frame] | None:
    """The packets of one datagram, undecoded (:class:`Frame`), when the datagram holds only
    whole, unsigned MAVLink 2 packets with good CRCs of message types the codec's dialect
    knows, and the codec checks no signatures (its counters then advanced as its parser
    would advance them); otherwise None, and nothing is changed: pymavlink's parser is then
    the one to read it (with its counting of bad data, its signing, MAVLink 1)."""
    if codec.signing.secret_key is not None or codec.callback is not None:
        return None
    known = _DECODERS.get(type(codec))
    if known is None:
        module = sys.modules[type(codec).__module__]
        known = _DECODERS[type(codec)] = (module.MAVLink_header, {})
    header, decoders = known
    out = []
    i, n = 0, len(data)
    while i < n:
        if n - i < PACKET_OVERHEAD or data[i] != _STX_V2 or data[i + 2]:  # (incompat flags: signed, or unknown)
            return None
        end = i + PACKET_OVERHEAD + data[i + 1]
        if end > n:
            return None
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        decoder = decoders.get(msgid)
        if decoder is None:
            cls = sys.modules[type(codec).__module__].mavlink_map.get(msgid)
            if cls is None:
                return None
            decoder = decoders[msgid] = _Decoder(cls)
        if _crc_on(decoder.crc_extra, _crc_on(data[i + 1 : end - 2])) != (data[end - 2] | data[end - 1] << 8):
            return None
        out.append(Frame(header, decoder, data, i, end))
        i = end
    codec.total_bytes_received += n
    codec.total_packets_received += len(out)
    return out


def parse(codec: mavlink.MAVLink, data: bytes, light: frozenset[str] = frozenset()) -> list | None:
    """The messages of one datagram, decoded as ``codec.parse_buffer`` decodes them (the same
    message objects, the codec's counters advanced alike), for the datagrams :func:`scan`
    takes; otherwise None, and nothing is changed. The types named in ``light`` come as
    their light records (:meth:`Frame.light`)."""
    total = codec.total_bytes_received, codec.total_packets_received
    frames = scan(codec, data)
    if frames is None:
        return None
    try:
        if light:
            return [frame.light() if frame.name in light else frame.message() for frame in frames]
        return [frame.message() for frame in frames]
    except ValueError:  # what pymavlink would call bad data: its parser says so
        codec.total_bytes_received, codec.total_packets_received = total
        return None


def frame_with(system: int, component: int, seq: int, signing, packed: Packed) -> bytes:
    """One MAVLink 2 packet of ``packed`` from ``system``/``component`` with sequence number
    ``seq``; signed with ``signing`` (pymavlink's ``MAVLinkSigning``: its key, link id and
    timestamp, which it advances by one) unless it is None or does not sign."""
    kind = packed.kind
    payload = packed.payload.rstrip(b"\x00") or packed.payload[:1]
    signed = signing is not None and signing.sign_outgoing
    msgid = kind.msgid
    data = _HEADER.pack(_STX_V2, len(payload), _IFLAG_SIGNED if signed else 0, 0, seq, system, component,
                        msgid & 0xFFFF, msgid >> 16) + payload
    data += _CRC.pack(_crc_on(kind.extra, _crc_on(data[1:])))
    if signed:
        data += _SIGN_HEAD.pack(signing.link_id, signing.timestamp)[:7]
        data += hashlib.sha256(signing.secret_key + data).digest()[:6]
        signing.timestamp += 1
    packed.msgbuf = data
    return data


def send(codec: mavlink.MAVLink, packed: Packed, write: Callable[[bytes], object] | None = None) -> None:
    """What ``codec.send`` does with a message, for ``packed``: frame it as the codec's next
    packet (:func:`frame_with`), write it to the codec's file (or with ``write``, where the
    caller owns what the file would do), then advance its sequence number and counters (not
    if the write raised)."""
    data = frame_with(codec.srcSystem, codec.srcComponent, codec.seq, codec.signing, packed)
    (write or codec.file.write)(data)
    codec.seq = (codec.seq + 1) % 256
    codec.total_packets_sent += 1
    codec.total_bytes_sent += len(data)


__all__ = ["HEADER_BYTES", "KINDS", "PACKET_OVERHEAD", "Frame", "Kind", "Kinds", "Packed", "frame_with", "parse",
           "scan", "send"]
