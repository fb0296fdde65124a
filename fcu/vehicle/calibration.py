"""Sensor calibration (MAV_CMD_PREFLIGHT_CALIBRATION) as PX4 runs it, with the ``[cal]``
STATUSTEXT protocol that QGroundControl and MAVSDK's calibration plugin parse. Plain Python on
simulated time: :meth:`Calibration.due` hands out the texts whose time has come.

* gyro (param1 1) and level horizon (param5 2): ``[cal] calibration started: 2 gyro``, its
  progress in steps (``[cal] progress <50>``), ``[cal] calibration done: gyro``;
* accelerometer (param5 1 or 4) and magnetometer (param2 1): the six orientations walked
  through, the simulated vehicle presenting each in turn: ``[cal] pending: back front left
  right up down``, then per side ``[cal] <side> orientation detected``, progress, ``[cal]
  <side> side done, rotate to a different side``, and ``[cal] calibration done: accel``
  (``mag``).

A calibration is refused while armed or while another runs; ``param`` 0 everywhere (and
MAV_CMD_PREFLIGHT_CALIBRATION with only zeros) cancels one: ``[cal] calibration cancelled``.
"""

from __future__ import annotations

import dataclasses

#: the six sides in PX4's order
SIDES = ("back", "front", "left", "right", "up", "down")
#: how long (s) a side takes, and a gyro or level calibration
SIDE_S = 1.0
SHORT_S = 1.5
PROTOCOL_VERSION = 2  # the number after "calibration started:"


@dataclasses.dataclass
class Calibration:
    """The one calibration in progress: its kind and the texts still to come (time, text)."""

    kind: str = ""
    pending: list[tuple[float, str]] = dataclasses.field(default_factory=list)

    @property
    def running(self) -> bool:
        return bool(self.pending)

    def start(self, kind: str, now_s: float) -> None:
        """Schedule the texts of a ``kind`` calibration (gyro, level, accel, mag) from ``now_s``."""
        self.kind = kind
        texts: list[tuple[float, str]] = [(now_s, f"[cal] calibration started: {PROTOCOL_VERSION} {kind}")]
        if kind in ("gyro", "level"):
            for k in range(1, 5):
                texts.append((now_s + SHORT_S * k / 4, f"[cal] progress <{25 * k}>"))
        else:
            texts.append((now_s, "[cal] pending: " + " ".join(SIDES)))
            for i, side in enumerate(SIDES):
                t = now_s + SIDE_S * (i + 0.2)
                texts.append((t, f"[cal] {side} orientation detected"))
                texts.append((t + 0.4 * SIDE_S, f"[cal] progress <{int(round(100 * (i + 0.5) / len(SIDES)))}>"))
                texts.append((t + 0.7 * SIDE_S, f"[cal] {side} side done, rotate to a different side"))
            texts.append((now_s + SIDE_S * len(SIDES), "[cal] progress <100>"))
        end = texts[-1][0]
        texts.append((end + 0.05, f"[cal] calibration done: {kind}"))
        self.pending = texts

    def cancel(self) -> list[str]:
        if not self.pending:
            return []
        self.pending = []
        return ["[cal] calibration cancelled"]

    def due(self, now_s: float) -> list[str]:
        """The texts whose time has come, in order."""
        out = []
        while self.pending and self.pending[0][0] <= now_s + 1e-9:
            out.append(self.pending.pop(0)[1])
        return out


def kind_of(params: tuple[float, ...]) -> str | None:
    """The calibration MAV_CMD_PREFLIGHT_CALIBRATION asks for (None: all zero, a cancel);
    ValueError for one this vehicle does not run."""
    gyro, mag, _ground, _rc, accel, _airspeed, _esc = (list(params) + [0.0] * 7)[:7]
    if gyro == 1:
        return "gyro"
    if mag == 1:
        return "mag"
    if accel in (1, 4):
        return "accel"
    if accel == 2:
        return "level"
    if all(v == 0 for v in params[:7]):
        return None
    raise ValueError("only gyro (param1 1), mag (param2 1), accel (param5 1, 4) and level (param5 2) are run")


__all__ = ["SIDES", "Calibration", "kind_of"]
