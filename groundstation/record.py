"""Recording a flight on the ground side: a .tlog of every message and a side-by-side CSV.

A :class:`Recorder` attached to a :class:`groundstation.client.Client` writes into a folder:

* ``NAME.tlog``: every message received from the vehicle and every message the client
  sent, in the order they happened, as QGroundControl and MAVProxy write telemetry logs
  (per message: an 8-byte big-endian count of microseconds since the UNIX epoch, then the
  raw MAVLink packet). ``mavlogdump.py`` and ``mavutil.mavlink_connection(path)`` read it;
  so do ``quadgcs report`` and ``quadgcs plot``. On a lock-step clock the stamps are derived
  from simulated time (from :data:`groundstation.client.LOCKSTEP_EPOCH_S`), so two runs of
  the same flight give identical files.
* ``NAME.csv``: one row per LOCAL_POSITION_NED received, the setpoint in effect beside the
  telemetry (local NED frame, SI units and degrees as the column names say).

Each record and each row is written through to the operating system at once (one write,
then a flush), so a killed ground station loses nothing already recorded.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

from sim.reference import HELD_AXES, extrapolate
from sim.state import N_R, R

from .client import (
    IGNORE_ACCELERATION,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    Client,
    GroundStationError,
)

CSV_COLUMNS = (
    "t_s", "mode", "armed", "landed_state",
    "sp_north_m", "sp_east_m", "sp_down_m", "sp_yaw_deg",
    "north_m", "east_m", "down_m", "north_m_s", "east_m_s", "down_m_s",
    "err_north_m", "err_east_m", "err_down_m",
    "roll_deg", "pitch_deg", "yaw_deg", "battery_v",
)


class Recorder:
    def __init__(self, directory: str | Path, name: str = "flight") -> None:
        self.directory = Path(directory)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self.tlog_path = self.directory / f"{name}.tlog"
            self.csv_path = self.directory / f"{name}.csv"
            self._tlog = open(self.tlog_path, "wb", buffering=0)
            self._csv = open(self.csv_path, "w", encoding="utf-8", newline="")
        except OSError as exc:
            raise GroundStationError(f"cannot record into {directory}: {exc.strerror or exc}") from None
        self._csv.write(",".join(CSV_COLUMNS) + "\n")
        self._csv.flush()
        self._setpoint: tuple[float, list[float]] | None = None  # the last sent: setpoint_row
        self.closed = False

    def message(self, msg: Any, client: Client, outgoing: bool) -> None:
        if self.closed:
            return
        self._tlog.write(struct.pack(">Q", int(client.unix_time() * 1e6)) + msg.get_msgbuf())
        kind = msg.get_type()
        if outgoing and kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint = setpoint_row(msg)
        elif not outgoing and kind == "LOCAL_POSITION_NED":
            self._row(msg, client)

    def _row(self, m: Any, client: Client) -> None:
        t = m.time_boot_ms / 1000.0
        sp = None
        if self._setpoint is not None:  # what the vehicle holds now: the last setpoint, to first order
            t_sp, row = self._setpoint
            dt = max(0.0, t - t_sp)
            sp = tuple(extrapolate(row[ip], row[iv], row[ia], dt)[0] for ip, iv, ia in HELD_AXES)
        tel = client.telemetry
        att = tel.attitude
        bat = tel.battery
        values: list[object] = [f"{t:.3f}", tel.mode, int(tel.armed), tel.landed_state]
        if sp is None:
            values += [""] * 4
        else:
            values += [_f(sp[0]), _f(sp[1]), _f(sp[2]), _f(math.degrees(sp[3]))]
        values += [_f(m.x), _f(m.y), _f(m.z), _f(m.vx), _f(m.vy), _f(m.vz)]
        if sp is None:
            values += [""] * 3
        else:
            values += [_f(sp[0] - m.x), _f(sp[1] - m.y), _f(sp[2] - m.z)]
        if att is None:
            values += [""] * 3
        else:
            values += [_f(math.degrees(att.roll_rad)), _f(math.degrees(att.pitch_rad)), _f(math.degrees(att.yaw_rad))]
        values.append("" if bat is None else _f(bat.voltage_v))
        self._csv.write(",".join(str(v) for v in values) + "\n")
        self._csv.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._tlog.close()
            self._csv.close()


def _f(v: float) -> str:
    return f"{v:.6g}"


def setpoint_row(msg: Any) -> tuple[float, list[float]]:
    """A LOCAL_NED SET_POSITION_TARGET as its time (the vehicle's time since boot, s) and a
    reference row in the ``sim.state.R`` layout, in LOCAL_NED: fields its type_mask ignores
    as 0 (position and yaw as NaN)."""
    mask = int(msg.type_mask)
    row = [0.0] * N_R
    for bits, columns, fields in _SETPOINT_FIELDS:
        if not mask & bits:
            for c, f in zip(columns, fields):
                row[c] = float(getattr(msg, f))
        elif bits in (IGNORE_POSITION, IGNORE_YAW):  # not given (a missing rate is 0)
            for c in columns:
                row[c] = math.nan
    return msg.time_boot_ms / 1000.0, row


_SETPOINT_FIELDS = (
    (IGNORE_POSITION, (R.X, R.Y, R.Z), ("x", "y", "z")),
    (IGNORE_VELOCITY, (R.VX, R.VY, R.VZ), ("vx", "vy", "vz")),
    (IGNORE_ACCELERATION, (R.AX, R.AY, R.AZ), ("afx", "afy", "afz")),
    (IGNORE_YAW, (R.PSI,), ("yaw",)),
    (IGNORE_YAW_RATE, (R.DPSI,), ("yaw_rate",)),
)
