"""``--log DIR``: a telemetry log of the MAVLink traffic and a CSV of the true vehicle state.

A :class:`FlightLog` opens two files in ``DIR`` (made if missing), named by the UTC start time:

* ``flight-YYYYMMDD-HHMMSS.tlog``: every packet sent and every valid message received, in the
  order they happened, as MAVProxy and QGroundControl write telemetry logs and ``mavlogdump.py``
  / ``mavutil.mavlink_connection(path)`` read them: per packet, an 8-byte big-endian count of
  microseconds since the UNIX epoch (wall clock), then the raw MAVLink packet (signature included
  on a signed link). A tlog has no direction field: what came in and what went out interleave.
* ``flight-YYYYMMDD-HHMMSS.csv``: one row per :meth:`FlightLog.state` call, the plant's true
  state (not what the estimator-free telemetry reports): world north-west-up frame, SI units,
  units in the column names as in ``quadfcu fly``'s CSV (``t_s`` is simulated time; ``psi_rad``
  is the plant's continuous yaw, not wrapped; ``wall_time_s`` is UNIX time, to line rows up with
  the tlog).

Every record and every row is flushed to the operating system as it is written (one ``write``
each), so a killed process (SIGKILL included) loses nothing already recorded; a power cut may
still lose what the kernel had not written out (no fsync). Measured on a development machine:
about 1.4 us per ``record`` and 11 us per ``state`` row, flush included (for scale,
``codec.send`` of one ATTITUDE takes about 3.4 us unsigned, 6.4 us signed). Buffering with a
flush every 0.25-0.5 s of wall time would save about 0.5 us a record (1.2 -> 0.66 us measured
on the 2-core machine) and lose up to that much of the log on a kill: not worth it. A record cut
short (a full disk, a kill inside a ``write``) can only be the last one: :func:`read_tlog` and
:func:`read_state_csv` give the whole records before it and say how much was torn off, and
pymavlink's tlog reader (``mavutil.mavlink_connection(path)``, which ``quadgcs report`` uses)
skips a torn last record by itself.

Wiring (``quadfcu serve --log DIR``)::

    log = flightlog.FlightLog(args.log)                 # in build(); ConfigError if DIR is unusable
    for link, _ in links:
        flightlog.attach(link, log)                     # after signing.enable, if both are used
    ...
    # in MavlinkServer.after_advance (every 10 ms of simulated time), or at any rate wanted:
    log.state(self.vehicle)
    ...
    log.close()                                         # in serve.run's finally, after server.close()

:func:`attach` wraps the link's ``send`` and ``receive`` on the instance, so the server keeps
calling ``link.send(msg)`` / ``link.receive()`` unchanged. A message the server sends on several
links is recorded once per link that sent it (each copy with that link's sequence number); attach
only the links wanted, or pass ``sent=False`` for some.

A write error (disk full, ...) does not stop the flight: the log prints one warning to stderr,
keeps the exception in :attr:`FlightLog.error` and records nothing more.
"""

from __future__ import annotations

import dataclasses
import math
import os
import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sim.errors import ConfigError

from .links import Link
from .wire import PACKET_OVERHEAD

#: CSV columns, in order.
COLUMNS = (
    "t_s",
    "x_m", "y_m", "z_m",
    "vx_m_per_s", "vy_m_per_s", "vz_m_per_s",
    "phi_rad", "theta_rad", "psi_rad",
    "dphi_rad_per_s", "dtheta_rad_per_s", "dpsi_rad_per_s",
    "w1_rad_per_s", "w2_rad_per_s", "w3_rad_per_s", "w4_rad_per_s",
    "armed",
    "wall_time_s",
)
HEADER = ",".join(COLUMNS)
DIRECTIONS = ("in", "out")
_TS = struct.Struct(">Q")
_SIGNATURE_LEN = 13


class FlightLog:
    """A .tlog of MAVLink packets and a .csv of the vehicle's true state, in ``directory``."""

    def __init__(self, directory: str | os.PathLike[str], clock: Callable[[], float] = time.time) -> None:
        self.directory = Path(directory).expanduser()
        self._clock = clock
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise ConfigError(f"--log {str(directory)!r}: exists and is not a directory") from None
        except OSError as exc:
            raise ConfigError(f"--log {str(directory)!r}: cannot make the directory: {exc.strerror or exc}") from None
        stem = time.strftime("flight-%Y%m%d-%H%M%S", time.gmtime(clock()))
        self.tlog_path, self.csv_path = self._free_names(stem)
        try:
            self._tlog = open(self.tlog_path, "xb", buffering=0)  # closed in close()
        except OSError as exc:
            raise ConfigError(f"--log {str(directory)!r}: cannot create the log files: {exc.strerror or exc}") from None
        try:
            self._csv = open(self.csv_path, "x", encoding="ascii", newline="")
        except OSError as exc:
            self._tlog.close()
            raise ConfigError(f"--log {str(directory)!r}: cannot create the log files: {exc.strerror or exc}") from None
        self.packets_in = 0
        self.packets_out = 0
        self.rows = 0
        self.error: OSError | None = None
        self._write_row(HEADER + "\n")

    def _free_names(self, stem: str) -> tuple[Path, Path]:
        n = 1
        while True:
            name = stem if n == 1 else f"{stem}-{n}"
            tlog, csv = self.directory / f"{name}.tlog", self.directory / f"{name}.csv"
            if not tlog.exists() and not csv.exists():
                return tlog, csv
            n += 1

    # -- writing ----------------------------------------------------------------------------------
    def record(self, direction: str, msg_or_bytes: mavlink.MAVLink_message | bytes | bytearray | memoryview,
               t_wall: float | None = None) -> None:
        """One packet: ``direction`` ``"in"`` or ``"out"``; a message that has been packed (sent or
        parsed: its ``get_msgbuf()``) or the raw packet bytes; ``t_wall`` UNIX seconds (now if None)."""
        if direction not in DIRECTIONS:
            raise ValueError(f"direction {direction!r}: expected 'in' or 'out'")
        if hasattr(msg_or_bytes, "get_msgbuf"):  # a message of any dialect (EKF_STATUS_REPORT is ArduPilot's)
            buf = msg_or_bytes.get_msgbuf()
            if not buf:
                raise ValueError(f"{msg_or_bytes.get_type()}: never packed (send or parse it first)")
        else:
            buf = msg_or_bytes
        data = bytes(buf)
        if not data:
            raise ValueError("an empty packet")
        t = self._clock() if t_wall is None else t_wall
        if not (math.isfinite(t) and t >= 0.0):
            raise ValueError(f"t_wall {t!r}: expected UNIX seconds >= 0")
        if self._tlog.closed or self.error is not None:
            return
        try:
            _write_all(self._tlog, _TS.pack(int(round(t * 1e6))) + data)
        except OSError as exc:
            self._failed(exc)
            return
        if direction == "in":
            self.packets_in += 1
        else:
            self.packets_out += 1

    def state(self, vehicle: Any, t_wall: float | None = None) -> None:
        """One CSV row of ``vehicle``'s true state (a :class:`fcu.vehicle.simvehicle.SimVehicle`, or anything
        with its ``t_s``, ``position_m``, ``velocity_m_s``, ``attitude_rad``, ``euler_rates_rad_s``,
        ``rotor_speeds_rad_s`` and ``armed``)."""
        t = self._clock() if t_wall is None else t_wall
        values = (
            vehicle.t_s, *vehicle.position_m, *vehicle.velocity_m_s, *vehicle.attitude_rad,
            *vehicle.euler_rates_rad_s, *vehicle.rotor_speeds_rad_s,
        )
        row = ",".join([*(repr(float(v)) for v in values), "1" if vehicle.armed else "0", f"{t:.6f}"])
        if self._write_row(row + "\n"):
            self.rows += 1

    def _write_row(self, text: str) -> bool:
        if self._csv.closed or self.error is not None:
            return False
        try:
            self._csv.write(text)
            self._csv.flush()
        except OSError as exc:
            self._failed(exc)
            return False
        return True

    def _failed(self, exc: OSError) -> None:
        self.error = exc
        print(f"flight log {self.directory}: {exc.strerror or exc}; logging stopped", file=sys.stderr, flush=True)

    # -- lifetime ---------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._tlog.closed

    def close(self) -> None:
        for f in (self._tlog, self._csv):
            try:
                f.close()
            except OSError as exc:
                if self.error is None:
                    self._failed(exc)

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _write_all(f, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = f.write(view)
        if n is None:  # a non-blocking file would say so; regular files never do
            raise OSError("write would block")
        view = view[n:]


def attach(
    link: Link,
    log: FlightLog,
    sent: bool = True,
    received: bool = True,
    clock: Callable[[], float] = time.time,
) -> Link:
    """Record in ``log`` every packet ``link`` sends (``sent``) and every valid message its
    ``receive()`` returns (``received``; malformed, unknown and signature-refused ones are not).

    Wraps ``link.send``, ``link.send_frames`` (packets framed together: each recorded as its
    own) and ``link.receive`` on the instance (the class is untouched); a send that did not
    happen (no peer yet on a udpin link, or a socket error) is not recorded. Returns the
    link. :func:`detach` undoes it.
    """
    if "_flightlog" in vars(link):
        raise ValueError(f"{link.name}: already attached to a flight log")
    send, send_frames, receive = link.send, link.send_frames, link.receive

    def logged_send(msg: mavlink.MAVLink_message) -> None:
        before = link.stats.sent
        send(msg)
        if link.stats.sent != before:
            log.record("out", msg, clock())

    def logged_send_frames(data: bytes, count: int) -> None:
        before = link.stats.sent
        send_frames(data, count)
        if link.stats.sent != before:
            t = clock()
            at = 0
            for _ in range(count):  # unsigned MAVLink 2 packets: the header, the payload (its length at 1), the CRC
                end = at + PACKET_OVERHEAD + data[at + 1]
                log.record("out", data[at:end], t)
                at = end

    def logged_receive() -> list[mavlink.MAVLink_message]:
        msgs = receive()
        if msgs:
            t = clock()
            for msg in msgs:
                log.record("in", msg, t)
        return msgs

    if sent:
        link.send = logged_send  # type: ignore[method-assign]
        link.send_frames = logged_send_frames  # type: ignore[method-assign]
    if received:
        link.receive = logged_receive  # type: ignore[method-assign]
    link._flightlog = log  # type: ignore[attr-defined]
    return link


def detach(link: Link) -> None:
    """Stop recording ``link`` (the log itself stays open)."""
    for name in ("send", "send_frames", "receive", "_flightlog"):
        vars(link).pop(name, None)


# -- reading ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Tlog:
    """What :func:`read_tlog` found: the whole records, and the bytes after them that are not
    one (a record cut short at the end of the file; 0 for a file closed properly)."""

    records: list[tuple[float, bytes]]  # (UNIX seconds, the raw MAVLink packet)
    torn_bytes: int


def read_tlog(path: str | os.PathLike[str]) -> Tlog:
    """The records of a tlog (8-byte big-endian microseconds, then a MAVLink 1 or 2 packet, its
    signature included), up to the first that is not whole: a torn last record is left out and
    counted in ``torn_bytes``, never an error."""
    data = Path(path).read_bytes()
    records: list[tuple[float, bytes]] = []
    i, end = 0, len(data)
    while i + _TS.size + 2 <= end:
        start = i + _TS.size
        magic, n = data[start], data[start + 1]
        if magic == mavlink.PROTOCOL_MARKER_V2:
            if start + 3 > end:
                break
            size = mavlink.HEADER_LEN_V2 + n + 2
            if data[start + 2] & mavlink.MAVLINK_IFLAG_SIGNED:
                size += _SIGNATURE_LEN
        elif magic == mavlink.PROTOCOL_MARKER_V1:
            size = mavlink.HEADER_LEN_V1 + n + 2
        else:
            break  # not a packet: the rest is not a record
        if start + size > end:
            break
        (t_us,) = _TS.unpack_from(data, i)
        records.append((t_us / 1e6, data[start : start + size]))
        i = start + size
    return Tlog(records, end - i)


@dataclasses.dataclass(frozen=True)
class StateRows:
    """The rows of a state CSV as floats (``armed`` 0 or 1), in :data:`COLUMNS` order; ``torn``:
    a last row cut short was left out."""

    rows: list[tuple[float, ...]]
    torn: bool
    columns: tuple[str, ...] = COLUMNS


def read_state_csv(path: str | os.PathLike[str]) -> StateRows:
    """The rows of a ``--log`` state CSV. A last line without its newline, or with too few
    fields, is a row cut short (a killed or full-disk writer): left out, ``torn`` set. A bad
    line before the last, or a header that is not this module's, is a ValueError naming the
    file and the line."""
    text = Path(path).read_text(encoding="ascii", errors="replace")
    lines = text.split("\n")
    torn = lines[-1] != ""  # the last line was never finished
    lines = lines[:-1]
    if not lines:
        if torn and HEADER.startswith(text):
            return StateRows([], True)  # the header itself cut short
        raise ValueError(f"{path}: not a state log (no header line)")
    if lines[0] != HEADER:
        raise ValueError(f"{path}: not a state log of this version (header {lines[0][:60]!r}...)")
    rows: list[tuple[float, ...]] = []
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        try:
            if len(fields) != len(COLUMNS):
                raise ValueError(f"{len(fields)} fields, expected {len(COLUMNS)}")
            rows.append(tuple(float(v) for v in fields))
        except ValueError as exc:
            raise ValueError(f"{path} line {number}: {exc}") from None
    return StateRows(rows, torn)
